//! `swarm-node`: the swarm-rl peer.
//!
//! Where it sits (DESIGN.md §2, §5): the node is the only crate where networking,
//! threads, clocks and files meet. Its tasks talk by messages:
//!
//! ```text
//!  peers <== gossip (updates, compact blocks), sync ==> network::EventLoop (owns the Swarm)
//!                                                        | NetworkEvent        ^ commands
//!                                                        v                     |
//!  router --updates--> mempool (task)        router --blocks--> compact --> chain_service
//!  router --connect/requests/orphans--> sync --blocks--> chain_service (std thread, Chain)
//!  chain_service --tip watch / ChainEvents--> mempool, miner, worker
//!  worker (PPO std thread) --signed UpdateMsg--> mempool + stem --> (peers' stems) --> updates topic
//!  miner (task + hash thread) --template/block--> chain_service --compact--> blocks topic
//!  hash thread --shares (genesis limits.shares)--> shares::ShareBook --key + shares--> worker
//!  rpc (axum) --queries--> chain_service, mempool, network, metrics
//! ```
//!
//! [`node::Node`] assembles and supervises them ([`supervisor`]). What the node shares
//! with the simulation lives below it, without libp2p: `swarm_worker` (genesis.json into
//! the chain's `Genesis` plus rl's configs; the worker's local model) and `swarm_api` (the
//! RPC's JSON views and the one client of the RPC, which `swarm-cli` uses). Arrows:
//! node -> worker, api, chain, consensus, rl.

mod atomic_file;
pub mod chain_service;
pub mod cli;
pub mod early_updates;
mod error;
pub mod identity;
pub mod inspect;
pub mod mempool;
pub mod mined_ids;
pub mod miner;
pub mod network;
pub mod node;
pub mod observe;
pub mod own_layers;
pub mod privacy;
pub mod round_log;
pub mod router;
pub mod shares;
pub mod stem;
pub mod supervisor;
pub mod worker;
// -- sync, compact blocks, RPC, metrics
pub mod compact;
pub mod fetch_slots;
pub mod metrics;
pub mod rpc;
pub mod sync;
pub mod wire;

pub use error::NodeError;
