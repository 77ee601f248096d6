//! [`RpcClient`]: the one HTTP client of the node's RPC (ureq, blocking, no TLS: the RPC
//! listens on loopback). Every route has a typed method that decodes the node's answer
//! into the [`crate::view`] structs the server encoded it from.
//!
//! Nothing the node sends is trusted for its size: every body is read with a limit, a
//! small fixed one for JSON, or one the caller derives from genesis (a block, a model).

use std::time::Duration;

use serde::Deserialize;
use serde::de::DeserializeOwned;
use swarm_chain::{BlockHash, GenesisConfig, MsgId};

use crate::error::RpcError;
use crate::view::{
    BlockId, BlockSummary, BlockView, FoundMsg, HeaderView, MempoolIds, ParamSummary, PeerView,
    StatusView,
};

/// Largest JSON answer read (a block's message list, a page of summaries or headers).
pub const MAX_JSON_BYTES: u64 = 16 * 1024 * 1024;
/// The whole-request timeout of [`RpcClient::new`] (a 2 MB block on loopback takes
/// milliseconds).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);

/// A node's RPC at one base URL.
#[derive(Debug, Clone)]
pub struct RpcClient {
    url: String,
    agent: ureq::Agent,
}

/// An error answer: `{"error": "..."}`.
#[derive(Debug, Deserialize)]
struct ErrorBody {
    error: String,
}

impl RpcClient {
    /// A client of the node at `url` (`http://HOST:PORT`, a trailing `/` ignored); asks
    /// nothing yet.
    #[must_use]
    pub fn new(url: &str) -> Self {
        Self::with_timeout(url, DEFAULT_TIMEOUT)
    }

