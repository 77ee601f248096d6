//! `swarm-node`: the swarm-rl peer.
//!
//! Where it sits (DESIGN.md §2, §5): the node is the only crate where networking,
//! threads, clocks and files meet. Its tasks talk by messages:
//!
//! ```text
//!            gossip (updates, compact blocks), sync requests
//!  peers <==========================================> network::EventLoop (owns the Swarm)
//!                                                        |  NetworkEvent   ^ Command
//!                                                        v                 |
//!            chain service / mempool / worker / miner / RPC (next step) --+
//! ```
//!
//! This step provides the network layer ([`network`]) and the command line ([`cli`]);
//! the chain service, mempool, worker, miner, sync and RPC plug into
//! [`network::NetworkClient`] and [`network::NetworkEvent`].

pub mod cli;
mod error;
pub mod identity;
pub mod network;

pub use error::NodeError;
