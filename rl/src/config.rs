//! Hyperparameters: [`PpoConfig`] (how a worker learns) and [`ModelConfig`] (the network).
//!
//! Where it sits: genesis.json carries both as opaque JSON that the node parses with
//! these types, so every node trains the same model shape with the same rules. Unknown
//! fields are rejected (a typo must not silently fall back to a default) and
//! [`PpoConfig::validate`] / [`ModelConfig::validate`] name the offending field.

use serde::{Deserialize, Serialize};

use crate::conv::ConvConfig;
use crate::error::RlError;
use crate::nn::Activation;

/// PPO hyperparameters of one worker (CleanRL's names where they exist).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Environment instances stepped in lock-step.
    pub num_envs: usize,
    /// Steps per env per round (CleanRL `num_steps`); a round uses `num_envs * rollout_steps`.
    pub rollout_steps: usize,
    /// Samples per minibatch.
    pub minibatch_size: usize,
    /// Passes over the rollout per round (the seed paper's "learning degree").
    pub epochs: usize,
    /// Discount.
    pub gamma: f32,
    /// Rewards are multiplied by this before GAE (keeps value targets near unit scale
    /// when a task's rewards are large, so the critic does not dominate the clipped
    /// global gradient norm).
    pub reward_scale: f32,
    /// GAE lambda.
    pub gae_lambda: f32,
    /// Adam learning rate (the starting value when annealed).
    pub learning_rate: f32,
    /// Anneal the learning rate linearly to 0 over `anneal_steps` env steps.
    pub anneal_lr: bool,
    /// Anneal the clip coefficient linearly to 0 over `anneal_steps` env steps (SB3 zoo).
    pub anneal_clip: bool,
    /// Horizon of the linear schedules, in env steps of this worker.
    pub anneal_steps: u64,
    /// Surrogate clipping coefficient (a lone worker's; see `swarm_clip`).
    pub clip_coef: f32,
    /// Widen the clip with the number of updates the block a round trains from carried;
    /// `None` keeps `clip_coef` at every swarm size.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub swarm_clip: Option<SwarmClip>,
    /// Clip the value loss around the old values (with `clip_coef`).
    pub clip_vloss: bool,
    /// Value loss weight, on CleanRL's `0.5 * mean((V - R)^2)`: SB3's `vf_coef` (on the
    /// plain mean square) is half of it.
    pub vf_coef: f32,
    /// Entropy bonus weight.
    pub ent_coef: f32,
    /// Global gradient-norm limit.
    pub max_grad_norm: f32,
    /// Normalise advantages per minibatch.
    pub norm_adv: bool,
    /// Stop the epochs early once the approximate KL of an epoch exceeds this.
    pub target_kl: Option<f32>,
    /// Adam epsilon.
    pub adam_eps: f32,
    /// Adam beta1.
    pub adam_beta1: f32,
    /// Adam beta2.
    pub adam_beta2: f32,
    /// Keep the local Adam moments from one round to the next (see [`crate::round`]).
    pub persist_optimizer: bool,
}

impl Default for PpoConfig {
    /// The tuned defaults for the arm (discrete actions, paper reward): CleanRL's recipe
    /// with `gamma = 0.8`, `lr = 1e-3`, `clip_coef = 0.1`, `ent_coef = 0.06`, 8 envs x 64
    /// steps, 2 minibatches of 256, 10 epochs. The paper reward pays +1 for any step that
    /// gets closer, so a long-horizon discount makes slow tangential creeping worth more
    /// than reaching the target; 0.8 measured best of 0.7-0.99. The entropy bonus is the
    /// strongest knob: a lone worker's median episodes to 90 % (16 seeds) were 12 588 with
    /// none (seeds 1-6), 5 530 at 0.01, 3 505 at 0.04, 3 400 at 0.05 and 2 896 at 0.06
    /// (results/tuning.md). Success is judged on the deterministic policy, so a wider
    /// sampling policy costs nothing at evaluation.
    fn default() -> Self {
        Self {
            num_envs: 8,
            rollout_steps: 64,
            minibatch_size: 256,
            epochs: 10,
            gamma: 0.8,
            reward_scale: 1.0,
            gae_lambda: 0.95,
            learning_rate: 1e-3,
            anneal_lr: false,
            anneal_clip: false,
            anneal_steps: 0,
            clip_coef: 0.1,
            swarm_clip: None,
            clip_vloss: false,
            vf_coef: 0.5,
            ent_coef: 0.06,
            max_grad_norm: 0.5,
            norm_adv: true,
            target_kl: None,
            adam_eps: 1e-5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            persist_optimizer: true,
        }
    }
}

