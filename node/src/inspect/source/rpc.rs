//! [`Source`] over a running node's HTTP API (see `crate::rpc`), with a small blocking
//! client (ureq, no TLS: the RPC listens on loopback). The node's JSON uses the field names
//! of [`crate::inspect::view`], so answers deserialise straight into the shared views.
//!
//! Nothing the node sends is trusted for its size: every body is read with a limit derived
//! from genesis (a block, a model) or a small fixed one (JSON).

use std::time::Duration;

use serde::Deserialize;
use serde::de::DeserializeOwned;
use swarm_chain::{BlockHash, ChainId, GenesisConfig, ModelRoot, MsgId};

use super::Source;
use crate::NodeError;
use crate::genesis::NodeGenesis;
use crate::inspect::view::{BlockId, BlockSummary, BlockView, FoundMsg, HeaderView, Live, Status};

/// Largest JSON answer read (a block's message list, a page of summaries or headers).
const MAX_JSON_BYTES: u64 = 16 * 1024 * 1024;
/// Summaries asked per request (the route's own bound is larger).
const SUMMARY_PAGE: u64 = 100;
/// Headers asked per request (the sync protocol's page, which `/headers` allows).
const HEADER_PAGE: u64 = 2000;
/// Whole-request timeout (a 2 MB block on loopback takes milliseconds).
const TIMEOUT: Duration = Duration::from_secs(60);

/// A running node's chain.
#[derive(Debug)]
pub struct RpcSource {
    url: String,
    agent: ureq::Agent,
    genesis: NodeGenesis,
}

/// `/status` as the node sends it: chain fields and live figures side by side.
#[derive(Debug, Deserialize)]
struct RpcStatus {
    chain_id: ChainId,
    chain_name: String,
    genesis: BlockHash,
    tip: BlockHash,
    height: u64,
    total_work: String,
    model_root: ModelRoot,
    #[serde(flatten)]
    live: Live,
}

/// An error answer: `{"error": "..."}`.
#[derive(Debug, Deserialize)]
struct ErrorBody {
    error: String,
}

impl RpcSource {
    /// Connects to the node at `url` (`http://HOST:PORT`) and fetches its genesis.
    ///
    /// # Errors
    /// `Rpc` when the node does not answer or answers nonsense; a genesis the node's rl
    /// cannot build.
    pub fn connect(url: &str) -> Result<Self, NodeError> {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(TIMEOUT))
            .http_status_as_error(false)
            .build()
            .into();
        let url = url.trim_end_matches('/').to_owned();
        let text = get(&agent, &url, "/genesis", MAX_JSON_BYTES).map_err(|e| match e {
            NodeError::NotFound(_) => rpc_err(
                &url,
                "/genesis",
                "no such route (a swarm-node without swarm-cli's routes?)",
            ),
            other => other,
        })?;
        let text = String::from_utf8(text).map_err(|_| rpc_err(&url, "/genesis", "not UTF-8"))?;
        let config = GenesisConfig::from_json(&text)?;
        let genesis = NodeGenesis::from_config(config)?;
        Ok(Self {
            url,
            agent,
            genesis,
        })
    }

    fn get_bytes(&self, path: &str, limit: u64) -> Result<Vec<u8>, NodeError> {
        get(&self.agent, &self.url, path, limit)
    }

    fn get_json<T: DeserializeOwned>(&self, path: &str) -> Result<T, NodeError> {
        let body = self.get_bytes(path, MAX_JSON_BYTES)?;
        serde_json::from_slice(&body)
            .map_err(|e| rpc_err(&self.url, path, &format!("unexpected answer: {e}")))
    }
}

fn rpc_err(url: &str, path: &str, reason: &str) -> NodeError {
    NodeError::Rpc {
        url: format!("{url}{path}"),
        reason: reason.to_owned(),
    }
}

