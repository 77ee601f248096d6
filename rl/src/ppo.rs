//! THE PPO update: advantages from a rollout, then epochs of clipped-surrogate minibatch
//! steps. Reads top to bottom like CleanRL's `ppo.py` / `ppo_continuous_action.py`.
//!
//! Where it sits: [`crate::round::Worker`] collects a [`Rollout`] with the round's
//! parameters, calls [`gae`] and then [`PpoLearner::update`], which changes the
//! parameters in place.
//!
//! The details, each as CleanRL does it unless said otherwise:
//!
//! - **GAE(gamma, lambda)** ([`gae`]): `delta_t = r_t + gamma * V_next_t - V(s_t)` and
//!   `A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}`, `returns = A + V`. The
//!   done mask (`terminated || truncated`) cuts the recursion at episode ends. `V_next_t`
//!   comes from the rollout: `V(s_{t+1})` inside an episode, the value of the final
//!   observation on truncation (bootstrap, as SB3 does; CleanRL drops it), 0 on
//!   termination (no bootstrap). Rewards are first multiplied by `reward_scale`
//!   (1 by default).
//! - **Clipped surrogate**: `ratio = exp(logp_new - logp_old)`,
//!   `L_pg = mean(max(-A ratio, -A clip(ratio, 1 - c, 1 + c)))`.
//! - **Value loss**: `0.5 * mean((V - R)^2)`, or with `clip_vloss` the max of that and
//!   the loss of `V_old + clip(V - V_old, -c, c)`, weighted by `vf_coef`. SB3 writes
//!   `F.mse_loss` without the `0.5`: its `vf_coef` is half of this one.
//! - **Entropy bonus**: `- ent_coef * mean(H)`.
//! - **Advantage normalisation per minibatch**: `(A - mean) / (std + 1e-8)` with the
//!   unbiased std, as `torch.std`.
//! - **Global gradient-norm clipping**: the whole actor-critic gradient is scaled by
//!   `max_norm / (norm + 1e-6)` when its L2 norm exceeds `max_grad_norm` (0.5),
//!   as `torch.nn.utils.clip_grad_norm_`.
//! - **Adam with eps 1e-5** ([`crate::adam`]), one optimizer over actor and critic.
//! - **Epochs of reshuffled minibatches**: each epoch shuffles all indices and walks them
//!   in `minibatch_size` chunks (the last chunk may be shorter).
//! - **Optional LR and clip linear annealing**: the caller passes the current `lr` and
//!   `clip` ([`linear_schedule`]).
//! - **Reported**: approx-KL `mean((ratio - 1) - log ratio)` (and the old `mean(-log
//!   ratio)`), clip fraction `mean(|ratio - 1| > c)`, losses, entropy, gradient norm,
//!   explained variance. With `target_kl`, the epochs stop after the first epoch whose
//!   last minibatch's approx-KL exceeds it.
//!
//! The gradient of the loss is written by hand: the loss is a mean over the minibatch of
//! per-sample terms, so each sample contributes `dL/dlogp`, `dL/dH` and `dL/dV`, which
//! [`crate::dist`] and [`crate::nn::Mlp::backward`] carry to the parameters.

use rand::Rng;
use rand::seq::SliceRandom;

use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::dist;
use crate::env::ActionSpace;
use crate::policy::{Actions, Policy, PolicyWorkspace};
use crate::rollout::Rollout;

/// Generalised advantage estimation over a step-major rollout.
///
/// Writes `advantages` and `returns = advantages + values`; rewards are multiplied by
/// `reward_scale` first.
pub fn gae(
    rollout: &Rollout,
    gamma: f32,
    lambda: f32,
    reward_scale: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n = rollout.num_envs;
    for i in 0..n {
        let mut last = 0.0;
        for t in (0..rollout.steps).rev() {
            let k = t * n + i;
            let not_done = if rollout.done(k) { 0.0 } else { 1.0 };
            let delta = reward_scale * rollout.rewards[k] + gamma * rollout.next_values[k]
                - rollout.values[k];
            last = delta + gamma * lambda * not_done * last;
            advantages[k] = last;
            returns[k] = last + rollout.values[k];
        }
    }
}

