//! # swarm-chain: what a block means
