//! Experience collection: several env instances stepped in lock-step by one policy.
//!
//! Where it sits: [`crate::round::Worker`] calls [`VecEnv::collect`] with the round's
//! parameters, then hands the filled [`Rollout`] to [`crate::ppo`].
//!
//! This is CleanRL's synchronous vector env with same-step auto-reset: when an episode
//! ends, the env is reset at once and the next stored observation is the new episode's
//! first. What the learner needs from the ended episode is kept per step in
//! [`Rollout::next_values`]: the value of the observation that followed each step —
//! `V(s_{t+1})` when the episode goes on, `V(final observation)` when it was truncated
//! (the bootstrap a time limit needs), and 0 when it terminated.
//!
//! Episode seeds come from the master seed only ([`episode_seed`]): env `i`'s `k`-th
//! episode always gets the same seed, whatever else happens in the run.

use rand::Rng;

use crate::env::{Env, Transition};
use crate::policy::{Actions, Policy, PolicyWorkspace};

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// Undiscounted sum of rewards.
    pub ret: f32,
    /// Steps taken.
    pub len: u32,
    /// Whether the episode reached the task's success condition.
    pub success: bool,
}

/// Summary of a set of finished episodes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeStats {
    /// Episodes finished.
    pub episodes: usize,
    /// Mean undiscounted return (0 if none finished).
    pub mean_return: f32,
    /// Mean length in steps (0 if none finished).
    pub mean_length: f32,
    /// Fraction of episodes that succeeded (0 if none finished).
    pub success_rate: f32,
}

impl EpisodeStats {
    /// Summarises `episodes`.
    #[allow(clippy::cast_precision_loss)] // counts far below 2^24
    pub fn of(episodes: &[Episode]) -> Self {
        if episodes.is_empty() {
            return Self::default();
        }
        let n = episodes.len() as f32;
        Self {
            episodes: episodes.len(),
            mean_return: episodes.iter().map(|e| e.ret).sum::<f32>() / n,
            mean_length: episodes.iter().map(|e| e.len as f32).sum::<f32>() / n,
            success_rate: episodes.iter().filter(|e| e.success).count() as f32 / n,
        }
    }
}

/// The seed of env `env`'s `episode`-th episode under `master` (splitmix64 finaliser over
/// a mix of the three, so nearby inputs give unrelated seeds).
pub fn episode_seed(master: u64, env: u64, episode: u64) -> u64 {
    let mut z = splitmix(master) ^ splitmix(env.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ episode);
    z = splitmix(z);
    z
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One round of experience, step-major: entry `t * num_envs + i` is env `i` at step `t`.
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Environments.
    pub num_envs: usize,
    /// Steps per env.
    pub steps: usize,
    /// Observation width.
    pub obs_dim: usize,
    /// Observation each action was taken in, `[T * N][obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions taken (for continuous actions the unclipped sample).
    pub actions: Actions,
    /// `log pi(a|s)` under the rollout's parameters.
    pub logp: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// The step ended the episode in a terminal state.
    pub terminated: Vec<bool>,
    /// The step ended the episode by a time limit.
    pub truncated: Vec<bool>,
    /// `V(s_t)`.
    pub values: Vec<f32>,
    /// Value of what followed the step (see the module docs).
    pub next_values: Vec<f32>,
    /// Episodes that finished during this rollout.
    pub episodes: Vec<Episode>,
}

impl Rollout {
    /// Storage for `steps` steps of `num_envs` envs acting in `policy`'s spec.
    pub fn new(policy: &Policy, num_envs: usize, steps: usize) -> Self {
        let n = num_envs * steps;
        let obs_dim = policy.spec().obs_dim;
        Self {
            num_envs,
            steps,
            obs_dim,
            obs: vec![0.0; n * obs_dim],
            actions: Actions::zeros(&policy.spec().action, n),
            logp: vec![0.0; n],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            values: vec![0.0; n],
            next_values: vec![0.0; n],
            episodes: Vec::new(),
        }
    }

    /// Samples stored.
    pub fn len(&self) -> usize {
        self.num_envs * self.steps
    }

    /// Whether the rollout holds no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `terminated || truncated` at each step: where the GAE recursion is cut.
    pub fn done(&self, k: usize) -> bool {
        self.terminated[k] || self.truncated[k]
    }
}

/// Several envs of one kind with their current observations and running episode tallies.
#[derive(Debug)]
pub struct VecEnv<E> {
    envs: Vec<E>,
    obs_dim: usize,
    master_seed: u64,
    obs: Vec<f32>,
    ep_return: Vec<f32>,
    ep_len: Vec<u32>,
    ep_count: Vec<u64>,
    final_obs: Vec<f32>,
    step_actions: Option<Actions>,
    step_logp: Vec<f32>,
    step_values: Vec<f32>,
}

