//! The task around the physics, as pure functions: kinematics, target sampling, the
//! observation layout, and the reward and termination rules.
//!
//! Kept free of rapier so that the rules can be tested on hand-made distances and the
//! scripted controller can plan with the same kinematics the targets come from.

use rand::Rng;

use super::config::{ArmConfig, NUM_JOINTS, RewardMode};
use crate::env::Transition;

/// Length of the planar observation vector with the default config (motor targets
/// observed); 15 without them.
pub const OBS_DIM: usize = 20;

/// Length of the spatial observation vector with motor targets observed; 18 without.
pub const SPATIAL_OBS_DIM: usize = 24;

/// A position: `[x, y, z]`; `z` is 0 for the planar arm.
pub type Point = [f32; 3];

/// Offsets into the observation vector (see [`write_observation`]); `dims` is 2 for the
/// planar arm and 3 for the spatial one.
pub mod obs_index {
    /// `cos(q_i)`, i = 0..3.
    pub const COS: usize = 0;
    /// `sin(q_i)`, i = 0..3.
    pub const SIN: usize = 3;
    /// `clamp(qdot_i / max_joint_velocity, -1, 1)`, i = 0..3.
    pub const VEL: usize = 6;
    /// End-effector position / reach (`dims` values).
    pub const EE: usize = 9;
    /// Target position / reach (`dims` values).
    pub const fn target(dims: usize) -> usize {
        EE + dims
    }
    /// `(target - end effector) / reach` (`dims` values).
    pub const fn delta(dims: usize) -> usize {
        EE + 2 * dims
    }
    /// With `observe_motor_targets`: per joint
    /// `clamp((joint_target - q) / (PENDING_STEPS * action_step), -1, 1)`, the motion the
    /// motors have yet to make (3 values).
    pub const fn pending(dims: usize) -> usize {
        EE + 3 * dims
    }
    /// With `observe_motor_targets`: `(target - fk(joint_targets)) / reach`, where the end
    /// effector will settle relative to the target (`dims` values).
    pub const fn settle_delta(dims: usize) -> usize {
        EE + 3 * dims + 3
    }
}

/// Forward kinematics: the end-effector position for joint angles `q` (each relative to
/// its parent link).
///
/// Planar: at `q = 0` the arm lies along +x; positive angles turn it counter-clockwise
/// about +z. Spatial: link 0 is a vertical column of height `lengths[0]` yawed by `q[0]`
/// about +y; links 1 and 2 pitch up (about their local +z) by `q[1]`, `q[1] + q[2]` from
/// the horizontal, and at `q = 0` point along +x.
pub fn forward_kinematics(
    planar: bool,
    lengths: &[f32; NUM_JOINTS],
    q: &[f32; NUM_JOINTS],
) -> Point {
    if planar {
        let (mut x, mut y, mut phi) = (0.0f32, 0.0f32, 0.0f32);
        for (l, qi) in lengths.iter().zip(q) {
            phi += qi;
            x += l * phi.cos();
            y += l * phi.sin();
        }
        [x, y, 0.0]
    } else {
        let (p1, p2) = (q[1], q[1] + q[2]);
        let r = lengths[1] * p1.cos() + lengths[2] * p2.cos();
        let h = lengths[0] + lengths[1] * p1.sin() + lengths[2] * p2.sin();
        let (s0, c0) = q[0].sin_cos();
        [r * c0, h, -r * s0]
    }
}

/// Euclidean distance between two points.
pub fn distance(a: Point, b: Point) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Start joint angles: `home + U(-init_noise, init_noise)`, clamped to the limits.
pub fn sample_start(cfg: &ArmConfig, rng: &mut impl Rng) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|i| {
        let noise = if cfg.init_noise > 0.0 {
            rng.random_range(-cfg.init_noise..=cfg.init_noise)
        } else {
            0.0
        };
        let [lo, hi] = cfg.joint_limits[i];
        (cfg.home_angles[i] + noise).clamp(lo, hi)
    })
}

/// Attempts before [`sample_target`] accepts a sample that breaks the distance rules.
const TARGET_ATTEMPTS: usize = 1000;

