//! `ArmConfig`: every physical and task parameter of the arm, in one serde struct.
//!
//! Genesis fixes the whole struct, so every node learns the same task. A node may then
//! apply a few local `--env KEY=VALUE` overrides ([`ArmConfig::with_overrides`]) for the
//! parameters in which similar but not identical robots differ (masses, motor gains, link
//! lengths within a few per cent). Anything that defines the task (action and reward
//! modes, the observation layout, the step cap, the target radius, joint limits, the
//! integration step) is refused, because a model trained on a different task is not an
//! update of the same model.

use rust_decimal::Decimal;
use serde::{Deserialize, Serialize};

use crate::RlError;
use crate::conv::ImageShape;

/// Number of joints (and moving links) of the arm.
pub const NUM_JOINTS: usize = 3;

/// How the policy's action drives the joint motor targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionMode {
    /// The seed paper's 3 options per joint: decrease / hold / increase the joint's target
    /// angle by `action_step` (`ActionSpace::Discrete([3, 3, 3])`, option 0 = decrease).
    Discrete,
    /// One real per joint: the target increment is `clip(a, -1, 1) * action_step`
    /// (`ActionSpace::Continuous(3)`).
    Continuous,
}

/// How a step is rewarded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardMode {
    /// The seed paper: +1 closer, -1 farther, 0 inside the dead band, `success_reward` for
    /// the step that reaches the target; terminates when the last three rewards sum below
    /// -1, or on success.
    Paper,
    /// Gymnasium Reacher: `-distance / reach - action_cost * |a|^2`; terminates on success.
    Dense,
}

/// Smallest image side of the pixel observation: below it the 1.5-pixel success radius
/// is most of the image.
pub const MIN_PIXELS: u32 = 16;
/// Largest image side of the pixel observation.
pub const MAX_PIXELS: u32 = 128;
/// Channels of the pixel observation: the arm this step, the arm the step before, the
/// target.
pub const PIXEL_CHANNELS: usize = 3;

fn is_zero(v: &u32) -> bool {
    *v == 0
}