/// GETs `url + path`: the body of a 200, `NotFound` (with the node's message) for a 404,
/// `Rpc` otherwise.
fn get(agent: &ureq::Agent, url: &str, path: &str, limit: u64) -> Result<Vec<u8>, NodeError> {
    let full = format!("{url}{path}");
    let mut resp = agent
        .get(&full)
        .call()
        .map_err(|e| rpc_err(url, path, &format!("no answer ({e}); is the node running?")))?;
    let status = resp.status().as_u16();
    let body = resp
        .body_mut()
        .with_config()
        .limit(limit)
        .read_to_vec()
        .map_err(|e| rpc_err(url, path, &format!("reading the answer: {e}")))?;
    if status == 200 {
        return Ok(body);
    }
    let message = serde_json::from_slice::<ErrorBody>(&body)
        .map(|e| e.error)
        .unwrap_or_else(|_| String::from_utf8_lossy(&body).into_owned());
    if status == 404 {
        let what = message.strip_suffix(" not found").unwrap_or(&message);
        return Err(NodeError::NotFound(what.to_owned()));
    }
    Err(rpc_err(url, path, &format!("HTTP {status}: {message}")))
}

impl Source for RpcSource {
    fn genesis(&self) -> &NodeGenesis {
        &self.genesis
    }

    fn status(&self) -> Result<Status, NodeError> {
        let s: RpcStatus = self.get_json("/status")?;
        Ok(Status {
            chain_id: s.chain_id,
            chain_name: s.chain_name,
            genesis: s.genesis,
            tip: s.tip,
            height: s.height,
            total_work: s.total_work,
            model_root: s.model_root,
            live: Some(s.live),
        })
    }

    fn header(&self, id: BlockId) -> Result<HeaderView, NodeError> {
        Ok(self.block(id)?.header)
    }

    fn block(&self, id: BlockId) -> Result<BlockView, NodeError> {
        self.get_json(&format!("/blocks/{}", id.segment()))
    }

    fn summaries(&self, from: u64, to: u64) -> Result<Vec<BlockSummary>, NodeError> {
        let mut out: Vec<BlockSummary> = Vec::new();
        let mut next = from;
        while next <= to {
            let count = (to - next).saturating_add(1).min(SUMMARY_PAGE);
            let page: Vec<BlockSummary> =
                self.get_json(&format!("/summaries?from={next}&count={count}"))?;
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
        self.get_json(&format!("/msg/{id}"))
    }

    fn params(&self, hash: BlockHash) -> Result<Vec<f32>, NodeError> {
        let n = self.genesis.genesis.config().model.param_count;
        let expected = u64::from(n).saturating_mul(4);
        let path = format!("/model/{hash}");
        let bytes = self.get_bytes(&path, expected.saturating_add(1))?;
        if bytes.len() as u64 != expected {
            return Err(rpc_err(
                &self.url,
                &path,
                &format!("{} bytes of model, expected {expected}", bytes.len()),
            ));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|c| <[u8; 4]>::try_from(c).map_or(f32::NAN, f32::from_le_bytes))
            .collect())
    }

    fn best_hashes(&self, from: u64, to: u64) -> Result<Vec<BlockHash>, NodeError> {
        let mut out = Vec::new();
        let mut next = from;
        while next <= to {
            let count = (to - next).saturating_add(1).min(HEADER_PAGE);
            let page: Vec<HeaderView> =
                match self.get_json(&format!("/headers?from={next}&count={count}")) {
                    Ok(p) => p,
                    // `from` past the tip: the range is clipped, as the store's is.
                    Err(NodeError::NotFound(_)) => break,
                    Err(e) => return Err(e),
                };
            let Some(last) = page.last().map(|h| h.height) else {
                break;
            };
            out.extend(page.into_iter().map(|h| h.hash));
            next = last.saturating_add(1);
        }
        Ok(out)
    }

    fn raw_block(&self, hash: BlockHash) -> Result<Vec<u8>, NodeError> {
        let max = u64::from(self.genesis.genesis.limits().max_block_bytes);
        self.get_bytes(&format!("/blocks/{hash}/raw"), max.saturating_add(1))
    }
}