/// A target inside the reachable workspace: the forward kinematics of joint angles drawn
/// uniformly within the limits, rejected while nearer the base than
/// `min_target_fraction * reach` or nearer the start end effector than
/// `min_target_start_distance`. Reachable by construction (the motors can hold any
/// angle inside the limits). After `TARGET_ATTEMPTS` rejections the last sample is
/// kept, which a validated config makes vanishingly rare.
pub fn sample_target(cfg: &ArmConfig, start_ee: Point, rng: &mut impl Rng) -> Point {
    let min_base = cfg.min_target_fraction * cfg.reach();
    let mut p = [0.0; 3];
    for _ in 0..TARGET_ATTEMPTS {
        let q: [f32; NUM_JOINTS] = std::array::from_fn(|i| {
            let [lo, hi] = cfg.joint_limits[i];
            rng.random_range(lo..=hi)
        });
        p = forward_kinematics(cfg.planar, &cfg.link_lengths, &q);
        if distance(p, [0.0; 3]) >= min_base
            && distance(p, start_ee) >= cfg.min_target_start_distance
        {
            break;
        }
    }
    p
}

/// The physical state the observation is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Joint angles.
    pub q: [f32; NUM_JOINTS],
    /// Joint angular velocities.
    pub qd: [f32; NUM_JOINTS],
    /// End-effector position.
    pub ee: Point,
}

/// Writes the observation, `cfg.obs_dim()` values (layout in [`obs_index`]).
///
/// Every entry lies in [-1, 1] except the two differences, which lie in [-2, 2]:
/// positions are bounded because the end effector, the target and the settle point are
/// within reach, velocities and the pending motion because they are clamped. The motor
/// targets are part of the state (an action moves them, the joints follow within about
/// two steps), so with `observe_motor_targets` the policy sees them as the pending motion
/// per joint and as where the end effector will settle relative to the target.
pub fn write_observation(
    cfg: &ArmConfig,
    state: &ArmState,
    joint_targets: &[f32; NUM_JOINTS],
    target: Point,
    obs: &mut [f32],
) {
    let dims = cfg.position_dims();
    let obs = &mut obs[..cfg.obs_dim()];
    let inv_reach = 1.0 / cfg.reach();
    let inv_pending = 1.0 / (PENDING_STEPS * cfg.action_step);
    for i in 0..NUM_JOINTS {
        let (s, c) = state.q[i].sin_cos();
        obs[obs_index::COS + i] = c;
        obs[obs_index::SIN + i] = s;
        obs[obs_index::VEL + i] = (state.qd[i] / cfg.max_joint_velocity).clamp(-1.0, 1.0);
    }
    // The clamps on positions only guard against the float error of a stretched arm.
    let norm = |v: f32| (v * inv_reach).clamp(-1.0, 1.0);
    for k in 0..dims {
        let (ee, t) = (norm(state.ee[k]), norm(target[k]));
        obs[obs_index::EE + k] = ee;
        obs[obs_index::target(dims) + k] = t;
        obs[obs_index::delta(dims) + k] = t - ee;
    }
    if cfg.observe_motor_targets {
        for i in 0..NUM_JOINTS {
            obs[obs_index::pending(dims) + i] =
                ((joint_targets[i] - state.q[i]) * inv_pending).clamp(-1.0, 1.0);
        }
        let settle = forward_kinematics(cfg.planar, &cfg.link_lengths, joint_targets);
        for k in 0..dims {
            obs[obs_index::settle_delta(dims) + k] = norm(target[k]) - norm(settle[k]);
        }
    }
}

/// The pending motion `joint_target - q` is observed in units of this many action steps.
pub const PENDING_STEPS: f32 = 2.0;

/// The reward and termination rule, with the parameters it needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardRule {
    /// Paper or dense.
    pub mode: RewardMode,
    /// Success radius (m).
    pub target_radius: f32,
    /// Paper: distance changes below this are rewarded 0.
    pub dead_band: f32,
    /// Paper: the reward of the successful step (instead of its +1).
    pub success_reward: f32,
    /// Dense: weight of the squared action.
    pub action_cost: f32,
    /// Dense: distances are divided by it.
    pub reach: f32,
    /// Step cap.
    pub max_steps: u32,
}

