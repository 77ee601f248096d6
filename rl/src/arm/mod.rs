//! The 3-joint arm every node learns to steer: a fixed base and three links in rapier,
//! with a random target each episode.
//!
//! Where it sits: `ArmEnv::step` is the first arrow of a round (`arm.step -> rollout`,
//! `DESIGN.md` §2); the PPO worker drives it through the [`Env`] trait.
//!
//! - [`config`]: `ArmConfig`, every parameter, genesis-fixed, with the node-local overrides.
//! - [`task`]: kinematics, target sampling, the observation layout, reward and termination
//!   as pure functions.
//! - `sim`: the rapier world (multibody revolute joints with limits and position motors).
//!
//! An action moves the three motor *targets* (clamped to the joint limits); the motors
//! then pull the joints towards them for `substeps` physics steps. The planar
//! observation (20 values, see [`task::obs_index`]) is
//! `[cos q0..q2, sin q0..q2, qdot0..2 / max_vel (clamped), ee.xy / reach,
//! target.xy / reach, (target - ee).xy / reach, pending0..2, (target - settle).xy / reach]`
//! where `pending_i = clamp((joint_target_i - q_i) / (2 * action_step), -1, 1)` and
//! `settle` is the forward kinematics of the motor targets; `observe_motor_targets =
//! false` drops the last five (15 values). The spatial arm (`planar = false`) gives the
//! same with xyz positions (24, or 18 values). With `pixels = S` the observation is instead
//! an `S x S x 3` rendering ([`pixels`]: the arm this step and the last, the target).

pub mod config;
pub mod pixels;
mod sim;
pub mod task;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use config::{ActionMode, ArmConfig, NUM_JOINTS, OVERRIDABLE, OverrideRule, RewardMode};
pub use task::{ArmState, OBS_DIM, Point, RewardRule, SPATIAL_OBS_DIM, Tally};

use crate::RlError;
use crate::env::{ActionRef, ActionSpace, Env, EnvSpec, Transition};
use sim::ArmSim;

/// The arm environment: one rapier arm and its reaching task.
#[derive(Debug)]
pub struct ArmEnv {
    cfg: ArmConfig,
    rule: RewardRule,
    sim: ArmSim,
    /// The motor target angle of each joint.
    joint_targets: [f32; NUM_JOINTS],
    /// Where the end effector should go.
    target: Point,
    /// The physical state after the last reset or step.
    state: ArmState,
    tally: Tally,
    /// Pixel observation only: the last rendered arm, then the episode's target (rendered
    /// at reset), `2 * pixels^2` values (else empty).
    frame: Vec<f32>,
}

impl ArmEnv {
    /// An arm for a config (validated here). Call [`Env::reset`] before the first step.
    pub fn new(cfg: ArmConfig) -> Result<Self, RlError> {
        cfg.validate()?;
        let q0 = cfg.home_angles;
        let sim = ArmSim::new(&cfg, &q0);
        let (q, qd, ee) = sim.read();
        let target = ee;
        Ok(Self {
            rule: RewardRule::from_config(&cfg),
            sim,
            joint_targets: q0,
            target,
            state: ArmState { q, qd, ee },
            tally: Tally::new(0.0),
            frame: vec![0.0; 2 * (cfg.pixels as usize).pow(2)],
            cfg,
        })
    }

    /// The config this arm was built from.
    pub fn config(&self) -> &ArmConfig {
        &self.cfg
    }

    /// The episode's target position (`z = 0` for the planar arm).
    pub fn target(&self) -> Point {
        self.target
    }

    /// Joint angles, velocities and end-effector position after the last reset or step.
    pub fn state(&self) -> ArmState {
        self.state
    }

    /// The motor target angles.
    pub fn joint_targets(&self) -> [f32; NUM_JOINTS] {
        self.joint_targets
    }