/// `start * (1 - done / horizon)`, floored at 0: SB3's and CleanRL's linear schedule.
#[allow(clippy::cast_precision_loss)] // step counts far below 2^53
pub fn linear_schedule(start: f32, done: u64, horizon: u64) -> f32 {
    let frac = 1.0 - (done as f64 / horizon.max(1) as f64);
    #[allow(clippy::cast_possible_truncation)]
    let v = (f64::from(start) * frac.max(0.0)) as f32;
    v
}

/// What one update did, averaged over its minibatches.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PpoStats {
    /// Clipped surrogate loss.
    pub policy_loss: f32,
    /// Value loss (before `vf_coef`).
    pub value_loss: f32,
    /// Mean policy entropy.
    pub entropy: f32,
    /// `mean((ratio - 1) - log ratio)`.
    pub approx_kl: f32,
    /// `mean(-log ratio)`.
    pub old_approx_kl: f32,
    /// Fraction of samples with `|ratio - 1| > clip`.
    pub clip_frac: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
    /// `1 - Var(R - V) / Var(R)` of the rollout's values.
    pub explained_variance: f32,
    /// Epochs run (fewer than configured when `target_kl` stopped them).
    pub epochs: usize,
    /// Minibatch steps taken.
    pub minibatches: usize,
    /// Learning rate used.
    pub learning_rate: f32,
    /// Clip coefficient used.
    pub clip_coef: f32,
}

/// Scratch buffers of the update, reused across rounds.
#[derive(Debug, Default)]
pub struct PpoLearner {
    grads: Vec<f32>,
    ws: PolicyWorkspace,
    indices: Vec<usize>,
    mb_obs: Vec<f32>,
    mb_actions: Option<Actions>,
    mb_logp_old: Vec<f32>,
    mb_adv: Vec<f32>,
    mb_ret: Vec<f32>,
    mb_val: Vec<f32>,
    logits: Vec<f32>,
    logp: Vec<f32>,
    entropy: Vec<f32>,
    dlogp: Vec<f32>,
    dent: Vec<f32>,
    dout: Vec<f32>,
    values: Vec<f32>,
    dvalue: Vec<f32>,
}

/// Per-minibatch sums, turned into [`PpoStats`] at the end.
#[derive(Default)]
struct Totals {
    pg: f64,
    v: f64,
    ent: f64,
    kl: f64,
    old_kl: f64,
    clip: f64,
    gnorm: f64,
    count: usize,
}

impl PpoLearner {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Runs `cfg.epochs` epochs of minibatch steps on `rollout` and changes `params`.
    #[allow(clippy::too_many_arguments)]
    pub fn update<R: Rng>(
        &mut self,
        policy: &Policy,
        params: &mut [f32],
        adam: &mut Adam,
        rollout: &Rollout,
        advantages: &[f32],
        returns: &[f32],
        cfg: &PpoConfig,
        lr: f32,
        clip: f32,
        rng: &mut R,
    ) -> PpoStats {
        let batch = rollout.len();
        self.indices.clear();
        self.indices.extend(0..batch);
        let mut totals = Totals::default();
        let mut epochs = 0;
        for _epoch in 0..cfg.epochs {
            epochs += 1;
            let mut indices = std::mem::take(&mut self.indices);
            indices.shuffle(rng);
            let mut last_kl = 0.0;
            for mb in indices.chunks(cfg.minibatch_size) {
                self.gather(policy, rollout, advantages, returns, mb);
                last_kl = self.minibatch_step(policy, params, adam, cfg, lr, clip, &mut totals);
            }
            self.indices = indices;
            if cfg.target_kl.is_some_and(|kl| last_kl > kl) {
                break;
            }
        }
        #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)]
        let mean = |s: f64| (s / totals.count.max(1) as f64) as f32;
        PpoStats {
            policy_loss: mean(totals.pg),
            value_loss: mean(totals.v),
            entropy: mean(totals.ent),
            approx_kl: mean(totals.kl),
            old_approx_kl: mean(totals.old_kl),
            clip_frac: mean(totals.clip),
            grad_norm: mean(totals.gnorm),
            explained_variance: explained_variance(&rollout.values, returns),
            epochs,
            minibatches: totals.count,
            learning_rate: lr,
            clip_coef: clip,
        }
    }