impl RewardRule {
    /// The rule a config defines.
    pub fn from_config(cfg: &ArmConfig) -> Self {
        Self {
            mode: cfg.reward_mode,
            target_radius: cfg.target_radius,
            dead_band: cfg.dead_band,
            success_reward: cfg.success_reward,
            action_cost: cfg.action_cost,
            reach: cfg.reach(),
            max_steps: cfg.max_steps,
        }
    }
}

/// What the rule remembers within an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tally {
    /// Distance to the target after the previous step (or at reset).
    pub prev_dist: f32,
    /// The last three paper rewards, newest last (zeros before the episode's third step,
    /// so two -1 in the first two steps already end it).
    pub last_rewards: [f32; 3],
    /// Steps taken in this episode.
    pub steps: u32,
}

impl Tally {
    /// The tally at the start of an episode whose end effector is `dist` from the target.
    pub fn new(dist: f32) -> Self {
        Self {
            prev_dist: dist,
            last_rewards: [0.0; 3],
            steps: 0,
        }
    }
}

/// The seed paper's step reward: +1 if the distance shrank by more than `dead_band`, -1 if
/// it grew by more than `dead_band`, else 0.
pub fn paper_reward(prev_dist: f32, dist: f32, dead_band: f32) -> f32 {
    let change = dist - prev_dist;
    if change < -dead_band {
        1.0
    } else if change > dead_band {
        -1.0
    } else {
        0.0
    }
}

/// The seed paper's failure rule: the last three rewards sum below -1.
pub fn paper_failed(last_rewards: &[f32; 3]) -> bool {
    last_rewards.iter().sum::<f32>() < -1.0
}

/// Scores one step that left the end effector `dist` from the target, with the squared
/// norm of the normalised action (each component in [-1, 1]) for the dense action cost.
///
/// Success (within `target_radius`) terminates in both modes, and in paper mode earns
/// `success_reward` instead of the step's +1/0/-1 (the failure window records the sign
/// rule's value, which does not matter as the episode ends). The paper's failure rule
/// terminates only in paper mode; otherwise reaching `max_steps` truncates. A step that
/// both succeeds and hits the cap is terminated, not truncated.
pub fn score_step(rule: &RewardRule, tally: &mut Tally, dist: f32, action_sq: f32) -> Transition {
    tally.steps += 1;
    let success = dist <= rule.target_radius;
    let (reward, failed) = match rule.mode {
        RewardMode::Paper => {
            let r = paper_reward(tally.prev_dist, dist, rule.dead_band);
            tally.last_rewards = [tally.last_rewards[1], tally.last_rewards[2], r];
            let failed = paper_failed(&tally.last_rewards);
            (if success { rule.success_reward } else { r }, failed)
        }
        RewardMode::Dense => (-dist / rule.reach - rule.action_cost * action_sq, false),
    };
    tally.prev_dist = dist;
    let terminated = success || failed;
    Transition {
        reward,
        terminated,
        truncated: !terminated && tally.steps >= rule.max_steps,
        success,
    }
}

/// The scripted baseline for the discrete action mode: of the 27 actions, the one whose
/// new motor targets put the forward-kinematics end effector nearest `goal`.
///
/// It plans on the motor targets, not on the physics, so that it reaches the targets
/// (100 % of 500 seeds with the default config, median 12 steps) shows the motors
/// follow their targets and the action step is fine enough: the task is solvable, and
/// this is the reference a learned policy is compared with.
pub fn greedy_action(cfg: &ArmConfig, joint_targets: &[f32; NUM_JOINTS], goal: Point) -> [u32; 3] {
    let mut best = ([1; NUM_JOINTS], f32::MAX);
    for code in 0..27u32 {
        let a = [code % 3, code / 3 % 3, code / 9];
        let q: [f32; NUM_JOINTS] = std::array::from_fn(|i| {
            let [lo, hi] = cfg.joint_limits[i];
            let step = match a[i] {
                0 => -cfg.action_step,
                1 => 0.0,
                _ => cfg.action_step,
            };
            (joint_targets[i] + step).clamp(lo, hi)
        });
        let d = distance(forward_kinematics(cfg.planar, &cfg.link_lengths, &q), goal);
        if d < best.1 {
            best = (a, d);
        }
    }
    best.0
}
