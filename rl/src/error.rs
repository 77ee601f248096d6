//! The one error type of the learning crate.

/// Everything that can go wrong in `swarm-rl`: bad configuration or mismatched shapes.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum RlError {
    /// A parameter vector does not fit the model.
    #[error("parameter vector has {got} values, the model needs {expected}")]
    ParamCount {
        /// Length received.
        got: usize,
        /// Length the layout requires.
        expected: usize,
    },
    /// A configuration field is out of range or inconsistent.
    #[error("config field `{field}`: {problem}")]
    Config {
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A node-local env override (`--env KEY=VALUE`) was refused.
    #[error("env override `{key}`: {problem}")]
    Override {
        /// The key as given.
        key: String,
        /// Why it was refused.
        problem: String,
    },
}
