//! The crate's one error type. Network failures surface here as plain values so the
//! node's tasks (chain service, worker, RPC) can report them without depending on libp2p
//! error types.

use std::io;
use std::path::PathBuf;

/// Everything that can go wrong in the node.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The chain id is not a non-empty lowercase hex string (it names the gossip topics and
    /// the sync protocol, so every node must spell it identically).
    #[error("invalid chain id {got:?}: expected {expected}")]
    ChainId {
        /// The string given.
        got: String,
        /// What a chain id must look like.
        expected: &'static str,
    },
    /// The transport (TCP + noise + yamux) could not be built.
    #[error("transport setup failed: {0}")]
    Transport(String),
    /// A behaviour (gossipsub, mDNS, ...) rejected its configuration.
    #[error("network behaviour setup failed: {0}")]
    Behaviour(String),
    /// Listening on an address failed (busy port, bad address).
    #[error("cannot listen on {addr}: {reason}")]
    Listen {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// Starting a dial failed.
    #[error("cannot dial {addr}: {reason}")]
    Dial {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// The network event loop has stopped, so the command could not be delivered.
    #[error("the network task has stopped")]
    NetworkStopped,
    /// Gossipsub refused to publish (no subscribed peers, duplicate, too large, ...).
    #[error("publish failed: {0}")]
    Publish(String),
    /// A payload is larger than the configured limit.
    #[error("{what} is {got} bytes, limit {expected}")]
    TooLarge {
        /// Which payload.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The limit.
        expected: usize,
    },
    /// An outbound request failed (timeout, closed connection, oversize response, ...).
    #[error("request to {peer} failed: {reason}")]
    Request {
        /// The peer asked.
        peer: String,
        /// Why.
        reason: String,
    },
    /// A peer relayed a compact block but could not serve all the updates it named (it may
    /// no longer hold them: the block is ignored, the peer is not penalised).
    #[error(
        "{peer} relayed block {block} but lacks {missing} of the {asked} updates it was asked for"
    )]
    PeerLacksUpdates {
        /// The relayer.
        peer: String,
        /// The block.
        block: String,
        /// Updates still missing after its answer.
        missing: usize,
        /// Updates asked of it.
        asked: usize,
    },
    /// A response was sent for an inbound request that is unknown or has already timed out.
    #[error("inbound request {0} is unknown or expired")]
    UnknownRequest(String),
    /// A command-line argument is malformed.
    #[error("invalid {flag} {got:?}: expected {expected}")]
    Arg {
        /// The flag.
        flag: &'static str,
        /// The value given.
        got: String,
        /// What it should look like.
        expected: &'static str,
    },
    /// The node key file in the data dir is malformed.
    #[error(
        "node key {path} is {got} bytes, expected {expected} (delete it to make a new identity)"
    )]
    NodeKey {
        /// The file.
        path: String,
        /// Its size.
        got: usize,
        /// The size of an ed25519 secret.
        expected: usize,
    },
    /// A node service (chain thread, mempool, worker, miner) has stopped, so a request to it
    /// could not be answered.
    #[error("the {0} service has stopped")]
    ServiceStopped(&'static str),
    /// An essential task ended while the node was running.
    #[error("essential task {name} {how}")]
    TaskDied {
        /// The task.
        name: &'static str,
        /// `panicked` or `exited`.
        how: &'static str,
    },
    /// A chain rule, genesis or store error.
    #[error(transparent)]
    Chain(#[from] swarm_chain::ChainError),
    /// An error of the learning crate (configuration, shapes).
    #[error(transparent)]
    Rl(#[from] swarm_rl::RlError),
    /// genesis.json is inconsistent with the rl crate (a section does not parse, or the
    /// model the config describes is not the one rl builds).
    #[error("genesis field `{field}`: {problem}")]
    Genesis {
        /// Path of the field, e.g. `arm.max_steps` or `model.param_count`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An I/O error outside the network (files, signals).
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The error.
        source: io::Error,
    },
    // -- sync/wire/rpc
    /// A sync-protocol payload is malformed (bad tag, a chain value that does not decode).
    #[error("malformed {what}: {reason}")]
    Wire {
        /// Which payload.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A sync-protocol payload claims more items than the protocol allows (checked before
    /// allocating).
    #[error("{what}: {got} items, expected at most {expected}")]
    WireLimit {
        /// Which list.
        what: &'static str,
        /// The count claimed.
        got: u64,
        /// The protocol bound.
        expected: u64,
    },
    // -- inspection (swarm-cli)
    /// `swarm-cli` was given neither `--rpc` nor `--data-dir`.
    #[error(
        "name the chain to inspect: --rpc URL (a running node) or --data-dir DIR (a stopped node)"
    )]
    NoSource,
    /// The thing asked for does not exist (a block, a message, a height).
    #[error("{0} not found")]
    NotFound(String),
    /// The data directory holds no chain store.
    #[error("no chain store in {dir} ({file} does not exist)")]
    NoStore {
        /// The data dir.
        dir: PathBuf,
        /// The store file looked for.
        file: PathBuf,
    },
    /// Another process (a running node) holds the store open.
    #[error(
        "data dir {dir} is in use by a running node (its store is locked); inspect it through the node with --rpc URL"
    )]
    StoreInUse {
        /// The data dir.
        dir: PathBuf,
    },
    /// The genesis file given does not describe the data dir's chain.
    #[error(
        "data dir {dir} belongs to the chain with genesis {got}, but {genesis} is genesis {expected}; pass the chain's genesis with --genesis FILE"
    )]
    StoreOfAnotherChain {
        /// The data dir.
        dir: PathBuf,
        /// The genesis file given.
        genesis: PathBuf,
        /// The store's genesis hash.
        got: String,
        /// The file's genesis hash.
        expected: String,
    },
    /// A node's RPC could not be reached or answered with an error.
    #[error("RPC {url}: {reason}")]
    Rpc {
        /// The URL asked.
        url: String,
        /// What happened.
        reason: String,
    },
    /// A malformed argument combination (e.g. `--from` above `--to`).
    #[error("{0}")]
    Usage(String),
    /// Drawing an SVG failed.
    #[error("drawing {file}: {reason}")]
    Plot {
        /// The SVG file.
        file: PathBuf,
        /// Why.
        reason: String,
    },
    /// A bug: a value that should always serialise did not.
    #[error("internal error: {0}")]
    Internal(String),
}

impl From<swarm_worker::GenesisError> for NodeError {
    /// The same variants (and messages) the node has always reported for a bad genesis.
    fn from(e: swarm_worker::GenesisError) -> Self {
        match e {
            swarm_worker::GenesisError::Chain(e) => Self::Chain(e),
            swarm_worker::GenesisError::Rl(e) => Self::Rl(e),
            swarm_worker::GenesisError::Field { field, problem } => {
                Self::Genesis { field, problem }
            }
        }
    }
}

impl From<swarm_api::RpcError> for NodeError {
    /// `NotFound` for a 404 (what `swarm-cli` says was not found), a chain error for a
    /// bad `/genesis`, `Rpc` with the URL otherwise.
    fn from(e: swarm_api::RpcError) -> Self {
        match e {
            swarm_api::RpcError::NotFound(what) => Self::NotFound(what),
            swarm_api::RpcError::Genesis(e) => Self::Chain(e),
            swarm_api::RpcError::Status {
                url,
                status,
                message,
            } => Self::Rpc {
                url,
                reason: format!("HTTP {status}: {message}"),
            },
            swarm_api::RpcError::Transport { url, reason } => Self::Rpc { url, reason },
        }
    }
}