impl<E: Env> VecEnv<E> {
    /// Takes the envs and starts each one's first episode.
    pub fn new(mut envs: Vec<E>, master_seed: u64) -> Self {
        let obs_dim = envs.first().map_or(0, |e| e.spec().obs_dim);
        let n = envs.len();
        let mut obs = vec![0.0; n * obs_dim];
        for (i, (env, o)) in envs
            .iter_mut()
            .zip(obs.chunks_exact_mut(obs_dim))
            .enumerate()
        {
            env.reset(episode_seed(master_seed, i as u64, 0), o);
        }
        Self {
            envs,
            obs_dim,
            master_seed,
            obs,
            ep_return: vec![0.0; n],
            ep_len: vec![0; n],
            ep_count: vec![1; n],
            final_obs: vec![0.0; obs_dim],
            step_actions: None,
            step_logp: vec![0.0; n],
            step_values: vec![0.0; n],
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are no envs.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The current observations, `[N][obs_dim]`.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// Fills `rollout` with `rollout.steps` steps of every env acting with `params`.
    /// Episodes carry over between calls: the envs are not reset at a round boundary.
    pub fn collect<R: Rng>(
        &mut self,
        policy: &Policy,
        params: &[f32],
        rng: &mut R,
        ws: &mut PolicyWorkspace,
        rollout: &mut Rollout,
    ) {
        let (n, d) = (self.envs.len(), self.obs_dim);
        let space = policy.spec().action.clone();
        let mut step_actions = self
            .step_actions
            .take()
            .unwrap_or_else(|| Actions::zeros(&space, n));
        rollout.episodes.clear();
        for t in 0..rollout.steps {
            let base = t * n;
            rollout.obs[base * d..(base + n) * d].copy_from_slice(&self.obs);
            policy.act(
                params,
                &self.obs,
                rng,
                ws,
                &mut step_actions,
                &mut self.step_logp,
                &mut self.step_values,
            );
            rollout.logp[base..base + n].copy_from_slice(&self.step_logp);
            rollout.values[base..base + n].copy_from_slice(&self.step_values);
            for i in 0..n {
                let k = base + i;
                rollout.actions.copy_row(&space, k, &step_actions, i);
                let obs_i = &mut self.obs[i * d..(i + 1) * d];
                let tr: Transition = self.envs[i].step(step_actions.row(&space, i), obs_i);
                rollout.rewards[k] = tr.reward;
                rollout.terminated[k] = tr.terminated;
                rollout.truncated[k] = tr.truncated && !tr.terminated;
                self.ep_return[i] += tr.reward;
                self.ep_len[i] += 1;
                if tr.terminated || tr.truncated {
                    rollout.next_values[k] = if tr.terminated {
                        0.0
                    } else {
                        self.final_obs.copy_from_slice(obs_i);
                        let mut v = [0.0];
                        policy.values(params, &self.final_obs, ws, &mut v);
                        v[0]
                    };
                    rollout.episodes.push(Episode {
                        ret: self.ep_return[i],
                        len: self.ep_len[i],
                        success: tr.success,
                    });
                    self.ep_return[i] = 0.0;
                    self.ep_len[i] = 0;
                    let seed = episode_seed(self.master_seed, i as u64, self.ep_count[i]);
                    self.ep_count[i] += 1;
                    self.envs[i].reset(seed, &mut self.obs[i * d..(i + 1) * d]);
                }
            }
        }
        // Bootstrap: the step after t is t + 1's observation, or after the last step, the
        // envs' current observations.
        let steps = rollout.steps;
        for t in 0..steps {
            for i in 0..n {
                let k = t * n + i;
                if !rollout.done(k) {
                    rollout.next_values[k] = if t + 1 < steps {
                        rollout.values[k + n]
                    } else {
                        f32::NAN // filled just below
                    };
                }
            }
        }
        policy.values(params, &self.obs, ws, &mut self.step_values);
        let last = (steps.saturating_sub(1)) * n;
        for i in 0..n {
            if steps > 0 && !rollout.done(last + i) {
                rollout.next_values[last + i] = self.step_values[i];
            }
        }
        self.step_actions = Some(step_actions);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cartpole::CartPole;
    use crate::config::ModelConfig;
    use rand::SeedableRng;

    #[test]
    fn collection_is_deterministic_and_bootstraps_correctly() {
        let envs = || (0..3).map(|_| CartPole::new()).collect::<Vec<_>>();
        let policy = Policy::new(&CartPole::new().spec(), &ModelConfig::small()).unwrap();
        let params = policy.init(0);
        let run = || {
            let mut venv = VecEnv::new(envs(), 5);
            let mut ro = Rollout::new(&policy, 3, 100);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            venv.collect(
                &policy,
                &params,
                &mut rng,
                &mut PolicyWorkspace::new(),
                &mut ro,
            );
            ro
        };
        let (a, b) = (run(), run());
        assert_eq!(a.obs, b.obs);
        assert_eq!(a.actions, b.actions);
        assert_eq!(a.next_values, b.next_values);
        // A random CartPole policy fails in tens of steps: some episodes finished.
        assert!(!a.episodes.is_empty());
        for k in 0..a.len() {
            assert!(a.next_values[k].is_finite());
            if a.terminated[k] {
                assert_eq!(a.next_values[k], 0.0);
            } else if k + 3 < a.len() {
                assert_eq!(a.next_values[k], a.values[k + 3]);
            }
        }
        let total: u32 = a.episodes.iter().map(|e| e.len).sum();
        assert!(total as usize <= a.len());
        assert_ne!(episode_seed(5, 0, 1), episode_seed(5, 1, 0));
    }
}