/// The arm and its task. Lengths in metres, masses in kg, angles in radians, time in
/// seconds, torques in N·m. The motors are rapier's acceleration-based position motors:
/// each commands the joint acceleration `stiffness * (target - q) - damping * qdot`
/// (gains in 1/s² and 1/s, the same response for a light and a heavy link), with at most
/// `motor_max_force` of torque; masses matter through that cap, gravity and the coupling
/// between the links.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// Length of each moving link, base to tip. The reach is their sum.
    pub link_lengths: [f32; NUM_JOINTS],
    /// Mass of each link (a uniform rod).
    pub link_masses: [f32; NUM_JOINTS],
    /// Rod radius, only used for the links' inertia about their long axis.
    pub link_radius: f32,
    /// Planar (the default): all three joint axes along +z, the arm moves in the x-y plane,
    /// 15 observations. Spatial: joint 0 yaws a vertical first link about +y, joints 1 and
    /// 2 pitch the other two links (a column with a two-link arm on top, moving in 3-D),
    /// 18 observations (positions get a z).
    pub planar: bool,
    /// Observe the motor targets too (the default): the pending motion per joint and where
    /// the end effector will settle, 3 + 2 (planar) or 3 + 3 (spatial) more values. Without
    /// them the motion an action started is hidden state. `false` gives the 15 (18)-value
    /// layout.
    pub observe_motor_targets: bool,
    /// Observe pixels instead of the state: the side `S` of a square grey rendering of the
    /// arm and its target (`pixels` module): the arm this step, the arm the step before and
    /// the target as three channels, `S * S * 3` values, HWC. 0 (the default) observes the
    /// state vector. Planar arm only.
    #[serde(skip_serializing_if = "is_zero")]
    pub pixels: u32,
    /// `[min, max]` of each joint angle; motor targets and sampled targets stay inside.
    pub joint_limits: [[f32; 2]; NUM_JOINTS],
    /// Joint angles at the start of every episode (before `init_noise`). The default,
    /// a stretched arm, lets a greedy controller reach every target; from a curled start
    /// about 10 % of the targets behind the base need a detour, which the paper reward
    /// punishes.
    pub home_angles: [f32; NUM_JOINTS],
    /// Each start angle is `home + U(-init_noise, init_noise)`, clamped to the limits.
    pub init_noise: f32,
    /// Position-motor stiffness (1/s²): the natural frequency is its square root.
    pub motor_stiffness: f32,
    /// Position-motor damping (1/s): `2 * sqrt(stiffness)` is critical.
    pub motor_damping: f32,
    /// Largest torque a motor applies (N·m).
    pub motor_max_force: f32,
    /// Gravity on or off. When on it pulls along -y: in the planar arm's plane (a vertical
    /// arm), along the spatial arm's column. Off (the default) makes the planar arm a
    /// horizontal one.
    pub gravity: bool,
    /// Physics time step.
    pub dt: f32,
    /// Physics steps per env step; the control period is `dt * substeps`.
    pub substeps: u32,
    /// Rapier solver iterations per physics step (its internal substeps).
    pub solver_iterations: u32,
    /// Joint speed that maps to ±1 in the observation (larger speeds are clamped).
    pub max_joint_velocity: f32,
    /// Success when the end effector is within this distance of the target.
    pub target_radius: f32,
    /// Targets nearer the base than this fraction of the reach are rejected.
    pub min_target_fraction: f32,
    /// Targets nearer the start end-effector position than this are rejected, so no
    /// episode starts solved.
    pub min_target_start_distance: f32,
    /// Episode step cap (truncation).
    pub max_steps: u32,
    /// Largest change of a joint target angle per env step.
    pub action_step: f32,
    /// Discrete or continuous actions.
    pub action_mode: ActionMode,
    /// Paper or dense rewards.
    pub reward_mode: RewardMode,
    /// Paper reward: a distance change smaller than this (m) is rewarded 0.
    pub dead_band: f32,
    /// Paper reward: the reward of the step that reaches the target, in place of its +1.
    /// The paper's plain +1 makes success the end of an income stream (a policy earns more
    /// by approaching in small steps and drifting back than by arriving), so success must
    /// be worth more than the +1s a policy could farm instead; 1.0 gives the paper's rule.
    pub success_reward: f32,
    /// Dense reward: weight of the squared normalised action.
    pub action_cost: f32,
}

impl Default for ArmConfig {
    /// A 1 m horizontal arm with stiff position servos: a 0.1 rad change of a joint
    /// target is followed within about two 50 ms control periods, and a ramp of targets
    /// with a lag of ~0.02 rad, so a greedy controller reaches 100 % of targets (500 seeds) in
    /// a median of 12 steps (p90 17) (see the scripted-controller test). One physics step of 50 ms with 2
    /// rapier solver substeps per env step: the cheapest setting that still tracks (each
    /// solver substep costs ~5 us, see `benches/arm.rs`).
    fn default() -> Self {
        Self {
            link_lengths: [0.4, 0.35, 0.25],
            link_masses: [1.0, 0.7, 0.4],
            link_radius: 0.03,
            planar: true,
            observe_motor_targets: true,
            pixels: 0,
            joint_limits: [[-2.5, 2.5], [-2.5, 2.5], [-2.5, 2.5]],
            home_angles: [0.0, 0.0, 0.0],
            init_noise: 0.1,
            motor_stiffness: 30_000.0,
            motor_damping: 300.0,
            motor_max_force: 50.0,
            gravity: false,
            dt: 0.05,
            substeps: 1,
            solver_iterations: 2,
            max_joint_velocity: 10.0,
            target_radius: 0.05,
            min_target_fraction: 0.2,
            min_target_start_distance: 0.15,
            max_steps: 150,
            action_step: 0.1,
            action_mode: ActionMode::Discrete,
            reward_mode: RewardMode::Paper,
            dead_band: 0.001,
            success_reward: 10.0,
            action_cost: 0.1,
        }
    }
}

fn config_err(field: impl Into<String>, problem: impl Into<String>) -> RlError {
    RlError::Config {
        field: field.into(),
        problem: problem.into(),
    }
}

