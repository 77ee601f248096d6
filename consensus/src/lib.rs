//! # swarm-consensus: headers' arithmetic
//!
//! Proof of work, compact targets, work, difficulty and the fork-choice comparison.
//! It knows headers only as bytes and numbers; what a block means lives in `swarm-chain`.
