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

pub mod env;
