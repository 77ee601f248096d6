//! [`Source`] over a running node's HTTP API, through swarm-api's [`RpcClient`] (the one
//! client of the node's RPC): the answers decode straight into the shared views.
//!
//! Nothing the node sends is trusted for its size: the client reads every body with a
//! limit, derived here from genesis for a block or a model.

use swarm_api::RpcClient;
use swarm_api::view::{BlockId, BlockSummary, BlockView, FoundMsg, HeaderView, Status};
use swarm_chain::state::ModelState;
use swarm_chain::{BlockHash, MsgId, SealedHeader};
use swarm_worker::genesis::NodeGenesis;

use super::Source;
use crate::NodeError;

/// Summaries asked per request (the route's own bound is larger).
const SUMMARY_PAGE: u64 = 100;
/// Headers asked per request (the sync protocol's page, which `/headers` allows).
const HEADER_PAGE: u64 = 2000;

/// A running node's chain.
#[derive(Debug)]
pub struct RpcSource {
    client: RpcClient,
    genesis: NodeGenesis,
}

impl RpcSource {
    /// Connects to the node at `url` (`http://HOST:PORT`) and fetches its genesis.
    ///
    /// # Errors
    /// `Rpc` when the node does not answer or answers nonsense; a genesis the node's rl
    /// cannot build.
    pub fn connect(url: &str) -> Result<Self, NodeError> {
        let client = RpcClient::new(url);
        let genesis = NodeGenesis::from_config(client.genesis()?)?;
        Ok(Self { client, genesis })
    }
}

impl Source for RpcSource {
    fn genesis(&self) -> &NodeGenesis {
        &self.genesis
    }

    fn status(&self) -> Result<Status, NodeError> {
        Ok(self.client.status()?.into())
    }

    fn header(&self, id: BlockId) -> Result<HeaderView, NodeError> {
        Ok(self.block(id)?.header)
    }

    fn block(&self, id: BlockId) -> Result<BlockView, NodeError> {
        Ok(self.client.block(id)?)
    }

    fn summaries(&self, from: u64, to: u64) -> Result<Vec<BlockSummary>, NodeError> {
        let mut out: Vec<BlockSummary> = Vec::new();
        let mut next = from;
        while next <= to {
            let count = (to - next).saturating_add(1).min(SUMMARY_PAGE);
            let page = self.client.summaries(next, count)?;
            let Some(last) = page.last().map(|s| s.height) else {
                break;
            };
            out.extend(page);
            next = last.saturating_add(1);
            if last == u64::MAX {
                break;
            }
        }
        Ok(out)
    }

    fn msg(&self, id: MsgId) -> Result<FoundMsg, NodeError> {
        Ok(self.client.msg(id)?)
    }

    fn params(&self, hash: BlockHash) -> Result<Vec<f32>, NodeError> {
        let n = self.genesis.genesis.config().model.param_count;
        Ok(self.client.model(BlockId::Hash(hash), u64::from(n))?)
    }

    fn best_hashes(&self, from: u64, to: u64) -> Result<Vec<BlockHash>, NodeError> {
        Ok(self
            .header_views(from, to)?
            .into_iter()
            .map(|h| h.hash)
            .collect())
    }

    fn raw_block(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError> {
        let max = u64::from(self.genesis.genesis.limits().max_block_bytes);
        Ok(self.client.raw_block(hash, max)?)
    }

    fn raw_state(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError> {
        let n = self.genesis.genesis.state().params().len();
        let max = ModelState::max_encoded_len(n) as u64;
        Ok(self.client.model_state(BlockId::Hash(hash), max)?)
    }

    fn raw_headers(&self, from: u64, to: u64) -> Result<Vec<SealedHeader>, NodeError> {
        self.header_views(from, to)?
            .iter()
            .map(|v| {
                v.to_sealed().map_err(|problem| {
                    NodeError::NotFound(format!("header {} as served: {problem}", v.hash))
                })
            })
            .collect()
    }
}

impl RpcSource {
    /// Best-chain header views at heights `from..=to`, clipped to the tip as the store's
    /// range is, in pages of `HEADER_PAGE`.
    fn header_views(&self, from: u64, to: u64) -> Result<Vec<HeaderView>, NodeError> {
        let mut out = Vec::new();
        let mut next = from;
        while next <= to {
            let count = (to - next).saturating_add(1).min(HEADER_PAGE);
            let page = match self.client.headers(next, count) {
                Ok(p) => p,
                // `from` past the tip: the range is clipped, as the store's is.
                Err(swarm_api::RpcError::NotFound(_)) => break,
                Err(e) => return Err(e.into()),
            };
            let Some(last) = page.last().map(|h| h.height) else {
                break;
            };
            out.extend(page);
            next = last.saturating_add(1);
        }
        Ok(out)
    }
}
