//! The crate's one error type: what can stop a simulation, an experiment or a node run.

use swarm_chain::ChainError;
use swarm_rl::RlError;
use swarm_worker::GenesisError;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A learning error (bad config, parameter count).
    #[error(transparent)]
    Rl(#[from] RlError),
    /// A consensus error: a block the chain's own rules would not accept.
    #[error(transparent)]
    Chain(#[from] ChainError),
    /// Genesis could not be built or loaded.
    #[error(transparent)]
    Genesis(#[from] GenesisError),
    /// A knob out of range or a JSON override that does not parse.
    #[error("{field}: {problem}")]
    Config {
        /// The knob.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A file or process operation failed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done.
        context: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A training thread panicked.
    #[error("a training thread panicked")]
    WorkerPanicked,
    /// The SVG plot could not be drawn.
    #[error("plot: {0}")]
    Plot(String),
    /// A node's RPC failed or answered something unexpected (`--nodes` mode).
    #[error(transparent)]
    Rpc(#[from] swarm_api::RpcError),
}

impl SimError {
    /// A config error naming `field`.
    pub fn config(field: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::Config {
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// An I/O error with its context.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            context: context.into(),
            source,
        }
    }
}