    /// Distance from the end effector to the target.
    pub fn distance(&self) -> f32 {
        task::distance(self.state.ee, self.target)
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> u32 {
        self.tally.steps
    }

    /// The scripted greedy baseline's discrete action for the current state (see
    /// [`task::greedy_action`]).
    pub fn greedy_action(&self) -> [u32; NUM_JOINTS] {
        task::greedy_action(&self.cfg, &self.joint_targets, self.target)
    }

    /// Writes the observation. Pixels: renders this step's arm as channel 0, the one before
    /// as channel 1 (`fresh`, a reset: this step's again) and the target as channel 2.
    fn write_obs(&mut self, obs: &mut [f32], fresh: bool) {
        if self.cfg.pixels == 0 {
            task::write_observation(
                &self.cfg,
                &self.state,
                &self.joint_targets,
                self.target,
                obs,
            );
            return;
        }
        let size = self.cfg.pixels as usize;
        let obs = &mut obs[..self.cfg.obs_dim()];
        let (arm, target) = self.frame.split_at_mut(size * size);
        if !fresh {
            for (px, &prev) in obs.chunks_exact_mut(config::PIXEL_CHANNELS).zip(arm.iter()) {
                px[1] = prev;
            }
        }
        pixels::render_arm(&self.cfg, &self.state.q, size, arm);
        if fresh {
            pixels::render_target(&self.cfg, self.target, size, target);
        }
        let channels = obs.chunks_exact_mut(config::PIXEL_CHANNELS);
        for (px, (&now, &t)) in channels.zip(arm.iter().zip(target.iter())) {
            px[0] = now;
            if fresh {
                px[1] = now;
            }
            px[2] = t;
        }
    }

    /// The target increment of each joint, normalised to [-1, 1] (times `action_step` is
    /// the change in radians). An action of the wrong kind or length holds the targets
    /// (the policy is built from `spec()`, so this only guards against misuse); a
    /// non-finite continuous component counts as 0.
    fn increments(&self, action: ActionRef<'_>) -> [f32; NUM_JOINTS] {
        match (self.cfg.action_mode, action) {
            (ActionMode::Discrete, ActionRef::Discrete(a)) if a.len() == NUM_JOINTS => {
                debug_assert!(a.iter().all(|&o| o < 3), "discrete options are 0, 1, 2");
                std::array::from_fn(|i| match a[i] {
                    0 => -1.0,
                    1 => 0.0,
                    _ => 1.0,
                })
            }
            (ActionMode::Continuous, ActionRef::Continuous(a)) if a.len() == NUM_JOINTS => {
                std::array::from_fn(|i| {
                    if a[i].is_finite() {
                        a[i].clamp(-1.0, 1.0)
                    } else {
                        0.0
                    }
                })
            }
            _ => {
                debug_assert!(false, "action does not match the arm's action space");
                [0.0; NUM_JOINTS]
            }
        }
    }
}

impl Env for ArmEnv {
    fn spec(&self) -> EnvSpec {
        EnvSpec {
            obs_dim: self.cfg.obs_dim(),
            action: match self.cfg.action_mode {
                ActionMode::Discrete => ActionSpace::Discrete(vec![3; NUM_JOINTS]),
                ActionMode::Continuous => ActionSpace::Continuous(NUM_JOINTS),
            },
        }
    }

    /// Rebuilds the world, so the episode depends on `seed` alone: the start angles come
    /// first from `ChaCha8(seed)`, then the target.
    fn reset(&mut self, seed: u64, obs: &mut [f32]) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let q0 = task::sample_start(&self.cfg, &mut rng);
        self.sim.rebuild(&self.cfg, &q0);
        self.joint_targets = q0;
        let (q, qd, ee) = self.sim.read();
        self.state = ArmState { q, qd, ee };
        self.target = task::sample_target(&self.cfg, ee, &mut rng);
        self.tally = Tally::new(self.distance());
        self.write_obs(obs, true);
    }

    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Transition {
        let inc = self.increments(action);
        let mut action_sq = 0.0;
        for (i, a) in inc.iter().enumerate() {
            let [lo, hi] = self.cfg.joint_limits[i];
            self.joint_targets[i] =
                (self.joint_targets[i] + a * self.cfg.action_step).clamp(lo, hi);
            action_sq += a * a;
        }
        self.sim.set_targets(&self.joint_targets);
        self.sim.step();
        let (q, qd, ee) = self.sim.read();
        self.state = ArmState { q, qd, ee };
        self.write_obs(obs, false);
        let dist = self.distance();
        task::score_step(&self.rule, &mut self.tally, dist, action_sq)
    }
}