impl PpoConfig {
    /// rl-baselines3-zoo's CartPole-v1 settings (8 envs x 32 steps, minibatch 256,
    /// 20 epochs, gamma 0.98, lambda 0.8, lr 1e-3 and clip 0.2 both linear to 0 over 1e5
    /// steps, no entropy bonus), with SB3's defaults for the rest. SB3's value loss is
    /// `F.mse_loss` (no CleanRL `0.5`), so its `vf_coef` 0.5 is this crate's 1.0: with 0.5
    /// here the critic learned at half SB3's weight and CartPole took ~15 % more steps
    /// (10 seeds, median 33 792 against 29 312; SB3 2.9 30 560).
    pub fn cartpole_zoo() -> Self {
        Self {
            vf_coef: 1.0,
            num_envs: 8,
            rollout_steps: 32,
            minibatch_size: 256,
            epochs: 20,
            gamma: 0.98,
            gae_lambda: 0.8,
            learning_rate: 1e-3,
            anneal_lr: true,
            anneal_clip: true,
            anneal_steps: 100_000,
            clip_coef: 0.2,
            clip_vloss: false,
            ent_coef: 0.0,
            ..Self::default()
        }
    }

    /// Samples per round.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.rollout_steps
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |field: &str, problem: String| {
            Err(RlError::Config {
                field: format!("ppo.{field}"),
                problem,
            })
        };
        let unit = |v: f32| (0.0..=1.0).contains(&v);
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if self.num_envs == 0 {
            return bad("num_envs", "must be at least 1".into());
        }
        if self.rollout_steps == 0 {
            return bad("rollout_steps", "must be at least 1".into());
        }
        if self.minibatch_size == 0 || self.minibatch_size > self.batch_size() {
            return bad(
                "minibatch_size",
                format!(
                    "{} not in 1..={} (num_envs * rollout_steps)",
                    self.minibatch_size,
                    self.batch_size()
                ),
            );
        }
        if self.epochs == 0 {
            return bad("epochs", "must be at least 1".into());
        }
        if !unit(self.gamma) {
            return bad("gamma", format!("{} not in [0, 1]", self.gamma));
        }
        if !positive(self.reward_scale) {
            return bad(
                "reward_scale",
                format!("{} must be finite and > 0", self.reward_scale),
            );
        }
        if !unit(self.gae_lambda) {
            return bad("gae_lambda", format!("{} not in [0, 1]", self.gae_lambda));
        }
        if !positive(self.learning_rate) {
            return bad(
                "learning_rate",
                format!("{} must be finite and > 0", self.learning_rate),
            );
        }
        if (self.anneal_lr || self.anneal_clip) && self.anneal_steps == 0 {
            return bad(
                "anneal_steps",
                "must be > 0 when anneal_lr or anneal_clip is set".into(),
            );
        }
        if !positive(self.clip_coef) {
            return bad(
                "clip_coef",
                format!("{} must be finite and > 0", self.clip_coef),
            );
        }
        if let Some(sc) = &self.swarm_clip {
            if !(sc.exponent.is_finite() && (0.0..=1.0).contains(&sc.exponent)) {
                return bad(
                    "swarm_clip.exponent",
                    format!("{} not in [0, 1]", sc.exponent),
                );
            }
            if !(sc.max.is_finite() && sc.max >= self.clip_coef) {
                return bad(
                    "swarm_clip.max",
                    format!(
                        "{} must be finite and >= clip_coef ({})",
                        sc.max, self.clip_coef
                    ),
                );
            }
        }
        if !(self.vf_coef.is_finite() && self.vf_coef >= 0.0) {
            return bad(
                "vf_coef",
                format!("{} must be finite and >= 0", self.vf_coef),
            );
        }
        if !self.ent_coef.is_finite() {
            return bad("ent_coef", format!("{} must be finite", self.ent_coef));
        }
        if !positive(self.max_grad_norm) {
            return bad(
                "max_grad_norm",
                format!("{} must be finite and > 0", self.max_grad_norm),
            );
        }
        if let Some(kl) = self.target_kl.filter(|&kl| !positive(kl)) {
            return bad("target_kl", format!("{kl} must be finite and > 0"));
        }
        if !positive(self.adam_eps) {
            return bad(
                "adam_eps",
                format!("{} must be finite and > 0", self.adam_eps),
            );
        }
        if !(0.0..1.0).contains(&self.adam_beta1) {
            return bad("adam_beta1", format!("{} not in [0, 1)", self.adam_beta1));
        }
        if !(0.0..1.0).contains(&self.adam_beta2) {
            return bad("adam_beta2", format!("{} not in [0, 1)", self.adam_beta2));
        }
        Ok(())
    }
}