    /// As [`Self::new`], with a whole-request `timeout`.
    #[must_use]
    pub fn with_timeout(url: &str, timeout: Duration) -> Self {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(timeout))
            .http_status_as_error(false)
            .build()
            .into();
        Self {
            url: url.trim_end_matches('/').to_owned(),
            agent,
        }
    }

    /// The base URL.
    #[must_use]
    pub fn url(&self) -> &str {
        &self.url
    }

    fn err(&self, path: &str, reason: impl Into<String>) -> RpcError {
        RpcError::Transport {
            url: format!("{}{path}", self.url),
            reason: reason.into(),
        }
    }

    /// GETs `path`: the body of a 200 (at most `limit` bytes), `NotFound` (with the node's
    /// message) for a 404, `Status` for any other answer.
    ///
    /// # Errors
    /// As above; `Transport` when the node does not answer or the body is over `limit`.
    pub fn get_bytes(&self, path: &str, limit: u64) -> Result<Vec<u8>, RpcError> {
        self.get(path, limit).map(|(_, body)| body)
    }

    /// As [`Self::get_bytes`], with the answer's Content-Type (empty when it has none).
    fn get(&self, path: &str, limit: u64) -> Result<(String, Vec<u8>), RpcError> {
        let full = format!("{}{path}", self.url);
        let mut resp = self
            .agent
            .get(&full)
            .call()
            .map_err(|e| self.err(path, format!("no answer ({e}); is the node running?")))?;
        let status = resp.status().as_u16();
        let content_type = resp
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned();
        let body = resp
            .body_mut()
            .with_config()
            .limit(limit)
            .read_to_vec()
            .map_err(|e| self.err(path, format!("reading the answer: {e}")))?;
        if status == 200 {
            return Ok((content_type, body));
        }
        let message = serde_json::from_slice::<ErrorBody>(&body)
            .map(|e| e.error)
            .unwrap_or_else(|_| String::from_utf8_lossy(&body).into_owned());
        if status == 404 {
            let what = message.strip_suffix(" not found").unwrap_or(&message);
            return Err(RpcError::NotFound(what.to_owned()));
        }
        Err(RpcError::Status {
            url: full,
            status,
            message,
        })
    }

    /// GETs `path` and decodes its JSON as `T`.
    ///
    /// # Errors
    /// As [`Self::get_bytes`]; `Transport` for an answer that is not a `T`.
    pub fn get_json<T: DeserializeOwned>(&self, path: &str) -> Result<T, RpcError> {
        let body = self.get_bytes(path, MAX_JSON_BYTES)?;
        serde_json::from_slice(&body).map_err(|e| self.err(path, format!("unexpected answer: {e}")))
    }

    /// `/genesis`: the chain's genesis config (genesis.json's content).
    ///
    /// # Errors
    /// As [`Self::get_bytes`]; a 404 says the node has no such route; a config that does
    /// not parse or check is `Genesis`.
    pub fn genesis(&self) -> Result<GenesisConfig, RpcError> {
        let path = "/genesis";
        let text = self.get_bytes(path, MAX_JSON_BYTES).map_err(|e| match e {
            RpcError::NotFound(_) => self.err(
                path,
                "no such route (a swarm-node without swarm-cli's routes?)",
            ),
            other => other,
        })?;
        let text = String::from_utf8(text).map_err(|_| self.err(path, "not UTF-8"))?;
        Ok(GenesisConfig::from_json(&text)?)
    }

    /// `/status`.
    ///
    /// # Errors
    /// As [`Self::get_json`].
    pub fn status(&self) -> Result<StatusView, RpcError> {
        self.get_json("/status")
    }

    /// `/blocks/{id}`: a block (any branch by hash, the best chain by height).
    ///
    /// # Errors
    /// `NotFound` naming the block; as [`Self::get_json`].
    pub fn block(&self, id: BlockId) -> Result<BlockView, RpcError> {
        self.get_json(&format!("/blocks/{}", id.segment()))
    }

    /// `/blocks/{hash}/raw`: the block's canonical encoding, as stored, at most
    /// `max_block_bytes` (genesis' limit).
    ///
    /// # Errors
    /// `NotFound`; as [`Self::get_bytes`].
    pub fn raw_block(&self, hash: BlockHash, max_block_bytes: u64) -> Result<Vec<u8>, RpcError> {
        self.get_bytes(
            &format!("/blocks/{hash}/raw"),
            max_block_bytes.saturating_add(1),
        )
    }

    /// `/model/{id}/state`: the whole model state's canonical encoding, at most `max`
    /// bytes.
    ///
    /// # Errors
    /// As [`Self::get_bytes`].
    pub fn model_state(&self, id: BlockId, max: u64) -> Result<Vec<u8>, RpcError> {
        self.get_bytes(
            &format!("/model/{}/state", id.segment()),
            max.saturating_add(1),
        )
    }

    /// `/headers?from=H&count=N`: best-chain headers from `from` (clipped to the tip).
    ///
    /// # Errors
    /// `NotFound` for `from` above the tip; `Status` 400 for a count over the route's
    /// bound; as [`Self::get_json`].
    pub fn headers(&self, from: u64, count: u64) -> Result<Vec<HeaderView>, RpcError> {
        self.get_json(&format!("/headers?from={from}&count={count}"))
    }

    /// `/summaries?from=H&count=N`: best-chain learning-curve summaries from `from`.
    ///
    /// # Errors
    /// As [`Self::headers`].
    pub fn summaries(&self, from: u64, count: u64) -> Result<Vec<BlockSummary>, RpcError> {
        self.get_json(&format!("/summaries?from={from}&count={count}"))
    }

    /// `/msg/{id}`: a message (the mempool or a recent block) and where it was found.
    ///
    /// # Errors
    /// `NotFound`; as [`Self::get_json`].
    pub fn msg(&self, id: MsgId) -> Result<FoundMsg, RpcError> {
        self.get_json(&format!("/msg/{id}"))
    }

    /// `/model/{id}`: the global model after a block, which must be `param_count` values.
    ///
    /// # Errors
    /// `NotFound`; `Transport` for a model of another length; as [`Self::get_bytes`].
    pub fn model(&self, id: BlockId, param_count: u64) -> Result<Vec<f32>, RpcError> {
        let expected = param_count.saturating_mul(4);
        let path = format!("/model/{}", id.segment());
        let bytes = self.get_bytes(&path, expected.saturating_add(1))?;
        if bytes.len() as u64 != expected {
            return Err(self.err(
                &path,
                format!("{} bytes of model, expected {expected}", bytes.len()),
            ));
        }
        Ok(bytes
            .chunks_exact(4)
            .map(|c| <[u8; 4]>::try_from(c).map_or(f32::NAN, f32::from_le_bytes))
            .collect())
    }

    /// `/model/{id}/summary`.
    ///
    /// # Errors
    /// `NotFound`; as [`Self::get_json`].
    pub fn model_summary(&self, id: BlockId) -> Result<ParamSummary, RpcError> {
        self.get_json(&format!("/model/{}/summary", id.segment()))
    }

    /// `/mempool`.
    ///
    /// # Errors
    /// As [`Self::get_json`].
    pub fn mempool(&self) -> Result<MempoolIds, RpcError> {
        self.get_json("/mempool")
    }

    /// `/peers`.
    ///
    /// # Errors
    /// As [`Self::get_json`].
    pub fn peers(&self) -> Result<Vec<PeerView>, RpcError> {
        self.get_json("/peers")
    }

    /// `/metrics`: the Prometheus text.
    ///
    /// # Errors
    /// As [`Self::get_bytes`]; `Transport` for a body that is not UTF-8.
    pub fn metrics(&self) -> Result<String, RpcError> {
        Ok(self.metrics_scrape()?.1)
    }

    /// `/metrics` as a scraper reads it: the Content-Type it was sent with, and the text.
    ///
    /// # Errors
    /// As [`Self::metrics`].
    pub fn metrics_scrape(&self) -> Result<(String, String), RpcError> {
        let (content_type, body) = self.get("/metrics", MAX_JSON_BYTES)?;
        let text = String::from_utf8(body).map_err(|_| self.err("/metrics", "not UTF-8"))?;
        Ok((content_type, text))
    }

    /// The value of the counter or gauge `name` (a whole `/metrics` line `name value`).
    ///
    /// # Errors
    /// As [`Self::metrics`].
    pub fn metric(&self, name: &str) -> Result<Option<f64>, RpcError> {
        Ok(self.metrics()?.lines().find_map(|l| {
            let (k, v) = l.split_once(' ')?;
            (k == name).then(|| v.trim().parse().ok()).flatten()
        }))
    }
}
