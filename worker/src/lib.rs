//! # swarm-worker: the learning side of a node, without networking
//!
//! Where it sits: between `swarm-rl` (environments, PPO) and `swarm-chain` (what a block
//! means), below both the node and the simulation, which share it so that a simulated
//! worker is the node's worker minus the wires. No libp2p, no threads, no clocks.
//!
//! ```text
//!  genesis.json --chain's GenesisConfig--> genesis::NodeGenesis (rl's arm, PPO, model
//!     checked against the chain's model section; initial params from rl's init)
//!  tip's global params --> local_model::LocalModel (+ own progress not yet on chain)
//!     --> layers::OwnModel::with_shared (+ the robot's private layers, if genesis keeps
//!     some layers local) --> Worker::run_round (rl) --> OwnModel::trained (the shared
//!     part) --> LocalModel::trained --> pending_update (norm-bounded)
//!     --> privacy::privatise (clip + Gaussian noise, when the node asks for DP)
//!     --> UpdateMsg::sign (the node's worker, the simulation's swarm)
//!  new tip --> LocalModel::rebase (carry the unsent progress onto it)
//! ```
//!
//! Modules: [`genesis`] (genesis.json into the chain's `Genesis` plus rl's configs, and
//! building consistent genesis files), [`layers`] (which layers the chain carries and the
//! robot's own full model), [`linkage`] (how the direction attacker on pseudonyms scores
//! a guess), [`local_model`] (the pipelining bookkeeping,
//! DESIGN.md §5), [`privacy`] (the Gaussian mechanism on an update before it is signed,
//! and the accountant of what the node's updates have spent), [`error`].

pub mod error;
pub mod genesis;
pub mod layers;
pub mod linkage;
pub mod local_model;
pub mod privacy;

pub use error::GenesisError;
pub use genesis::NodeGenesis;
pub use local_model::LocalModel;
