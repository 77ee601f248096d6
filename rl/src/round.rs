//! The round API the node calls: one worker's local training step, and evaluation.
//!
//! Where it sits (DESIGN.md §2): the node hands [`Worker::run_round`] the global
//! parameters of the current tip; the worker collects a rollout on its own envs, runs the
//! local PPO epochs, and returns `update = base_params - new_params` (the whole vector,
//! actor then critic, in the [`crate::policy`] layout) with the env steps used and the
//! episode and PPO statistics. The update is what the node signs and gossips.
//!
//! **Local Adam moments persist across rounds** (`PpoConfig::persist_optimizer`, default
//! true). Solo training (`global = last round's params`) is then exactly CleanRL's PPO,
//! the baseline the swarm is measured against, and in the swarm the moments stay a fair
//! estimate of the local gradient scale because the global model moves by an average of
//! similar steps each round. Resetting them each round would restart Adam's bias
//! correction every round, i.e. make the first steps of every round full-size
//! sign-like steps. Set the flag to false to reset them (stateless workers).
//!
//! The envs also persist: an episode may span rounds, as in continuous training.
//! Learning-rate and clip annealing follow this worker's own env-step count; the clip's
//! base follows the swarm when `PpoConfig::swarm_clip` is set ([`Worker::run_round_in`]
//! takes the update count of the block the global parameters come from).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::adam::Adam;
use crate::config::{ModelConfig, PpoConfig};
use crate::env::Env;
use crate::error::RlError;
use crate::ftz::FlushDenormals;
use crate::policy::{Actions, Policy, PolicyWorkspace};
use crate::ppo::{PpoLearner, PpoStats, gae, linear_schedule};
use crate::rollout::{Episode, EpisodeStats, Rollout, VecEnv, episode_seed};

/// What one round produced.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundOutput {
    /// `base_params - new_params`, actor then critic.
    pub update: Vec<f32>,
    /// The parameters after the local epochs (for solo training and inspection).
    pub params: Vec<f32>,
    /// Env steps collected this round.
    pub env_steps: u64,
    /// Episodes that finished during the round's rollout.
    pub episodes: EpisodeStats,
    /// What the PPO update did.
    pub ppo: PpoStats,
}

/// One learner: local envs, sampling rng, optimizer state and scratch buffers.
#[derive(Debug)]
pub struct Worker<E> {
    policy: Policy,
    cfg: PpoConfig,
    venv: VecEnv<E>,
    rollout: Rollout,
    adam: Adam,
    rng: ChaCha8Rng,
    ws: PolicyWorkspace,
    learner: PpoLearner,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    env_steps: u64,
}

impl<E: Env> Worker<E> {
    /// A worker over `envs` (one per `ppo.num_envs`); `seed` drives episode seeds and
    /// action sampling.
    pub fn new(
        envs: Vec<E>,
        model: &ModelConfig,
        ppo: &PpoConfig,
        seed: u64,
    ) -> Result<Self, RlError> {
        ppo.validate()?;
        if envs.len() != ppo.num_envs {
            return Err(RlError::Config {
                field: "ppo.num_envs".into(),
                problem: format!("{} envs given, config says {}", envs.len(), ppo.num_envs),
            });
        }
        let spec = envs[0].spec();
        if let Some(other) = envs.iter().map(Env::spec).find(|s| *s != spec) {
            return Err(RlError::Config {
                field: "env".into(),
                problem: format!("envs disagree on their spec: {spec:?} and {other:?}"),
            });
        }
        let policy = Policy::new(&spec, model)?;
        let rollout = Rollout::new(&policy, ppo.num_envs, ppo.rollout_steps);
        let n = policy.param_count();
        Ok(Self {
            adam: Adam::new(n, ppo.adam_beta1, ppo.adam_beta2, ppo.adam_eps),
            venv: VecEnv::new(envs, episode_seed(seed, u64::MAX, 0)),
            rng: ChaCha8Rng::seed_from_u64(seed),
            ws: PolicyWorkspace::new(),
            learner: PpoLearner::new(),
            advantages: vec![0.0; rollout.len()],
            returns: vec![0.0; rollout.len()],
            env_steps: 0,
            policy,
            cfg: ppo.clone(),
            rollout,
        })
    }

