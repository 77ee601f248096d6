//! The crate's one error type: every way a header's numbers can break a consensus rule.
//!
//! Each rule has its own variant carrying what was got and what was expected, so the
//! chain can report (and test for) the exact rule a block broke.

use std::fmt;

use crate::target::{CompactTarget, Target};

/// A consensus rule on proof of work, targets, difficulty parameters or timestamps failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConsensusError {
    /// The compact target has its sign bit set with a non-zero mantissa.
    #[error("compact target {compact} is negative")]
    CompactNegative {
        /// The offending compact value.
        compact: CompactTarget,
    },
    /// The compact target denotes a value of 2^256 or more.
    #[error("compact target {compact} overflows 256 bits")]
    CompactOverflow {
        /// The offending compact value.
        compact: CompactTarget,
    },
    /// The compact target denotes zero, which no hash can meet.
    #[error("compact target {compact} is zero")]
    CompactZero {
        /// The offending compact value.
        compact: CompactTarget,
    },
    /// The compact target is not the one canonical encoding of its value.
    #[error("compact target {got} is not canonical: the canonical form is {expected}")]
    CompactNonCanonical {
        /// The compact value as found.
        got: CompactTarget,
        /// The canonical encoding of the same value.
        expected: CompactTarget,
    },
    /// A 256-bit value of zero was offered as a target.
    #[error("a target of zero can never be met")]
    TargetZero,
    /// The encoded header does not have the fixed header length.
    #[error("header is {got} bytes, expected {expected}")]
    HeaderLength {
        /// Length found.
        got: usize,
        /// The fixed header length.
        expected: usize,
    },
    /// The header's hash is above its target.
    #[error("proof of work: hash {} is above target {target}", Hex(.hash))]
    PowAboveTarget {
        /// sha256d of the header, in big-endian (display) order.
        hash: [u8; 32],
        /// The target it had to meet.
        target: Target,
    },
    /// The header's target is not the difficulty rule's output for its parent.
    #[error("target {got} differs from the difficulty rule's {expected}")]
    TargetMismatch {
        /// Target in the header.
        got: CompactTarget,
        /// Target the rule computes from the parent chain.
        expected: CompactTarget,
    },
    /// The timestamp is not after the median of the previous 11 timestamps.
    #[error("timestamp {got} ms is not after the median time past {median} ms")]
    TimestampTooOld {
        /// Header timestamp (ms).
        got: u64,
        /// Median time past (ms); the timestamp must exceed it.
        median: u64,
    },
    /// The timestamp is beyond the local clock plus the allowed drift.
    ///
    /// Transient: the block may become valid once the clock catches up.
    #[error("timestamp {got} ms is beyond the latest acceptable {max} ms")]
    TimestampTooFarInFuture {
        /// Header timestamp (ms).
        got: u64,
        /// Latest acceptable timestamp: local clock + max drift (ms).
        max: u64,
    },
    /// A difficulty parameter that must be positive is zero.
    #[error("difficulty parameter `{field}` must be positive, got 0")]
    ZeroDifficultyParam {
        /// Name of the parameter (as in genesis.json).
        field: &'static str,
    },
    /// The difficulty floor (`pow_limit`) is not a valid compact target.
    #[error("difficulty parameter `pow_limit`: {source}")]
    InvalidPowLimit {
        /// Why the compact form was rejected.
        source: Box<ConsensusError>,
    },
    /// The anchor (genesis) target is easier than the difficulty floor allows.
    #[error("anchor target {got} is easier than pow_limit {max}")]
    AnchorAbovePowLimit {
        /// The anchor's target.
        got: Target,
        /// The easiest allowed target.
        max: Target,
    },
}

impl ConsensusError {
    /// True when the failure may go away by itself (the block may become valid later), so
    /// the chain must not mark the block invalid forever.
    ///
    /// Only a timestamp ahead of the local clock is transient: the clock moves on, the
    /// block does not change. Every other failure is a property of the bytes alone.
    #[must_use]
    pub const fn is_transient(&self) -> bool {
        matches!(self, Self::TimestampTooFarInFuture { .. })
    }
}

/// Lower-case hex of a byte string, for messages.
pub(crate) struct Hex<'a>(pub(crate) &'a [u8]);

impl fmt::Display for Hex<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.iter().try_for_each(|b| write!(f, "{b:02x}"))
    }
}
