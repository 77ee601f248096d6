//! Where `swarm-cli` reads the chain: the [`Source`] trait and its two implementations,
//! [`rpc::RpcSource`] (a running node's HTTP API) and [`store::StoreSource`] (a stopped
//! node's data dir, through swarm_chain's `Chain`). Commands see only the trait, so both
//! give the same output.

pub mod rpc;
pub mod store;

use swarm_chain::{BlockHash, MsgId, SealedHeader};

use super::args::SourceArgs;
use crate::NodeError;
use swarm_api::view::{BlockId, BlockSummary, BlockView, FoundMsg, HeaderView, Status};
use swarm_worker::genesis::NodeGenesis;

/// The genesis file data-dir mode reads when `--genesis` is not given (the store records
/// only the genesis hash, not the file).
pub const DEFAULT_GENESIS: &str = "genesis.json";

/// Read access to one chain. Every lookup that finds nothing is `NodeError::NotFound`
/// naming what was looked for.
pub trait Source {
    /// The chain's genesis as the node uses it (task parameters, model shape).
    fn genesis(&self) -> &NodeGenesis;

    /// Chain status (and a running node's live figures).
    ///
    /// # Errors
    /// The source failed.
    fn status(&self) -> Result<Status, NodeError>;

    /// A block's header.
    ///
    /// # Errors
    /// `NotFound`, or the source failed.
    fn header(&self, id: BlockId) -> Result<HeaderView, NodeError>;

    /// A block with its messages (without their vectors).
    ///
    /// # Errors
    /// `NotFound`, or the source failed.
    fn block(&self, id: BlockId) -> Result<BlockView, NodeError>;

    /// Summaries of the best-chain blocks at heights `from..=to` (clipped to the tip).
    ///
    /// # Errors
    /// The source failed.
    fn summaries(&self, from: u64, to: u64) -> Result<Vec<BlockSummary>, NodeError>;

    /// A message by id, and the block that carries it.
    ///
    /// # Errors
    /// `NotFound`, or the source failed.
    fn msg(&self, id: MsgId) -> Result<FoundMsg, NodeError>;

    /// The global model parameters after block `hash`.
    ///
    /// # Errors
    /// `NotFound`, or the source failed.
    fn params(&self, hash: BlockHash) -> Result<Vec<f32>, NodeError>;

    /// Best-chain hashes at heights `from..=to` (clipped to the tip).
    ///
    /// # Errors
    /// The source failed.
    fn best_hashes(&self, from: u64, to: u64) -> Result<Vec<BlockHash>, NodeError>;

    /// The stored canonical encoding of block `hash`, exactly as kept (for `verify`,
    /// which decodes and checks it itself).
    ///
    /// # Errors
    /// `NotFound`, or the source failed.
    fn raw_block(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError>;

    /// The canonical encoding of the whole model state after block `hash` (what its
    /// `model_root` hashes).
    ///
    /// # Errors
    /// `NotFound` (also below a pruned node's anchor), or the source failed.
    fn raw_state(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError>;

    /// The best-chain headers at heights `from..=to` (clipped to the tip), as sealed
    /// headers whose hashes the source's views name.
    ///
    /// # Errors
    /// A header that does not hash to its view's hash, or the source failed.
    fn raw_headers(&self, from: u64, to: u64) -> Result<Vec<SealedHeader>, NodeError>;
}

/// Opens the source `args` names.
///
/// # Errors
/// `NoSource` when neither `--rpc` nor `--data-dir` is given; otherwise as
/// [`rpc::RpcSource::connect`] or [`store::StoreSource::open`].
pub fn open(args: &SourceArgs) -> Result<Box<dyn Source>, NodeError> {
    match (&args.rpc, &args.data_dir) {
        (Some(url), _) => Ok(Box::new(rpc::RpcSource::connect(url)?)),
        (None, Some(dir)) => {
            let genesis = args
                .genesis
                .clone()
                .unwrap_or_else(|| DEFAULT_GENESIS.into());
            Ok(Box::new(store::StoreSource::open(dir, &genesis)?))
        }
        (None, None) => Err(NodeError::NoSource),
    }
}
