//! The crate's one error type: a genesis the node's learning side cannot use.

/// genesis.json does not describe a chain this worker can train on.
#[derive(Debug, thiserror::Error)]
pub enum GenesisError {
    /// A chain rule or range check failed (the chain crate's own parsing of the file).
    #[error(transparent)]
    Chain(#[from] swarm_chain::ChainError),
    /// An error of the learning crate (configuration, shapes).
    #[error(transparent)]
    Rl(#[from] swarm_rl::RlError),
    /// genesis.json is inconsistent with the rl crate (a section does not parse, or the
    /// model the config describes is not the one rl builds).
    #[error("genesis field `{field}`: {problem}")]
    Field {
        /// Path of the field, e.g. `arm.max_steps` or `model.param_count`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
}
