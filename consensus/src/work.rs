//! Work: the expected number of hashes a target costs, and the fork-choice comparison.
//!
//! A block's work is `2^256 / (target + 1)`, the expected number of sha256d evaluations
//! to find a hash `<= target`. A chain's work is the sum over its blocks; the best chain
//! is the one with the most (never the most blocks: a long chain of easy blocks must not
//! beat a short chain of hard ones).

use std::fmt;

use ruint::aliases::U256;

use crate::target::Target;

/// An amount of proof of work (expected hashes), for one block or summed over a chain.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Work(U256);

impl Work {
    /// No work: the cumulative work before genesis.
    pub const ZERO: Self = Self(U256::ZERO);

    /// The work a block with this target proves: `2^256 / (target + 1)`.
    ///
    /// 2^256 does not fit 256 bits, so this computes it as Bitcoin's `GetBlockProof`
    /// does: `2^256 / (t + 1) = (2^256 - t - 1) / (t + 1) + 1 = !t / (t + 1) + 1`.
    /// For `t = 2^256 - 1` (not reachable from a compact target) the work is 1.
    #[must_use]
    pub fn from_target(target: &Target) -> Self {
        let t = target.as_u256();
        let work = match t.checked_add(U256::ONE) {
            // `!t / (t + 1) < 2^256 - 1` because t >= 1, so adding 1 cannot overflow.
            Some(divisor) => (!t)
                .checked_div(divisor)
                .and_then(|q| q.checked_add(U256::ONE))
                .unwrap_or(U256::ONE),
            None => U256::ONE,
        };
        Self(work)
    }

    /// Wraps a 256-bit amount (e.g. read back from the store).
    #[must_use]
    pub const fn from_u256(value: U256) -> Self {
        Self(value)
    }

    /// The amount as a 256-bit integer.
    #[must_use]
    pub const fn as_u256(&self) -> U256 {
        self.0
    }

    /// Big-endian bytes, so byte-wise order equals numeric order (handy as a store key).
    #[must_use]
    pub fn to_be_bytes(&self) -> [u8; 32] {
        self.0.to_be_bytes()
    }

    /// Inverse of [`Work::to_be_bytes`].
    #[must_use]
    pub fn from_be_bytes(bytes: [u8; 32]) -> Self {
        Self(U256::from_be_bytes(bytes))
    }

    /// Cumulative work, or `None` past 2^256 - 1.
    #[must_use]
    pub fn checked_add(self, other: Self) -> Option<Self> {
        self.0.checked_add(other.0).map(Self)
    }

    /// Cumulative work, saturating at 2^256 - 1.
    ///
    /// Saturation needs a chain whose blocks prove ~2^256 expected hashes, which no
    /// hardware performs; were it ever reached, saturated chains would tie and first-seen
    /// would decide, which is still a consistent choice.
    #[must_use]
    pub fn saturating_add(self, other: Self) -> Self {
        Self(self.0.saturating_add(other.0))
    }
}

impl From<&Target> for Work {
    fn from(target: &Target) -> Self {
        Self::from_target(target)
    }
}

impl fmt::Display for Work {
    /// Decimal, the unit being "expected hashes".
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0, f)
    }
}

/// The outcome of comparing a candidate tip with the current one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TipChoice {
    /// Keep the current tip (the candidate has less or equal work).
    KeepCurrent,
    /// Switch to the candidate (it has strictly more cumulative work).
    SwitchToCandidate,
}

/// Fork choice: the candidate tip replaces the current one only with strictly more
/// cumulative work. On a tie the tip seen first stays, so a node never flips between
/// equal branches and an attacker cannot force a reorg without doing more work.
#[must_use]
pub fn choose_tip(current: Work, candidate: Work) -> TipChoice {
    if candidate > current {
        TipChoice::SwitchToCandidate
    } else {
        TipChoice::KeepCurrent
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::target::CompactTarget;

    fn work_of(bits: u32) -> Work {
        Work::from_target(&Target::from_compact(CompactTarget(bits)).unwrap())
    }

    #[test]
    fn known_values() {
        // Bitcoin's genesis difficulty-1 work: 2^256 / (0xffff * 2^208 + 1) = 0x100010001.
        assert_eq!(
            work_of(0x1d00_ffff).as_u256(),
            U256::from(0x1_0001_0001_u64)
        );
        // Target 1: 2^256 / 2 = 2^255.
        assert_eq!(Work::from_target(&Target::MIN).as_u256(), U256::ONE << 255);
        // Target 2^256 - 1: exactly one hash expected.
        assert_eq!(Work::from_target(&Target::MAX).as_u256(), U256::ONE);
        // Target 2^255 - 1: 2.
        let half = Target::new((U256::ONE << 255) - U256::ONE).unwrap();
        assert_eq!(Work::from_target(&half).as_u256(), U256::from(2_u64));
    }

    proptest! {
        #[test]
        fn matches_exact_division(bytes in any::<[u8; 32]>(), shift in 0_usize..256) {
            let t = U256::from_be_bytes(bytes) >> shift;
            prop_assume!(!t.is_zero() && t != U256::MAX);
            // Reference in 512 bits: 2^256 / (t + 1).
            let two256 = ruint::aliases::U512::ONE << 256;
            let exact = two256 / (ruint::aliases::U512::from(t) + ruint::aliases::U512::ONE);
            let w = Work::from_target(&Target::new(t).unwrap());
            prop_assert_eq!(ruint::aliases::U512::from(w.as_u256()), exact);
        }

        #[test]
        fn harder_targets_prove_more_work(a in any::<[u8; 32]>(), b in any::<[u8; 32]>()) {
            let (a, b) = (U256::from_be_bytes(a), U256::from_be_bytes(b));
            prop_assume!(!a.is_zero() && !b.is_zero());
            let (ta, tb) = (Target::new(a).unwrap(), Target::new(b).unwrap());
            if ta <= tb {
                prop_assert!(Work::from_target(&ta) >= Work::from_target(&tb));
            }
        }

        #[test]
        fn bytes_round_trip_and_order(a in any::<[u8; 32]>(), b in any::<[u8; 32]>()) {
            let (wa, wb) = (Work::from_be_bytes(a), Work::from_be_bytes(b));
            prop_assert_eq!(wa.to_be_bytes(), a);
            prop_assert_eq!(wa.cmp(&wb), a.cmp(&b));
        }
    }

    #[test]
    fn cumulative_addition() {
        let one = Work::from_u256(U256::ONE);
        assert_eq!(Work::ZERO.checked_add(one), Some(one));
        let max = Work::from_u256(U256::MAX);
        assert_eq!(max.checked_add(one), None);
        assert_eq!(max.saturating_add(one), max);
        assert_eq!(Work::default(), Work::ZERO);
    }

    #[test]
    fn fork_choice_needs_strictly_more_work() {
        let (a, b) = (work_of(0x1d00_ffff), work_of(0x1c00_ffff));
        assert!(b > a);
        assert_eq!(choose_tip(a, b), TipChoice::SwitchToCandidate);
        assert_eq!(choose_tip(b, a), TipChoice::KeepCurrent);
        // Tie: first seen stays.
        assert_eq!(choose_tip(a, a), TipChoice::KeepCurrent);
        // Two easy blocks vs one hard one: work, not length, decides.
        let two_easy = a.saturating_add(a);
        assert_eq!(choose_tip(two_easy, b), TipChoice::SwitchToCandidate);
    }
}