    /// Copies the samples `mb` of the rollout into contiguous minibatch buffers.
    fn gather(&mut self, policy: &Policy, ro: &Rollout, adv: &[f32], ret: &[f32], mb: &[usize]) {
        let d = ro.obs_dim;
        let space = &policy.spec().action;
        self.mb_obs.clear();
        for &k in mb {
            self.mb_obs.extend_from_slice(&ro.obs[k * d..(k + 1) * d]);
        }
        let mut actions = self
            .mb_actions
            .take()
            .filter(|a| a.rows(space) == mb.len())
            .unwrap_or_else(|| Actions::zeros(space, mb.len()));
        for (j, &k) in mb.iter().enumerate() {
            actions.copy_row(space, j, &ro.actions, k);
        }
        self.mb_actions = Some(actions);
        let pick = |dst: &mut Vec<f32>, src: &[f32]| {
            dst.clear();
            dst.extend(mb.iter().map(|&k| src[k]));
        };
        pick(&mut self.mb_logp_old, &ro.logp);
        pick(&mut self.mb_adv, adv);
        pick(&mut self.mb_ret, ret);
        pick(&mut self.mb_val, &ro.values);
    }

    /// One gradient step on the gathered minibatch; returns its approx-KL.
    #[allow(clippy::too_many_arguments)]
    fn minibatch_step(
        &mut self,
        policy: &Policy,
        params: &mut [f32],
        adam: &mut Adam,
        cfg: &PpoConfig,
        lr: f32,
        clip: f32,
        totals: &mut Totals,
    ) -> f32 {
        let Some(actions) = self.mb_actions.take() else {
            return 0.0; // nothing gathered
        };
        self.forward(policy, params, &actions);
        // Advantage normalisation, per minibatch.
        if cfg.norm_adv {
            normalise(&mut self.mb_adv);
        }
        let sums = self.loss_gradients(cfg, clip);
        self.backward(policy, params, &actions);
        let norm = clip_grad_norm(&mut self.grads, cfg.max_grad_norm);
        adam.step(params, &self.grads, lr);
        self.mb_actions = Some(actions);
        totals.add(&sums, self.mb_adv.len(), norm)
    }

    /// Forward pass of the minibatch: new log-probs and entropies of the taken actions,
    /// and the critic's values.
    fn forward(&mut self, policy: &Policy, params: &[f32], actions: &Actions) {
        let m = self.mb_adv.len();
        let (actor_p, log_std, critic_p) = policy.split(params);
        let out = policy
            .actor()
            .forward(actor_p, &self.mb_obs, &mut self.ws.actor);
        self.logits.clear();
        self.logits.extend_from_slice(out);
        self.logp.resize(m, 0.0);
        self.entropy.resize(m, 0.0);
        match (&policy.spec().action, actions) {
            (ActionSpace::Discrete(nvec), Actions::Discrete(a)) => {
                dist::categorical_logp_entropy(
                    &self.logits,
                    nvec,
                    a,
                    &mut self.logp,
                    &mut self.entropy,
                );
            }
            (ActionSpace::Continuous(_), Actions::Continuous(a)) => {
                dist::gaussian_logp_entropy(
                    &self.logits,
                    log_std,
                    a,
                    &mut self.logp,
                    &mut self.entropy,
                );
            }
            _ => unreachable!("minibatch actions come from the policy's own rollout"),
        }
        let values = policy
            .critic()
            .forward(critic_p, &self.mb_obs, &mut self.ws.critic);
        self.values.clear();
        self.values.extend_from_slice(values);
    }