/// A clip that follows the swarm: `clip_coef * n^exponent`, at most `max`, where `n` is the
/// update count of the block whose model a round starts from (at least 1).
///
/// Why: a block averages its `n` updates, so their sampling noise shrinks like
/// `1 / sqrt(n)` while their common direction stays; the trust region that protects a lone
/// worker's noisy 512-sample step then only holds back a step the aggregate has earned.
/// Measured on the arm (results/tuning.md, "The clip against swarm size"): clip 0.1 suits
/// one worker, 0.2-0.3 suit swarms of 3-8, so `exponent` 0.5 (the square-root rule of
/// step size against batch size) with `max` 0.3 spans both. Not a consensus rule: every
/// worker reads the same chain, and an attacker who fills blocks widens an honest clip to
/// `max` at most.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwarmClip {
    /// Power of the block's update count the clip grows with.
    pub exponent: f32,
    /// The widest clip.
    pub max: f32,
}

impl SwarmClip {
    /// The clip for a round from a block of `updates` updates, `base` the lone clip.
    pub fn clip(&self, base: f32, updates: u32) -> f32 {
        #[allow(clippy::cast_precision_loss)] // a block holds far fewer than 2^24 updates
        let n = updates.max(1) as f32;
        (base * n.powf(self.exponent)).min(self.max).max(base)
    }
}

/// The actor-critic network shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Hidden layer widths, shared by actor and critic (separate networks, same shape).
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Initial value of every Gaussian `log_std` entry (continuous actions only).
    pub init_log_std: f32,
    /// Convolutions applied to an image observation before the hidden layers (each of
    /// actor and critic has its own); absent for a state observation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub conv: Option<ConvConfig>,
}

impl Default for ModelConfig {
    /// The seed paper's 3 hidden layers of 128, tanh.
    fn default() -> Self {
        Self {
            hidden: vec![128, 128, 128],
            activation: Activation::Tanh,
            init_log_std: 0.0,
            conv: None,
        }
    }
}

