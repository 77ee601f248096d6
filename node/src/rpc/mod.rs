//! The node's HTTP + JSON inspection API and Prometheus endpoint (axum), on the `--rpc`
//! address (loopback by default: nothing here is meant for the open internet).
//!
//! Data flow: HTTP request -> [`routes`] handler -> [`ChainHandle`] / [`MempoolHandle`] /
//! [`NetworkClient`] queries (values over channels; the RPC never holds chain state) ->
//! JSON view (`swarm_api::view`, the structs swarm-api's `RpcClient` decodes) or raw bytes
//! (`/model/{id}`, little-endian f32).
//!
//! | route | answer |
//! |---|---|
//! | `GET /` | the dashboard (one embedded page polling the routes below) |
//! | `GET /status` | chain id, genesis, tip, height, total work, model root, peers, mempool, round stats |
//! | `GET /rounds` | the local worker's last rounds (height, episodes, mean return, success) |
//! | `GET /blocks/{height_or_hash}` | header, hash, best-chain flag, total work, messages (no vectors) |
//! | `GET /headers?from=H&count=N` | best-chain headers `H..H+N` (N <= 2000, default 100) |
//! | `GET /blocks/{height_or_hash}/raw` | the block's canonical encoding, as stored |
//! | `GET /summaries?from=H&count=N` | per-block learning-curve summaries `H..H+N` (N <= 500, default 100) |
//! | `GET /genesis` | the genesis config (genesis.json's content) |
//! | `GET /msg/{id}` | a message (mempool, or the last 64 best-chain blocks), without its vector |
//! | `GET /model/{height_or_hash}` | the model parameters after the block, f32 little-endian |
//! | `GET /model/{height_or_hash}/summary` | parameter count, norm, mean, min, max, model root |
//! | `GET /mempool` | counts and the ids a child of the tip may carry |
//! | `GET /peers` | connected peers |
//! | `GET /metrics` | Prometheus text |
//!
//! Errors are JSON `{"error": "..."}` naming what was not found (404) or what was malformed
//! (400); a stopped service is 503.

mod dashboard;
pub mod routes;

use std::net::SocketAddr;
use std::sync::Arc;

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use tokio::task::JoinHandle;

use crate::NodeError;
use crate::chain_service::ChainHandle;
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::NetworkClient;

/// What the handlers query.
#[derive(Debug, Clone)]
pub struct RpcCtx {
    /// The chain service.
    pub chain: ChainHandle,
    /// The mempool.
    pub mempool: MempoolHandle,
    /// The network (`None` in `--solo` mode or in tests without a network).
    pub net: Option<NetworkClient>,
    /// Counters.
    pub metrics: Arc<Metrics>,
    /// The best tip's height when the node started (`/status`'s `start_height`).
    pub start_height: u64,
}

/// Binds `addr` and serves the API on a spawned task until it is aborted. Returns the
/// bound address (useful with port 0) and the task.
///
/// # Errors
/// `Listen` if the address cannot be bound (busy port, bad address).
pub async fn serve(
    addr: SocketAddr,
    ctx: RpcCtx,
) -> Result<(SocketAddr, JoinHandle<()>), NodeError> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| NodeError::Listen {
            addr: addr.to_string(),
            reason: e.to_string(),
        })?;
    let local = listener.local_addr().map_err(|e| NodeError::Listen {
        addr: addr.to_string(),
        reason: e.to_string(),
    })?;
    let app = routes::router(ctx);
    let task = tokio::spawn(async move {
        if let Err(e) = axum::serve(listener, app).await {
            tracing::warn!(error = %e, "rpc server stopped");
        }
    });
    Ok((local, task))
}

/// An API error: a status and a message naming what went wrong.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    message: String,
}

impl ApiError {
    /// 404: `what` was not found.
    #[must_use]
    pub fn not_found(what: impl Into<String>) -> Self {
        Self {
            status: StatusCode::NOT_FOUND,
            message: format!("{} not found", what.into()),
        }
    }

    /// 400: the request is malformed.
    #[must_use]
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            message: message.into(),
        }
    }
}

impl From<NodeError> for ApiError {
    fn from(e: NodeError) -> Self {
        let status = match e {
            NodeError::ServiceStopped(_) | NodeError::NetworkStopped => {
                StatusCode::SERVICE_UNAVAILABLE
            }
            // Below the prune anchor: the block is known, its state or body is gone.
            NodeError::Chain(swarm_chain::ChainError::Pruned { .. }) => StatusCode::NOT_FOUND,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        Self {
            status,
            message: e.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(serde_json::json!({ "error": self.message })),
        )
            .into_response()
    }
}
