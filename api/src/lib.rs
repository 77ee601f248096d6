//! # swarm-api: the node's RPC as data
//!
//! Where it sits: between a running `swarm-node` and whatever reads it, with no
//! networking stack beyond one HTTP client. The node's RPC server (`swarm-node`'s
//! `rpc` module, axum) encodes the [`view`] structs from chain values; [`RpcClient`]
//! decodes the same structs. `swarm-cli`, the simulation's `--nodes` mode and the node's
//! tests read a node only through [`RpcClient`].
//!
//! ```text
//!  swarm-node: chain service, mempool, metrics --view::*::from_*--> JSON (rpc routes)
//!      --HTTP--> RpcClient::{status, block, headers, summaries, msg, model, ...}
//!      --> view::* --> swarm-cli (inspect), swarm-sim (nodes), node tests
//! ```
//!
//! Modules: [`view`] (every JSON value of the RPC, and the block ids routes take),
//! [`client`] (the blocking client), [`error`] (what a call fails with), [`launch`] (the
//! command line of a node on 127.0.0.1, for whoever starts one as a process).

pub mod client;
pub mod error;
pub mod launch;
pub mod view;

pub use client::RpcClient;
pub use error::RpcError;
pub use view::BlockId;
