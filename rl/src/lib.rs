//! # swarm-rl: the learning half
//!
//! Where this crate sits in the data flow of one round (see `DESIGN.md` §2):
//!
//! ```text
//! global params (Vec<f32>) --> [policy: MLP actor + critic] --> rollout on local envs
//!        ^                                                         |
//!        |                                                  [ppo: GAE + epochs]
//!   node / chain                                                    |
//!        '------------- Update = base_params - new_params <---------'
//! ```
//!
//! It knows nothing of chains or networks: a model is a flat `Vec<f32>` in a fixed
//! layout (actor, then critic), and the only values that cross into the node are that
//! vector, the update, and episode statistics.
//!
//! Modules, in data-flow order:
//!
//! - [`env`]: the `Env` trait; [`arm`] (the task) and [`cartpole`] (the PPO check) implement it.
//! - [`rollout`]: several envs stepped in lock-step by the policy, with auto-reset.
//! - [`policy`]: the actor-critic, its flat parameter layout and deterministic init.
//! - [`nn`] (MLP forward/backward over `gemm`, with an optional [`conv`] front for pixels), [`dist`] (categorical and Gaussian heads),
//!   [`adam`]: the pieces the policy and the update are built from.
//! - [`ppo`]: GAE and the clipped-surrogate epochs.
//! - [`round`]: what the node calls: `Worker::run_round` and `evaluate`.
//! - [`config`]: `PpoConfig` and `ModelConfig`, the JSON genesis carries.
//! - [`ftz`]: flush-to-zero for training threads (never for chain arithmetic).

pub mod adam;
pub mod arm;
pub mod cartpole;
pub mod config;
pub mod conv;
pub mod dist;
pub mod env;
pub mod error;
pub mod ftz;
pub mod gemm;
pub mod nn;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod round;
mod simd;

pub use error::RlError;