    /// The losses of the minibatch and their per-sample gradients dL/dlogp, dL/dH and
    /// dL/dV (each already divided by the minibatch size): the clipped surrogate, the
    /// entropy bonus and the (optionally clipped) value loss.
    #[allow(clippy::cast_precision_loss)]
    fn loss_gradients(&mut self, cfg: &PpoConfig, clip: f32) -> LossSums {
        let m = self.mb_adv.len();
        let inv_m = 1.0 / m as f32;
        self.dlogp.resize(m, 0.0);
        self.dent.resize(m, 0.0);
        self.dvalue.resize(m, 0.0);
        let mut sums = LossSums::default();
        #[allow(clippy::needless_range_loop)] // one sample across eight parallel buffers
        for j in 0..m {
            let logratio = self.logp[j] - self.mb_logp_old[j];
            let ratio = logratio.exp();
            sums.kl += f64::from((ratio - 1.0) - logratio);
            sums.old_kl += f64::from(-logratio);
            if (ratio - 1.0).abs() > clip {
                sums.clipped += 1;
            }
            // Clipped surrogate: the gradient flows only through the term that is the max.
            let a = self.mb_adv[j];
            let unclipped = -a * ratio;
            let clipped_term = -a * ratio.clamp(1.0 - clip, 1.0 + clip);
            sums.pg += f64::from(unclipped.max(clipped_term));
            self.dlogp[j] = if unclipped >= clipped_term {
                -a * ratio * inv_m
            } else {
                0.0
            };
            // Entropy bonus.
            sums.ent += f64::from(self.entropy[j]);
            self.dent[j] = -cfg.ent_coef * inv_m;
            // Value loss, optionally clipped around the rollout's value.
            let (v, r, v_old) = (self.values[j], self.mb_ret[j], self.mb_val[j]);
            let err = v - r;
            if cfg.clip_vloss {
                let dv = (v - v_old).clamp(-clip, clip);
                let err_c = v_old + dv - r;
                if err * err >= err_c * err_c {
                    sums.v += f64::from(0.5 * err * err);
                    self.dvalue[j] = cfg.vf_coef * err * inv_m;
                } else {
                    sums.v += f64::from(0.5 * err_c * err_c);
                    let inside = (v - v_old).abs() < clip;
                    self.dvalue[j] = if inside {
                        cfg.vf_coef * err_c * inv_m
                    } else {
                        0.0
                    };
                }
            } else {
                sums.v += f64::from(0.5 * err * err);
                self.dvalue[j] = cfg.vf_coef * err * inv_m;
            }
        }
        sums
    }

    /// Backward pass: the heads' gradients through the actor and the critic into
    /// `self.grads` (laid out as the parameters).
    fn backward(&mut self, policy: &Policy, params: &[f32], actions: &Actions) {
        let (actor_p, log_std, critic_p) = policy.split(params);
        self.grads.clear();
        self.grads.resize(params.len(), 0.0);
        self.dout.resize(self.logits.len(), 0.0);
        let (g_actor, g_log_std, g_critic) = policy.split_mut(&mut self.grads);
        match (&policy.spec().action, actions) {
            (ActionSpace::Discrete(nvec), Actions::Discrete(a)) => {
                dist::categorical_backward(
                    &self.logits,
                    nvec,
                    a,
                    &self.dlogp,
                    &self.dent,
                    &mut self.dout,
                );
            }
            (ActionSpace::Continuous(_), Actions::Continuous(a)) => {
                dist::gaussian_backward(
                    &self.logits,
                    log_std,
                    a,
                    &self.dlogp,
                    &self.dent,
                    &mut self.dout,
                    g_log_std,
                );
            }
            _ => unreachable!("minibatch actions come from the policy's own rollout"),
        }
        policy
            .actor()
            .backward(actor_p, &mut self.ws.actor, &self.dout, g_actor);
        policy
            .critic()
            .backward(critic_p, &mut self.ws.critic, &self.dvalue, g_critic);
    }
}

/// One minibatch's loss terms, summed over its samples.
#[derive(Debug, Default)]
struct LossSums {
    pg: f64,
    v: f64,
    ent: f64,
    kl: f64,
    old_kl: f64,
    clipped: usize,
}

impl Totals {
    /// Adds a minibatch of `m` samples whose gradient norm was `grad_norm`; returns its
    /// approx-KL (what `target_kl` compares).
    #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)]
    fn add(&mut self, sums: &LossSums, m: usize, grad_norm: f64) -> f32 {
        let mf = f64::from(m as f32);
        self.pg += sums.pg / mf;
        self.v += sums.v / mf;
        self.ent += sums.ent / mf;
        self.kl += sums.kl / mf;
        self.old_kl += sums.old_kl / mf;
        self.clip += sums.clipped as f64 / mf;
        self.gnorm += grad_norm;
        self.count += 1;
        (sums.kl / mf) as f32
    }
}

/// Global gradient-norm clipping: scales `grads` to at most `max_norm` (with the usual
/// `1e-6` guard) and returns the norm before clipping.
fn clip_grad_norm(grads: &mut [f32], max_norm: f32) -> f64 {
    let norm = grads
        .iter()
        .map(|g| f64::from(*g) * f64::from(*g))
        .sum::<f64>()
        .sqrt();
    #[allow(clippy::cast_possible_truncation)]
    let norm32 = norm as f32;
    let scale = max_norm / (norm32 + 1e-6);
    if scale < 1.0 {
        grads.iter_mut().for_each(|g| *g *= scale);
    }
    norm
}

