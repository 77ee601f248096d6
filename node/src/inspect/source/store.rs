//! [`Source`] over a stopped node's data dir: opens its redb store through swarm_chain's
//! [`Chain`] with the chain's genesis file (the store records only the genesis hash).
//!
//! A running node holds the store's file lock, so opening its data dir fails with
//! [`NodeError::StoreInUse`], which points the user at `--rpc`. A data dir without a store
//! is refused before `Chain::open` could create an empty one.

use std::path::{Path, PathBuf};

use swarm_chain::blocktree::Chain;
use swarm_chain::store::DB_FILE;
use swarm_chain::{BlockHash, ChainError, MsgId, SealedHeader};

use super::Source;
use crate::NodeError;
use swarm_api::view::{
    BlockId, BlockSummary, BlockView, ChainStatus, FoundMsg, HeaderView, MsgView, Status,
};
use swarm_worker::GenesisError;
use swarm_worker::genesis::NodeGenesis;

/// A data dir's chain.
#[derive(Debug)]
pub struct StoreSource {
    chain: Chain,
    genesis: NodeGenesis,
}

impl StoreSource {
    /// Opens the store in `dir` for the chain of `genesis_file`.
    ///
    /// # Errors
    /// `NoStore`, `InUse`, `WrongGenesis`, a genesis file that does not load, or a store
    /// error.
    pub fn open(dir: &Path, genesis_file: &Path) -> Result<Self, NodeError> {
        let file = dir.join(DB_FILE);
        if !file.is_file() {
            return Err(NodeError::NoStore {
                dir: dir.to_owned(),
                file,
            });
        }
        let genesis = NodeGenesis::load(genesis_file).map_err(|e| match e {
            GenesisError::Chain(ChainError::GenesisIo { .. }) => NodeError::Usage(format!(
                "{e} (pass the chain's genesis with --genesis FILE)"
            )),
            other => other.into(),
        })?;
        let chain = Chain::open(dir, genesis.genesis.clone())
            .map_err(|e| open_error(e, dir, genesis_file))?;
        Ok(Self { chain, genesis })
    }

    fn block_hash(&self, id: BlockId) -> Result<BlockHash, NodeError> {
        let found = match id {
            BlockId::Height(h) => self.chain.best_hash(h),
            BlockId::Hash(h) => self.chain.contains(&h).then_some(h),
        };
        found.ok_or_else(|| not_found(id))
    }
}

fn not_found(id: BlockId) -> NodeError {
    NodeError::NotFound(id.to_string())
}

fn open_error(e: ChainError, dir: &Path, genesis_file: &Path) -> NodeError {
    match e {
        ChainError::Store(redb::Error::DatabaseAlreadyOpen) => NodeError::StoreInUse {
            dir: dir.to_owned(),
        },
        ChainError::WrongGenesis { got, expected } => NodeError::StoreOfAnotherChain {
            dir: dir.to_owned(),
            genesis: PathBuf::from(genesis_file),
            got: got.to_hex(),
            expected: expected.to_hex(),
        },
        other => NodeError::Chain(other),
    }
}

impl Source for StoreSource {
    fn genesis(&self) -> &NodeGenesis {
        &self.genesis
    }

    fn status(&self) -> Result<Status, NodeError> {
        Ok(Status {
            chain: ChainStatus::of(
                &self.genesis.genesis,
                &self.chain.tip(),
                self.chain.anchor(),
            ),
            live: None,
        })
    }

    fn header(&self, id: BlockId) -> Result<HeaderView, NodeError> {
        let hash = self.block_hash(id)?;
        self.chain
            .header(&hash)
            .map(|h| HeaderView::from_header(&h))
            .ok_or_else(|| not_found(id))
    }

    fn block(&self, id: BlockId) -> Result<BlockView, NodeError> {
        let hash = self.block_hash(id)?;
        let block = self.chain.block(&hash)?.ok_or_else(|| not_found(id))?;
        Ok(BlockView::from_block(&block, self.chain.is_best(&hash)))
    }

    fn summaries(&self, from: u64, to: u64) -> Result<Vec<BlockSummary>, NodeError> {
        let mut out = Vec::new();
        for h in from..=to.min(self.chain.tip().height) {
            let header = self
                .chain
                .header_at(h)
                .ok_or_else(|| not_found(BlockId::Height(h)))?;
            let summary = self
                .chain
                .summary(&header.hash())?
                .ok_or_else(|| not_found(BlockId::Height(h)))?;
            out.push(BlockSummary::from_parts(&header, &summary));
        }
        Ok(out)
    }

    /// Searches the whole best chain, newest block first (a stopped node has no mempool).
    fn msg(&self, id: MsgId) -> Result<FoundMsg, NodeError> {
        for h in (1..=self.chain.tip().height).rev() {
            let Some(block) = self.chain.block_at(h)? else {
                continue;
            };
            if let Some(m) = block.msgs().iter().find(|m| m.id() == id) {
                return Ok(FoundMsg {
                    msg: MsgView::from_msg(m),
                    block: Some(block.hash()),
                });
            }
        }
        Err(NodeError::NotFound(format!(
            "message {id} (searched the best chain)"
        )))
    }

    fn params(&self, hash: BlockHash) -> Result<Vec<f32>, NodeError> {
        self.chain
            .state_at(&hash)?
            .map(swarm_chain::state::ModelState::into_params)
            .ok_or_else(|| not_found(BlockId::Hash(hash)))
    }

    fn best_hashes(&self, from: u64, to: u64) -> Result<Vec<BlockHash>, NodeError> {
        Ok((from..=to.min(self.chain.tip().height))
            .filter_map(|h| self.chain.best_hash(h))
            .collect())
    }

    fn raw_block(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError> {
        self.chain
            .block_bytes(&hash)?
            .ok_or_else(|| not_found(BlockId::Hash(hash)))
    }

    fn raw_state(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError> {
        self.chain
            .state_at(&hash)?
            .map(|s| s.encode())
            .ok_or_else(|| not_found(BlockId::Hash(hash)))
    }

    fn raw_headers(&self, from: u64, to: u64) -> Result<Vec<SealedHeader>, NodeError> {
        Ok((from..=to.min(self.chain.tip().height))
            .filter_map(|h| self.chain.header_at(h))
            .collect())
    }
}
