//! # swarm-consensus: the arithmetic of headers
//!
//! Proof of work, compact targets, work, the per-block difficulty rule, timestamp
//! bounds and the fork-choice comparison. It knows a header only as
//! [`HEADER_LEN`] bytes with the nonce at [`NONCE_OFFSET`], and as numbers (heights,
//! timestamps, targets); what a block *means* lives in `swarm-chain`, which is this
//! crate's only caller.
//!
//! Where it sits in the data flow (DESIGN.md §2):
//!
//! ```text
//! chain: header template (168 bytes) --> pow::search (node's miner thread, cancel flag)
//!                                        --> Found { nonce, hash } --> Block, gossip
//! chain: received header --> target::Target::from_compact (canonical nBits only)
//!                        --> difficulty::next_target(genesis anchor, parent) == header.target?
//!                        --> time::check_timestamp(median of last 11, node's clock)
//!                        --> pow::check_pow(header bytes, target)
//!                        --> work::Work::from_target, summed per chain
//!                        --> work::choose_tip(current, candidate): strictly more work wins
//! ```
//!
//! Everything is a pure function of its arguments: no clock reads (the node passes the
//! time), no threads (the node owns the miner thread), no I/O. Nothing panics on any
//! input, which is why the crate denies `unwrap`, slice indexing and unchecked arithmetic
//! outside tests, as Lighthouse does for its consensus code.
//!
//! Byte order: a hash is compared with a target as a **big-endian** 256-bit integer, so
//! its hex display (byte order) shows the leading zeros a valid hash has.

#![deny(
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::indexing_slicing,
        clippy::arithmetic_side_effects
    )
)]

pub mod difficulty;
pub mod error;
pub mod pow;
pub mod target;
pub mod time;
pub mod work;

pub use difficulty::{Anchor, DifficultyParams, aserti3_2d, check_target, next_target};
pub use error::ConsensusError;
pub use pow::{
    CANCEL_CHECK_INTERVAL, HEADER_LEN, NONCE_OFFSET, SearchOutcome, check_pow, search, sha256d,
    with_nonce,
};
pub use ruint::aliases::U256;
pub use target::{CompactTarget, Target};
pub use time::{MEDIAN_TIME_SPAN, check_timestamp, median_time_past};
pub use work::{TipChoice, Work, choose_tip};
