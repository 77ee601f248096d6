//! What a call of the RPC can fail with.

/// A failed RPC call.
#[derive(Debug, thiserror::Error)]
pub enum RpcError {
    /// 404: the node has no such thing; the node's message, less its " not found" (e.g.
    /// `block at height 99`).
    #[error("{0} not found")]
    NotFound(String),
    /// Any other non-200 answer: its status and the node's `{"error": ...}` message (or
    /// the body as text).
    #[error("RPC {url}: HTTP {status}: {message}")]
    Status {
        /// The URL asked.
        url: String,
        /// The HTTP status.
        status: u16,
        /// What the node said.
        message: String,
    },
    /// No answer, an answer cut short or over its size limit, or one that does not decode.
    #[error("RPC {url}: {reason}")]
    Transport {
        /// The URL asked.
        url: String,
        /// What happened.
        reason: String,
    },
    /// The node's `/genesis` is not a genesis config the chain accepts.
    #[error(transparent)]
    Genesis(#[from] swarm_chain::ChainError),
}