impl ModelConfig {
    /// CleanRL / SB3's 64x64 tanh.
    pub fn small() -> Self {
        Self {
            hidden: vec![64, 64],
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RlError> {
        if self.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(RlError::Config {
                field: "model.hidden".into(),
                problem: format!("{:?}: every width must be in 1..=4096", self.hidden),
            });
        }
        if !(self.init_log_std.is_finite() && self.init_log_std.abs() <= 5.0) {
            return Err(RlError::Config {
                field: "model.init_log_std".into(),
                problem: format!("{} not in [-5, 5]", self.init_log_std),
            });
        }
        if let Some(conv) = &self.conv {
            conv.geometry()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_json() {
        for cfg in [PpoConfig::default(), PpoConfig::cartpole_zoo()] {
            cfg.validate().unwrap();
            let back: PpoConfig =
                serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
            assert_eq!(back, cfg);
        }
        let m: ModelConfig = serde_json::from_str(r#"{"hidden":[32]}"#).unwrap();
        assert_eq!(m.hidden, vec![32]);
        m.validate().unwrap();
    }

    #[test]
    fn unknown_fields_and_bad_values_are_rejected_by_name() {
        assert!(serde_json::from_str::<PpoConfig>(r#"{"epoch": 3}"#).is_err());
        let cfg = PpoConfig {
            minibatch_size: 10_000,
            ..PpoConfig::default()
        };
        match cfg.validate() {
            Err(RlError::Config { field, .. }) => assert_eq!(field, "ppo.minibatch_size"),
            other => panic!("{other:?}"),
        }
        let cfg = PpoConfig {
            gamma: 1.5,
            ..PpoConfig::default()
        };
        assert!(
            matches!(cfg.validate(), Err(RlError::Config { field, .. }) if field == "ppo.gamma")
        );
        let m = ModelConfig {
            hidden: vec![0],
            ..ModelConfig::default()
        };
        assert!(
            matches!(m.validate(), Err(RlError::Config { field, .. }) if field == "model.hidden")
        );
    }

    #[test]
    fn the_swarm_clip_follows_the_block_and_stays_within_its_bounds() {
        let sc = SwarmClip {
            exponent: 0.5,
            max: 0.3,
        };
        // A genesis block (no updates) and a lone worker's blocks keep the lone clip exactly.
        assert_eq!(sc.clip(0.1, 0), 0.1);
        assert_eq!(sc.clip(0.1, 1), 0.1);
        assert!((sc.clip(0.1, 4) - 0.2).abs() < 1e-6);
        assert!((sc.clip(0.1, 8) - 0.1 * 8f32.sqrt()).abs() < 1e-6);
        // A block stuffed with updates widens it to `max`, no further.
        assert_eq!(sc.clip(0.1, 32), 0.3);
        assert_eq!(sc.clip(0.1, u32::MAX), 0.3);
        // Exponent 0 is the fixed clip.
        let flat = SwarmClip {
            exponent: 0.0,
            max: 0.3,
        };
        assert_eq!(flat.clip(0.1, 8), 0.1);
    }

    #[test]
    fn a_swarm_clip_is_omitted_from_json_when_unset_and_checked_when_set() {
        let json = serde_json::to_string(&PpoConfig::default()).unwrap();
        assert!(!json.contains("swarm_clip"), "{json}");
        let cfg: PpoConfig =
            serde_json::from_str(r#"{"swarm_clip":{"exponent":0.5,"max":0.3}}"#).unwrap();
        cfg.validate().unwrap();
        assert!(
            serde_json::from_str::<PpoConfig>(r#"{"swarm_clip":{"exponent":0.5}}"#).is_err(),
            "max is required"
        );
        assert!(
            serde_json::from_str::<PpoConfig>(r#"{"swarm_clip":{"exponent":0.5,"max":0.3,"x":1}}"#)
                .is_err()
        );
        for (exponent, max, field) in [
            (1.5, 0.3, "ppo.swarm_clip.exponent"),
            (-0.1, 0.3, "ppo.swarm_clip.exponent"),
            (f32::NAN, 0.3, "ppo.swarm_clip.exponent"),
            (0.5, 0.05, "ppo.swarm_clip.max"),
            (0.5, f32::INFINITY, "ppo.swarm_clip.max"),
        ] {
            let cfg = PpoConfig {
                swarm_clip: Some(SwarmClip { exponent, max }),
                ..PpoConfig::default()
            };
            assert!(
                matches!(cfg.validate(), Err(RlError::Config { field: f, .. }) if f == field),
                "{exponent} {max}"
            );
        }
    }
}
