//! Timestamp rules: after the median of the last 11 blocks, not beyond the local clock
//! plus a drift allowance.
//!
//! Both inputs come from outside the rules: the chain passes the ancestors' timestamps,
//! the node passes its clock. The median bound is a pure function of the chain, so every
//! node agrees on it. The future bound depends on the local clock, so a block it rejects
//! may be accepted later; [`ConsensusError::is_transient`] says so and the chain must not
//! mark such a block invalid forever.
//!
//! With a per-block difficulty rule the drift must be small (a few block times, not
//! Bitcoin's two hours): a miner who may stamp blocks far ahead can ease the next
//! target at will.

use crate::error::ConsensusError;

/// How many ancestor timestamps the median time past is taken over.
pub const MEDIAN_TIME_SPAN: usize = 11;

/// The median of the last [`MEDIAN_TIME_SPAN`] timestamps of `timestamps` (oldest first;
/// only the last 11 are read), or `None` if it is empty.
///
/// With fewer than 11 (near genesis) it is the median of those there are; for an even
/// count, the upper of the two middle values, as Bitcoin's `GetMedianTimePast`.
#[must_use]
pub fn median_time_past(timestamps: &[u64]) -> Option<u64> {
    let recent = timestamps
        .len()
        .checked_sub(MEDIAN_TIME_SPAN)
        .and_then(|skip| timestamps.get(skip..))
        .unwrap_or(timestamps);
    let mut sorted = [0_u64; MEDIAN_TIME_SPAN];
    let sorted = sorted.get_mut(..recent.len())?;
    sorted.copy_from_slice(recent);
    sorted.sort_unstable();
    sorted.get(sorted.len() / 2).copied()
}

/// Checks a header timestamp: `median_ms < ts_ms <= now_ms + max_drift_ms`.
///
/// # Errors
/// [`ConsensusError::TimestampTooOld`] if `ts_ms <= median_ms` (permanent);
/// [`ConsensusError::TimestampTooFarInFuture`] if `ts_ms > now_ms + max_drift_ms`
/// (transient: the block may become valid once the clock reaches it).
pub fn check_timestamp(
    ts_ms: u64,
    median_ms: u64,
    now_ms: u64,
    max_drift_ms: u64,
) -> Result<(), ConsensusError> {
    if ts_ms <= median_ms {
        return Err(ConsensusError::TimestampTooOld {
            got: ts_ms,
            median: median_ms,
        });
    }
    let max = now_ms.saturating_add(max_drift_ms);
    if ts_ms > max {
        return Err(ConsensusError::TimestampTooFarInFuture { got: ts_ms, max });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn median_of_empty_is_none() {
        assert_eq!(median_time_past(&[]), None);
    }

    #[test]
    fn median_near_genesis_uses_what_there_is() {
        assert_eq!(median_time_past(&[5]), Some(5));
        // Even count: the upper middle value.
        assert_eq!(median_time_past(&[30, 10]), Some(30));
        assert_eq!(median_time_past(&[30, 10, 20]), Some(20));
    }

    #[test]
    fn median_reads_only_the_last_eleven() {
        // The first value is huge but outside the window.
        let mut ts = vec![u64::MAX];
        ts.extend(1..=11);
        assert_eq!(median_time_past(&ts), Some(6));
    }

    proptest! {
        #[test]
        fn median_matches_sort_of_window(ts in proptest::collection::vec(any::<u64>(), 1..40)) {
            let window = &ts[ts.len().saturating_sub(MEDIAN_TIME_SPAN)..];
            let mut sorted = window.to_vec();
            sorted.sort_unstable();
            prop_assert_eq!(median_time_past(&ts), Some(sorted[sorted.len() / 2]));
        }
    }

    #[test]
    fn timestamp_bounds() {
        assert_eq!(check_timestamp(101, 100, 1_000, 50), Ok(()));
        assert_eq!(check_timestamp(1_050, 100, 1_000, 50), Ok(()));
        assert_eq!(
            check_timestamp(100, 100, 1_000, 50),
            Err(ConsensusError::TimestampTooOld {
                got: 100,
                median: 100
            })
        );
        let future = check_timestamp(1_051, 100, 1_000, 50).unwrap_err();
        assert_eq!(
            future,
            ConsensusError::TimestampTooFarInFuture {
                got: 1_051,
                max: 1_050
            }
        );
        assert!(future.is_transient());
        assert!(
            !check_timestamp(1, 100, 1_000, 50)
                .unwrap_err()
                .is_transient()
        );
        // The same block is accepted once the clock has caught up.
        assert_eq!(check_timestamp(1_051, 100, 1_001, 50), Ok(()));
        // No overflow at the end of time.
        assert_eq!(check_timestamp(u64::MAX, 100, u64::MAX, u64::MAX), Ok(()));
    }
}