fn positive(field: &str, v: f32) -> Result<(), RlError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(config_err(
            field,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f32) -> Result<(), RlError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(config_err(
            field,
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

impl ArmConfig {
    /// The arm's reach: the sum of the link lengths.
    pub fn reach(&self) -> f32 {
        self.link_lengths.iter().sum()
    }

    /// Coordinates per position: 2 for the planar arm, 3 for the spatial one.
    pub fn position_dims(&self) -> usize {
        if self.planar { 2 } else { 3 }
    }

    /// The pixel observation's image shape (arm, last arm, target), if pixels are on.
    pub fn image(&self) -> Option<ImageShape> {
        let side = self.pixels as usize;
        (side > 0).then_some(ImageShape {
            height: side,
            width: side,
            channels: PIXEL_CHANNELS,
        })
    }

    /// Length of the observation vector: planar 20 (15 without the motor targets),
    /// spatial 24 (18); `pixels * pixels * 3` with pixels.
    pub fn obs_dim(&self) -> usize {
        if let Some(image) = self.image() {
            return image.len();
        }
        let dims = self.position_dims();
        let base = 3 * NUM_JOINTS + 3 * dims;
        if self.observe_motor_targets {
            base + NUM_JOINTS + dims
        } else {
            base
        }
    }

    /// The control period: simulated seconds per env step.
    pub fn control_period(&self) -> f32 {
        self.dt * self.substeps as f32
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RlError> {
        for i in 0..NUM_JOINTS {
            positive(&format!("link_lengths[{i}]"), self.link_lengths[i])?;
            positive(&format!("link_masses[{i}]"), self.link_masses[i])?;
            let [lo, hi] = self.joint_limits[i];
            let field = format!("joint_limits[{i}]");
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(config_err(
                    field,
                    format!("needs finite min < max, got [{lo}, {hi}]"),
                ));
            }
            if lo < -std::f32::consts::PI || hi > std::f32::consts::PI {
                return Err(config_err(
                    field,
                    format!("must lie in [-pi, pi], got [{lo}, {hi}]"),
                ));
            }
            let h = self.home_angles[i];
            if !(lo..=hi).contains(&h) {
                return Err(config_err(
                    format!("home_angles[{i}]"),
                    format!("{h} is outside the joint limits [{lo}, {hi}]"),
                ));
            }
        }
        positive("link_radius", self.link_radius)?;
        if self.pixels != 0 {
            if !(MIN_PIXELS..=MAX_PIXELS).contains(&self.pixels) {
                return Err(config_err(
                    "pixels",
                    format!(
                        "{} must be 0 (state) or an image side in {MIN_PIXELS}..={MAX_PIXELS}",
                        self.pixels
                    ),
                ));
            }
            if !self.planar {
                return Err(config_err(
                    "pixels",
                    "the rendering is of the planar arm only",
                ));
            }
        }
        non_negative("init_noise", self.init_noise)?;
        positive("motor_stiffness", self.motor_stiffness)?;
        non_negative("motor_damping", self.motor_damping)?;
        positive("motor_max_force", self.motor_max_force)?;
        positive("dt", self.dt)?;
        if self.dt > 0.1 {
            return Err(config_err(
                "dt",
                format!("must be <= 0.1 s, got {}", self.dt),
            ));
        }
        if !(1..=100).contains(&self.substeps) {
            return Err(config_err(
                "substeps",
                format!("must be in 1..=100, got {}", self.substeps),
            ));
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(config_err(
                "solver_iterations",
                format!("must be in 1..=64, got {}", self.solver_iterations),
            ));
        }
        positive("max_joint_velocity", self.max_joint_velocity)?;
        positive("target_radius", self.target_radius)?;
        let reach = self.reach();
        if self.target_radius >= 0.5 * reach {
            return Err(config_err(
                "target_radius",
                format!(
                    "must be below half the reach ({reach}), got {}",
                    self.target_radius
                ),
            ));
        }
        if !(self.min_target_fraction.is_finite() && (0.0..0.9).contains(&self.min_target_fraction))
        {
            return Err(config_err(
                "min_target_fraction",
                format!("must be in [0, 0.9), got {}", self.min_target_fraction),
            ));
        }
        non_negative("min_target_start_distance", self.min_target_start_distance)?;
        if self.min_target_start_distance >= reach {
            return Err(config_err(
                "min_target_start_distance",
                format!(
                    "must be below the reach ({reach}), got {}",
                    self.min_target_start_distance
                ),
            ));
        }
        if self.max_steps == 0 {
            return Err(config_err("max_steps", "must be >= 1"));
        }
        positive("action_step", self.action_step)?;
        if self.action_step > 1.0 {
            return Err(config_err(
                "action_step",
                format!("must be <= 1 rad, got {}", self.action_step),
            ));
        }
        non_negative("dead_band", self.dead_band)?;
        if !self.success_reward.is_finite() {
            return Err(config_err(
                "success_reward",
                format!("must be finite, got {}", self.success_reward),
            ));
        }
        non_negative("action_cost", self.action_cost)?;
        Ok(())
    }

    /// Applies one local override, checked against the value before this call.
    ///
    /// Prefer [`Self::with_overrides`], which checks every override against the genesis
    /// value, so repeating a key cannot walk a parameter out of its allowed band.
    /// On error `self` is unchanged.
    pub fn apply_override(&mut self, key: &str, value: &str) -> Result<(), RlError> {
        *self = self.with_overrides(&[(key, value)])?;
        Ok(())
    }

    /// This config (the genesis one) with the node's local overrides applied, each checked
    /// against this config's value. See [`OVERRIDABLE`] for the keys and their bands.
    pub fn with_overrides<K: AsRef<str>, V: AsRef<str>>(
        &self,
        overrides: &[(K, V)],
    ) -> Result<ArmConfig, RlError> {
        let mut out = self.clone();
        for (k, v) in overrides {
            out.override_from(self, k.as_ref(), v.as_ref())?;
        }
        out.validate()?;
        Ok(out)
    }

    fn override_from(&mut self, base: &ArmConfig, key: &str, value: &str) -> Result<(), RlError> {
        let (name, index) = split_key(key)?;
        let Some(rule) = OVERRIDABLE.iter().find(|r| r.key == name) else {
            let why = if TASK_FIELDS.contains(&name) {
                "defines the task and is fixed by genesis".to_string()
            } else {
                format!(
                    "is not a local override (allowed: {})",
                    OVERRIDABLE
                        .iter()
                        .map(|r| r.key)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            return Err(override_err(key, why));
        };
        let (base_vals, vals) = match name {
            "link_lengths" => (&base.link_lengths[..], &mut self.link_lengths[..]),
            "link_masses" => (&base.link_masses[..], &mut self.link_masses[..]),
            "link_radius" => (
                std::slice::from_ref(&base.link_radius),
                std::slice::from_mut(&mut self.link_radius),
            ),
            "motor_stiffness" => (
                std::slice::from_ref(&base.motor_stiffness),
                std::slice::from_mut(&mut self.motor_stiffness),
            ),
            "motor_damping" => (
                std::slice::from_ref(&base.motor_damping),
                std::slice::from_mut(&mut self.motor_damping),
            ),
            "motor_max_force" => (
                std::slice::from_ref(&base.motor_max_force),
                std::slice::from_mut(&mut self.motor_max_force),
            ),
            _ => return Err(override_err(key, "is not a local override")),
        };
        let parsed = parse_values(key, value)?;
        let targets: Vec<usize> = match index {
            Some(i) if i < vals.len() && vals.len() > 1 => vec![i],
            Some(i) => {
                return Err(override_err(
                    key,
                    format!(
                        "index {i} out of range (the field has {} values)",
                        vals.len()
                    ),
                ));
            }
            None => (0..vals.len()).collect(),
        };
        if parsed.len() != targets.len() {
            return Err(override_err(
                key,
                format!("got {} values, expected {}", parsed.len(), targets.len()),
            ));
        }
        // Check every value before writing any.
        let checked = targets
            .iter()
            .zip(&parsed)
            .map(|(&i, v)| rule.check(key, base_vals[i], v))
            .collect::<Result<Vec<f32>, RlError>>()?;
        for (&i, v) in targets.iter().zip(checked) {
            vals[i] = v;
        }
        Ok(())
    }
}

/// One overridable parameter and the band, as factors of the genesis value, it may take.
///
/// The factors are decimals, and the band is computed and compared in decimal: its edges
/// are the exact products of the factors and the genesis value's shortest decimal (as
/// genesis.json shows it), so the edge a user computes by hand, e.g.
/// `link_lengths.1=0.3675` for 1.05 x 0.35, is inside. (In f32, `0.35 * 1.05` rounds to
/// 0.36749998, and 0.3675, whose nearest f32 is 0.36750001, would fall outside.)
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OverrideRule {
    /// The field name (indexable fields also accept `name.I`).
    pub key: &'static str,
    /// Smallest allowed value as a factor of the genesis value (a decimal, e.g. `"0.95"`).
    pub min_factor: &'static str,
    /// Largest allowed value as a factor of the genesis value (a decimal, e.g. `"1.05"`).
    pub max_factor: &'static str,
}

impl OverrideRule {
    /// The allowed band `[lo, hi]` around the genesis value `base`, exactly.
    fn band(&self, key: &str, base: f32) -> Result<(Decimal, Decimal), RlError> {
        let overflows = || override_err(key, format!("band of the genesis value {base} overflows"));
        if !base.is_finite() {
            return Err(override_err(
                key,
                format!("genesis value {base} is not finite"),
            ));
        }
        // The shortest decimal that reads back as `base` (`{}` never uses an exponent).
        let b = Decimal::from_str_exact(&format!("{base}")).map_err(|_| overflows())?;
        let edge = |f: &str| {
            let f = exact_decimal(f)
                .ok_or_else(|| override_err(key, format!("bad band factor `{f}`")))?;
            // `Decimal` rounds a product that needs more than 28 decimal places (its
            // scale, otherwise the sum of the factors' scales): that one is refused.
            b.checked_mul(f)
                .filter(|p| p.is_zero() || p.scale() == b.scale() + f.scale())
                .ok_or_else(overflows)
        };
        let (a, z) = (edge(self.min_factor)?, edge(self.max_factor)?);
        // Without trailing zeros, as a user would type the edges.
        Ok((a.min(z).normalize(), a.max(z).normalize()))
    }

    /// `v` if it lies in the band around `base`, else an error naming the band as a user
    /// would type it.
    fn check(&self, key: &str, base: f32, v: &OverrideValue<'_>) -> Result<f32, RlError> {
        let (lo, hi) = self.band(key, base)?;
        match v.exact {
            Some(x) if lo <= x && x <= hi => Ok(v.value),
            _ => Err(override_err(
                key,
                format!(
                    "{} is outside the allowed band [{lo}, {hi}] ({}..{} x the genesis value {base})",
                    v.text, self.min_factor, self.max_factor
                ),
            )),
        }
    }
}

/// The physical parameters a node may change locally: what differs between similar robots.
pub const OVERRIDABLE: &[OverrideRule] = &[
    OverrideRule {
        key: "link_lengths",
        min_factor: "0.95",
        max_factor: "1.05",
    },
    OverrideRule {
        key: "link_masses",
        min_factor: "0.8",
        max_factor: "1.25",
    },
    OverrideRule {
        key: "link_radius",
        min_factor: "0.8",
        max_factor: "1.25",
    },
    OverrideRule {
        key: "motor_stiffness",
        min_factor: "0.8",
        max_factor: "1.25",
    },
    OverrideRule {
        key: "motor_damping",
        min_factor: "0.8",
        max_factor: "1.25",
    },
    OverrideRule {
        key: "motor_max_force",
        min_factor: "0.8",
        max_factor: "1.25",
    },
];

/// Fields that define the task (or the simulation's time base): never overridable.
const TASK_FIELDS: &[&str] = &[
    "planar",
    "observe_motor_targets",
    "joint_limits",
    "home_angles",
    "init_noise",
    "gravity",
    "dt",
    "substeps",
    "solver_iterations",
    "max_joint_velocity",
    "target_radius",
    "min_target_fraction",
    "min_target_start_distance",
    "max_steps",
    "action_step",
    "action_mode",
    "reward_mode",
    "dead_band",
    "success_reward",
    "action_cost",
];

fn override_err(key: &str, problem: impl Into<String>) -> RlError {
    RlError::Override {
        key: key.to_string(),
        problem: problem.into(),
    }
}

/// `name` or `name.I`.
fn split_key(key: &str) -> Result<(&str, Option<usize>), RlError> {
    match key.split_once('.') {
        None => Ok((key, None)),
        Some((name, idx)) => idx
            .parse::<usize>()
            .map(|i| (name, Some(i)))
            .map_err(|_| override_err(key, format!("`{idx}` is not an index"))),
    }
}

/// The decimal an f32 literal (`[+-]digits[.digits][e[+-]digits]`, as `f32::from_str`
/// reads it) denotes, exactly; `None` for `inf` and `NaN` and for a number that does not
/// fit a `Decimal` (a 96-bit magnitude at most 28 decimal places).
fn exact_decimal(text: &str) -> Option<Decimal> {
    match text.split_once(['e', 'E']) {
        // `from_scientific` rounds its mantissa to fit, so that must fit as it is.
        Some((mantissa, _)) => Decimal::from_str_exact(mantissa)
            .and_then(|_| Decimal::from_scientific(text))
            .ok(),
        None => Decimal::from_str_exact(text).ok(),
    }
}

/// One value of an override as typed: its text, the exact decimal it denotes (`None` for
/// `inf` and `NaN`, and for a finite number beyond the range of `Decimal`, which are
/// outside every band) and the f32 it sets.
#[derive(Debug, Clone, Copy)]
struct OverrideValue<'a> {
    text: &'a str,
    exact: Option<Decimal>,
    value: f32,
}

/// A number, or comma-separated numbers for a whole array field.
fn parse_values<'a>(key: &str, value: &'a str) -> Result<Vec<OverrideValue<'a>>, RlError> {
    value
        .split(',')
        .map(|s| {
            let text = s.trim();
            let value = text
                .parse::<f32>()
                .map_err(|_| override_err(key, format!("`{text}` is not a number")))?;
            let exact = exact_decimal(text);
            // 2^96 exceeds `Decimal::MAX`, so a value that large is outside every band.
            if exact.is_none() && value.is_finite() && value.abs() < 2f32.powi(96) {
                // A finite f32 literal is a decimal: this one does not fit a `Decimal`.
                return Err(override_err(
                    key,
                    format!(
                        "`{text}` has too many significant digits or decimal places \
                         (at most 28 of each)"
                    ),
                ));
            }
            Ok(OverrideValue { text, exact, value })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every banded value of the default genesis arm with its band's edges as a user
    /// computes them by hand (factor x genesis value, in decimal).
    const EDGES: &[(&str, &str, &str)] = &[
        ("link_lengths.0", "0.38", "0.42"),
        ("link_lengths.1", "0.3325", "0.3675"),
        ("link_lengths.2", "0.2375", "0.2625"),
        ("link_masses.0", "0.8", "1.25"),
        ("link_masses.1", "0.56", "0.875"),
        ("link_masses.2", "0.32", "0.5"),
        ("link_radius", "0.024", "0.0375"),
        ("motor_stiffness", "24000", "37500"),
        ("motor_damping", "240", "375"),
        ("motor_max_force", "40", "62.5"),
    ];

    fn refusal(key: &str, value: &str) -> RlError {
        match ArmConfig::default().with_overrides(&[(key, value)]) {
            Err(e @ RlError::Override { .. }) => e,
            other => panic!("{key}={value}: expected a refusal, got {other:?}"),
        }
    }

    /// `edge` moved outward by a millionth of itself, exactly (`0.3675` -> `0.3675003675`).
    fn just_outside(edge: &str, factor: &str) -> String {
        exact_decimal(edge)
            .and_then(|e| e.checked_mul(exact_decimal(factor)?))
            .unwrap()
            .normalize()
            .to_string()
    }

    #[test]
    fn values_are_read_exactly_in_the_forms_f32_accepts() {
        for (text, shown) in [
            ("0.3675", "0.3675"),
            ("+0.3675", "0.3675"),
            ("-2.50", "-2.5"),
            (".5", "0.5"),
            ("5.", "5"),
            ("007", "7"),
            ("1e3", "1000"),
            ("1e+3", "1000"),
            ("1E-2", "0.01"),
            ("36.75e-2", "0.3675"),
            ("36000", "36000"),
            ("-0", "0"),
            ("0.000", "0"),
        ] {
            let d = exact_decimal(text).unwrap_or_else(|| panic!("{text} is read"));
            assert_eq!(d.normalize().to_string(), shown, "{text}");
            assert_eq!(
                shown.parse::<f32>().unwrap(),
                text.parse::<f32>().unwrap(),
                "{text}: the same number f32 reads"
            );
        }
        let d = |t: &str| exact_decimal(t).unwrap();
        assert_eq!(d("0.3675"), d("3675e-4"));
        assert_eq!(d("-0"), d("0"));
        assert!(d("0.36750001") > d("0.3675"));
        assert!(d("0.36749999") < d("0.3675"));
        // Not exact in a `Decimal`: never rounded into a band.
        for inexact in [
            "inf",
            "NaN",
            "1e-29",
            "1e30",
            &format!("0.3675{}1", "0".repeat(30)),
            &format!("0.3675{}1e0", "0".repeat(30)),
        ] {
            assert_eq!(exact_decimal(inexact), None, "{inexact}");
        }
        // Beyond the range of `Decimal` is outside every band; too fine is refused as such.
        assert!(
            refusal("motor_damping", "1e30")
                .to_string()
                .contains("1e30 is outside the allowed band [240, 375]")
        );
        assert!(
            refusal("link_lengths.1", &format!("0.3675{}1", "0".repeat(30)))
                .to_string()
                .contains("too many significant digits or decimal places")
        );
    }

    #[test]
    fn the_table_covers_every_banded_key() {
        for rule in OVERRIDABLE {
            assert!(
                EDGES
                    .iter()
                    .any(|(k, ..)| k.split('.').next() == Some(rule.key)),
                "{} has no edge case",
                rule.key
            );
        }
    }

    #[test]
    fn both_exact_edges_are_accepted_for_every_banded_key() {
        let genesis = ArmConfig::default();
        for &(key, lo, hi) in EDGES {
            for edge in [lo, hi] {
                let local = genesis
                    .with_overrides(&[(key, edge)])
                    .unwrap_or_else(|e| panic!("{key}={edge} refused: {e}"));
                let (name, index) = split_key(key).unwrap();
                let set = serde_json::to_value(&local).unwrap()[name].clone();
                let set = match index {
                    Some(i) => set[i].as_f64().unwrap(),
                    None => set.as_f64().unwrap(),
                };
                assert_eq!(set as f32, edge.parse::<f32>().unwrap(), "{key}={edge}");
            }
        }
        // The reported case, and a whole array at its edges.
        let local = genesis
            .with_overrides(&[("link_lengths", "0.38, 0.3675,0.2625")])
            .unwrap();
        assert_eq!(local.link_lengths, [0.38, 0.3675, 0.2625]);
    }

    #[test]
    fn just_outside_either_edge_is_refused_naming_the_key_and_the_band() {
        for &(key, lo, hi) in EDGES {
            for outside in [just_outside(lo, "0.999999"), just_outside(hi, "1.000001")] {
                let e = refusal(key, &outside);
                let RlError::Override { key: k, problem } = &e else {
                    unreachable!()
                };
                assert_eq!(k, key);
                assert!(
                    problem.starts_with(&format!(
                        "{outside} is outside the allowed band [{lo}, {hi}] ("
                    )),
                    "{e}"
                );
            }
        }
        assert_eq!(
            refusal("link_lengths.1", "0.36750001").to_string(),
            "env override `link_lengths.1`: 0.36750001 is outside the allowed band \
             [0.3325, 0.3675] (0.95..1.05 x the genesis value 0.35)"
        );
        assert!(
            refusal("motor_damping", "inf")
                .to_string()
                .contains("inf is outside the allowed band [240, 375]")
        );
        assert!(
            refusal("motor_damping", &format!("300.{}", "3".repeat(40)))
                .to_string()
                .contains("too many significant digits")
        );
    }
}
