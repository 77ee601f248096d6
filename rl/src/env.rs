//! The environment interface every task implements (the arm, CartPole).
//!
//! Observations are written into a caller-owned buffer so that the rollout loop
//! allocates nothing per step. `terminated` and `truncated` are kept apart because PPO
//! treats them differently: a terminated episode has no future value, a truncated one is
//! bootstrapped from the value of its last observation.

/// What an environment consumes and produces; fixed for the lifetime of the env.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EnvSpec {
    /// Length of the observation vector.
    pub obs_dim: usize,
    /// The shape of the action.
    pub action: ActionSpace,
}

/// The action space: several independent categorical heads, or one diagonal Gaussian.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ActionSpace {
    /// One categorical head per entry, each with that many options (multi-discrete).
    Discrete(Vec<usize>),
    /// A real vector of this dimension.
    Continuous(usize),
}

/// One action, borrowed from the policy's output buffers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActionRef<'a> {
    /// One chosen option per categorical head.
    Discrete(&'a [u32]),
    /// The (unclipped) Gaussian sample; the env clips it to its own bounds.
    Continuous(&'a [f32]),
}

/// The outcome of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Transition {
    /// Reward for this step.
    pub reward: f32,
    /// The episode reached a terminal state (success or failure): no bootstrap.
    pub terminated: bool,
    /// The episode was cut by a step cap: bootstrap from the last observation.
    pub truncated: bool,
    /// The task was solved at this step (reaching the target; never for CartPole).
    pub success: bool,
}

/// A seeded, resettable environment.
pub trait Env {
    /// The observation and action shape.
    fn spec(&self) -> EnvSpec;
    /// Starts a new episode; the same seed gives the same episode, bit for bit.
    fn reset(&mut self, seed: u64, obs: &mut [f32]);
    /// Advances one step and writes the next observation into `obs`.
    fn step(&mut self, action: ActionRef<'_>, obs: &mut [f32]) -> Transition;
}