    /// The model this worker trains.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// Env steps collected so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// The episodes of the last round's rollout.
    pub fn last_episodes(&self) -> &[Episode] {
        &self.rollout.episodes
    }

    /// One round: rollout with `global_params`, local PPO epochs, and the update, as a
    /// lone worker trains (the clip is `clip_coef`).
    pub fn run_round(&mut self, global_params: &[f32]) -> Result<RoundOutput, RlError> {
        self.run_round_in(global_params, 1)
    }

    /// [`Self::run_round`] from a block that aggregated `block_updates` updates: the clip
    /// follows `PpoConfig::swarm_clip` when set.
    pub fn run_round_in(
        &mut self,
        global_params: &[f32],
        block_updates: u32,
    ) -> Result<RoundOutput, RlError> {
        self.policy.check_len(global_params)?;
        let _ftz = FlushDenormals::enable();
        let mut params = global_params.to_vec();
        self.venv.collect(
            &self.policy,
            &params,
            &mut self.rng,
            &mut self.ws,
            &mut self.rollout,
        );
        gae(
            &self.rollout,
            self.cfg.gamma,
            self.cfg.gae_lambda,
            self.cfg.reward_scale,
            &mut self.advantages,
            &mut self.returns,
        );

        let c = &self.cfg;
        let lr = if c.anneal_lr {
            linear_schedule(c.learning_rate, self.env_steps, c.anneal_steps)
        } else {
            c.learning_rate
        };
        let base_clip = match c.swarm_clip {
            Some(sc) => sc.clip(c.clip_coef, block_updates),
            None => c.clip_coef,
        };
        let clip = if c.anneal_clip {
            linear_schedule(base_clip, self.env_steps, c.anneal_steps)
        } else {
            base_clip
        };
        if !c.persist_optimizer {
            self.adam.reset();
        }
        let ppo = self.learner.update(
            &self.policy,
            &mut params,
            &mut self.adam,
            &self.rollout,
            &self.advantages,
            &self.returns,
            c,
            lr,
            clip,
            &mut self.rng,
        );
        let steps = self.rollout.len() as u64;
        self.env_steps += steps;
        let update = global_params
            .iter()
            .zip(&params)
            .map(|(b, n)| b - n)
            .collect();
        Ok(RoundOutput {
            update,
            params,
            env_steps: steps,
            episodes: EpisodeStats::of(&self.rollout.episodes),
            ppo,
        })
    }
}

/// Result of a deterministic evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that succeeded.
    pub success_rate: f32,
    /// Mean undiscounted return.
    pub mean_return: f32,
    /// Mean length in steps.
    pub mean_length: f32,
}