/// `(x - mean) / (std + 1e-8)` in place, with the unbiased standard deviation.
#[allow(clippy::cast_precision_loss)]
fn normalise(x: &mut [f32]) {
    let n = x.len();
    let mean = x.iter().sum::<f32>() / n as f32;
    let var = if n > 1 {
        x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / (n - 1) as f32
    } else {
        0.0
    };
    let denom = var.sqrt() + 1e-8;
    x.iter_mut().for_each(|v| *v = (*v - mean) / denom);
}

/// `1 - Var(returns - values) / Var(returns)` (NaN when the returns are constant).
#[allow(clippy::cast_precision_loss)]
fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let n = values.len().max(1) as f32;
    let var = |it: &mut dyn Iterator<Item = f32>, mean: f32| -> f32 {
        it.map(|v| (v - mean) * (v - mean)).sum::<f32>() / n
    };
    let mean_r = returns.iter().sum::<f32>() / n;
    let var_r = var(&mut returns.iter().copied(), mean_r);
    let diff = || values.iter().zip(returns).map(|(v, r)| r - v);
    let mean_d = diff().sum::<f32>() / n;
    let var_d = var(&mut diff(), mean_d);
    if var_r == 0.0 {
        f32::NAN
    } else {
        1.0 - var_d / var_r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;
    use crate::env::EnvSpec;

    fn rollout_1env(
        rewards: &[f32],
        values: &[f32],
        next: &[f32],
        term: &[bool],
        trunc: &[bool],
    ) -> Rollout {
        let spec = EnvSpec {
            obs_dim: 1,
            action: ActionSpace::Discrete(vec![2]),
        };
        let policy = Policy::new(&spec, &ModelConfig::small()).unwrap();
        let mut ro = Rollout::new(&policy, 1, rewards.len());
        ro.rewards = rewards.to_vec();
        ro.values = values.to_vec();
        ro.next_values = next.to_vec();
        ro.terminated = term.to_vec();
        ro.truncated = trunc.to_vec();
        ro
    }

    #[test]
    fn gae_matches_a_hand_computed_case() {
        // 4 steps: a step, a termination, a truncation (bootstrapped from V_final = 2.0),
        // then a step cut by the rollout end (bootstrapped from V(s_4) = 0.5).
        let r = [1.0, 0.5, -1.0, 2.0];
        let v = [0.2, 0.4, 0.1, 0.3];
        let next = [0.4, 0.0, 2.0, 0.5];
        let ro = rollout_1env(
            &r,
            &v,
            &next,
            &[false, true, false, false],
            &[false, false, true, false],
        );
        let (g, l) = (0.9_f32, 0.8_f32);
        let (mut adv, mut ret) = ([0.0; 4], [0.0; 4]);
        gae(&ro, g, l, 1.0, &mut adv, &mut ret);
        let d3 = 2.0 + 0.9 * 0.5 - 0.3; // 2.15
        let d2 = -1.0 + 0.9 * 2.0 - 0.1; // 0.7, no carry over the truncation
        let d1 = 0.5 + 0.0 - 0.4; // 0.1, terminal
        let d0 = 1.0 + 0.9 * 0.4 - 0.2; // 1.16
        let want = [d0 + 0.72 * d1, d1, d2, d3];
        for k in 0..4 {
            assert!(
                (adv[k] - want[k]).abs() < 1e-6,
                "adv[{k}] = {} want {}",
                adv[k],
                want[k]
            );
            assert!((ret[k] - (want[k] + v[k])).abs() < 1e-6);
        }
    }

    #[test]
    fn schedules_and_normalisation() {
        assert_eq!(linear_schedule(1.0, 0, 100), 1.0);
        assert!((linear_schedule(1e-3, 25, 100) - 7.5e-4).abs() < 1e-9);
        assert_eq!(linear_schedule(1.0, 200, 100), 0.0);
        let mut x = [1.0, 2.0, 3.0];
        normalise(&mut x);
        assert!((x[0] + 1.0).abs() < 1e-6 && x[1].abs() < 1e-6 && (x[2] - 1.0).abs() < 1e-6);
        assert!((explained_variance(&[1.0, 2.0], &[1.0, 2.0]) - 1.0).abs() < 1e-6);
    }

    /// The analytic minibatch gradient (before clipping) matches finite differences of the
    /// full PPO loss, for both heads and both value losses.
    fn check_loss_gradient(spec: &EnvSpec, clip_vloss: bool) {
        use rand::SeedableRng;
        let cfg_m = ModelConfig {
            hidden: vec![6, 5],
            init_log_std: -0.2,
            ..ModelConfig::default()
        };
        let policy = Policy::new(spec, &cfg_m).unwrap();
        let mut params = policy.init(4);
        // Move off the init so the heads are not near-uniform.
        for (i, p) in params.iter_mut().enumerate() {
            *p += 0.3 * ((i as f32) * 0.77).sin();
        }
        let cfg = PpoConfig {
            ent_coef: 0.05,
            clip_vloss,
            max_grad_norm: 1e9,
            norm_adv: true,
            ..PpoConfig::default()
        };
        let m = 6;
        let mut learner = PpoLearner::new();
        learner.mb_obs = (0..m * spec.obs_dim)
            .map(|i| ((i as f32) * 0.41).cos())
            .collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut acts = Actions::zeros(&spec.action, m);
        let mut logp_old = vec![0.0; m];
        let mut vals = vec![0.0; m];
        let obs = learner.mb_obs.clone();
        policy.act(
            &params,
            &obs,
            &mut rng,
            &mut PolicyWorkspace::new(),
            &mut acts,
            &mut logp_old,
            &mut vals,
        );
        // Old log-probs and values a little off so some ratios and values get clipped.
        learner.mb_logp_old = logp_old
            .iter()
            .enumerate()
            .map(|(j, l)| l + 0.3 * ((j as f32) - 2.5) / 2.5)
            .collect();
        learner.mb_val = vals
            .iter()
            .enumerate()
            .map(|(j, v)| v + 0.15 * ((j as f32) - 2.5))
            .collect();
        learner.mb_ret = (0..m).map(|j| ((j as f32) * 1.3).sin()).collect();
        let adv: Vec<f32> = (0..m).map(|j| ((j as f32) * 2.1).cos()).collect();
        learner.mb_actions = Some(acts);

        let loss = |learner: &mut PpoLearner, p: &[f32]| -> f64 {
            let mut p2 = p.to_vec();
            let mut adam = Adam::new(p.len(), 0.9, 0.999, 1e-5);
            learner.mb_adv = adv.clone();
            let mut t = Totals::default();
            learner.minibatch_step(&policy, &mut p2, &mut adam, &cfg, 0.0, 0.2, &mut t);
            t.pg + f64::from(cfg.vf_coef) * t.v - f64::from(cfg.ent_coef) * t.ent
        };
        loss(&mut learner, &params);
        let grads = learner.grads.clone();
        assert!(grads.iter().filter(|g| g.abs() > 1e-3).count() > grads.len() / 4);
        let eps = 2e-3_f32;
        let mut checked = 0;
        for i in (0..params.len()).step_by(3) {
            let o = params[i];
            params[i] = o + eps;
            let up = loss(&mut learner, &params);
            params[i] = o - eps;
            let down = loss(&mut learner, &params);
            params[i] = o;
            let num = (up - down) / (2.0 * f64::from(eps));
            let err = (num - f64::from(grads[i])).abs();
            // Kinks of max/clip make a few differences disagree; they are rare and small.
            if err > 2e-3 * (1.0 + num.abs()) {
                panic!("param {i}: numeric {num}, analytic {}", grads[i]);
            }
            checked += 1;
        }
        assert!(checked > 20);
    }

    #[test]
    fn ppo_loss_gradient_matches_finite_differences_discrete() {
        check_loss_gradient(
            &EnvSpec {
                obs_dim: 3,
                action: ActionSpace::Discrete(vec![3, 2]),
            },
            false,
        );
        check_loss_gradient(
            &EnvSpec {
                obs_dim: 3,
                action: ActionSpace::Discrete(vec![3, 2]),
            },
            true,
        );
    }

    #[test]
    fn ppo_loss_gradient_matches_finite_differences_continuous() {
        check_loss_gradient(
            &EnvSpec {
                obs_dim: 3,
                action: ActionSpace::Continuous(2),
            },
            false,
        );
        check_loss_gradient(
            &EnvSpec {
                obs_dim: 3,
                action: ActionSpace::Continuous(2),
            },
            true,
        );
    }
}
