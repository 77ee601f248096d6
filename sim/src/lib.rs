//! # swarm-sim: the swarm on one machine, through the chain's own consensus code
//!
//! N PPO workers learn in rounds on one machine without networking, and every global
//! step is the one a validator computes: signed `UpdateMsg`s, `build_template` with the
//! genesis rules (signatures, norm bound, staleness window, no replay), the genesis
//! aggregation and server optimizer, and the resulting `ModelState`. So the simulation's
//! learning curves are the chain's.
//!
//! Where it sits: a tool on top of the workspace (nothing depends on it), beside the node
//! rather than on it: it shares the node's learning side through `swarm-worker` (genesis,
//! the local model), reads real nodes only through `swarm-api`'s RPC client (`--nodes`),
//! and has no libp2p under it.
//!
//! ```text
//! genesis (devnet spec | file, + overrides)                          genesis
//!    |
//!    v
//! Swarm::round:  tip params --> N x Worker::run_round (2 threads)    swarm
//!                 --> N x UpdateMsg::sign (fresh keys) [+ Byzantine, late ones]
//!                 --> build_template(genesis, ledger, tip, candidates)
//!                 --> Ledger::push (new tip state)                   ledger
//!    |
//!    v
//! run_until: evaluate the tip every k rounds, stop at 90 % or a budget   run
//!    |
//!    v
//! experiment (N x seeds -> csv, svg, md) | byzantine (rules x attacks) | trust (a
//! Byzantine miner) | sybil (compute x pseudonyms) | nodes (real
//! swarm-node processes, the same evaluation)                         report, plot
//! leakage: shadow workers -> a probe of what one update tells of a robot's build
//! ```
//!
//! Modules: [`genesis`] (which chain), [`ledger`] (an in-memory `ChainView`), [`swarm`]
//! (the round), [`byzantine`] (harmful-but-valid updates), [`miner`] (a Byzantine miner's
//! blocks), [`run`] (stop rule, curve),
//! [`experiment`], [`attacks`], [`trust`] and [`sybil`] (the grids and their files), [`plot`] (SVG),
//! [`nodes`] (the same measurement against real node processes), [`leakage`] (the
//! attribute-inference attack on updates, with and without DP).

pub mod attacks;
pub mod byzantine;
pub mod error;
pub mod experiment;
pub mod genesis;
pub mod leakage;
pub mod ledger;
pub mod linkage;
pub mod miner;
pub mod nodes;
pub mod plot;
pub mod run;
pub mod swarm;
pub mod sybil;
pub mod trust;

pub use error::SimError;
pub use run::{CurvePoint, RunResult, StopRule, run_until};
pub use swarm::{NetworkConfig, RoundReport, Swarm};