/// Runs `episodes` episodes with the deterministic policy (argmax per head, or the
/// Gaussian mean) from episode seeds derived from `seed`; the same arguments always give
/// the same result. The env must end its episodes itself (a step cap).
pub fn evaluate<E: Env>(
    policy: &Policy,
    params: &[f32],
    env: &mut E,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats, RlError> {
    policy.check_len(params)?;
    let spec = env.spec();
    if spec != *policy.spec() {
        return Err(RlError::Config {
            field: "env".into(),
            problem: format!(
                "env spec {spec:?} differs from the policy's {:?}",
                policy.spec()
            ),
        });
    }
    let _ftz = FlushDenormals::enable();
    let mut ws = PolicyWorkspace::new();
    let mut obs = vec![0.0; spec.obs_dim];
    let mut action = Actions::zeros(&spec.action, 1);
    let mut done = Vec::with_capacity(episodes);
    for k in 0..episodes {
        env.reset(episode_seed(seed, 0, k as u64), &mut obs);
        let (mut ret, mut len) = (0.0, 0u32);
        loop {
            policy.act_deterministic(params, &obs, &mut ws, &mut action);
            let t = env.step(action.row(&spec.action, 0), &mut obs);
            ret += t.reward;
            len += 1;
            if t.terminated || t.truncated {
                done.push(Episode {
                    ret,
                    len,
                    success: t.success,
                });
                break;
            }
        }
    }
    let s = EpisodeStats::of(&done);
    Ok(EvalStats {
        episodes,
        success_rate: s.success_rate,
        mean_return: s.mean_return,
        mean_length: s.mean_length,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cartpole::CartPole;

    fn worker(seed: u64) -> Worker<CartPole> {
        let ppo = PpoConfig {
            num_envs: 2,
            rollout_steps: 64,
            minibatch_size: 64,
            epochs: 2,
            ..PpoConfig::default()
        };
        Worker::new(
            vec![CartPole::new(), CartPole::new()],
            &ModelConfig::small(),
            &ppo,
            seed,
        )
        .unwrap()
    }

    #[test]
    fn a_round_returns_base_minus_new_and_is_reproducible() {
        let mut w = worker(9);
        let base = w.policy().init(0);
        let out = w.run_round(&base).unwrap();
        assert_eq!(out.env_steps, 128);
        assert_eq!(out.update.len(), base.len());
        assert!(out.update.iter().any(|&u| u != 0.0));
        for ((b, n), u) in base.iter().zip(&out.params).zip(&out.update) {
            assert_eq!(*u, b - n);
        }
        assert!(out.episodes.episodes > 0 && out.ppo.minibatches == 4);
        assert_eq!(worker(9).run_round(&base).unwrap(), out);
        assert_ne!(worker(10).run_round(&base).unwrap().update, out.update);
        assert_eq!(
            w.run_round(&base[1..]),
            Err(RlError::ParamCount {
                got: base.len() - 1,
                expected: base.len()
            })
        );
    }

    #[test]
    fn the_swarm_clip_widens_with_the_block_and_a_lone_round_is_unchanged() {
        // Enough epochs for the ratio to reach the clip, so the clip shapes the update.
        let worker = |swarm_clip| {
            let ppo = PpoConfig {
                num_envs: 2,
                rollout_steps: 64,
                minibatch_size: 32,
                epochs: 10,
                learning_rate: 3e-3,
                swarm_clip,
                ..PpoConfig::default()
            };
            let envs = vec![CartPole::new(), CartPole::new()];
            Worker::new(envs, &ModelConfig::small(), &ppo, 3).unwrap()
        };
        let sqrt = Some(crate::config::SwarmClip {
            exponent: 0.5,
            max: 0.3,
        });
        let base = worker(None).policy().init(0);
        let lone = worker(None).run_round(&base).unwrap();
        assert!(lone.ppo.clip_frac > 0.0, "the clip must bind for this test");
        // From a block of one update (or genesis) the swarm clip is the lone clip, bit for bit.
        assert_eq!(worker(sqrt).run_round_in(&base, 1).unwrap(), lone);
        assert_eq!(worker(sqrt).run_round_in(&base, 0).unwrap(), lone);
        // Without a swarm clip the block's size changes nothing.
        assert_eq!(worker(None).run_round_in(&base, 8).unwrap(), lone);
        let wide = worker(sqrt).run_round_in(&base, 4).unwrap();
        assert!(
            (wide.ppo.clip_coef - 0.2).abs() < 1e-6,
            "{}",
            wide.ppo.clip_coef
        );
        assert!(wide.update != lone.update, "a wider clip changes the step");
        let full = worker(sqrt).run_round_in(&base, 32).unwrap();
        assert_eq!(full.ppo.clip_coef, 0.3);
    }

    #[test]
    fn evaluation_is_deterministic() {
        let w = worker(1);
        let p = w.policy().init(5);
        let a = evaluate(w.policy(), &p, &mut CartPole::new(), 5, 3).unwrap();
        assert_eq!(
            a,
            evaluate(w.policy(), &p, &mut CartPole::new(), 5, 3).unwrap()
        );
        assert_eq!(a.episodes, 5);
        assert!(a.mean_return >= 8.0 && a.success_rate == 0.0);
    }
}
