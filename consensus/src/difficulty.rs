//! Difficulty: the per-block ASERT rule that steers block time toward `target_block_ms`.
//!
//! This is Bitcoin Cash's **aserti3-2d** (the November 2020 DAA, spec
//! `2020-11-15-asert.md`; reference `CalculateASERT` in Bitcoin Cash Node's `pow.cpp`),
//! in the same integer arithmetic, with milliseconds for seconds:
//!
//! ```text
//! exponent = ((time_diff - spacing * (height_diff + 1)) * 2^16) / half_life   (truncating)
//! shifts   = exponent >> 16                     (arithmetic, floors)
//! frac     = exponent mod 2^16
//! factor   = 2^16 + ((195766423245049 f + 971821376 f^2 + 5127 f^3 + 2^47) >> 48)
//! next     = (anchor_target * factor) * 2^shifts / 2^16, then 0 -> 1 and > pow_limit -> pow_limit
//! ```
//!
//! `factor / 2^16` approximates `2^(frac / 2^16)` (cubic, error < 0.013 %); the
//! target doubles for every `half_life` the chain is behind schedule and halves for
//! every `half_life` ahead, measured from a fixed anchor, so errors never accumulate.
//!
//! Anchor. Ours is the genesis block (height 0, its timestamp, its target). BCH measures
//! time from the anchor's *parent*; genesis has none, so we place a virtual parent one
//! `target_block_ms` before genesis, i.e. call the BCH function with
//! `time_diff = parent_ts - genesis_ts + target_block_ms` and `height_diff = parent
//! height`. The exponent then reads `(parent_ts - genesis_ts - target_block_ms *
//! parent_height) / half_life`: zero when every block so far came on schedule, so
//! block 1 and every on-schedule block get exactly the genesis target.
//!
//! One deliberate widening. BCH requires `pow_limit < 2^224` so `target * factor` fits
//! 256 bits; a CPU devnet wants easier floors than that, so we multiply in 320 bits.
//! Wherever BCH's precondition holds the results are identical (its overflow branch
//! returns `pow_limit`, exactly what the clamp of the wider value gives), and BCH's
//! published test vectors pass unchanged (see `tests/asert_vectors.rs`). Time and height
//! differences are taken in saturating `i128`, so no input can overflow or panic: a
//! saturated exponent lands on the same clamp it would reach exactly.

use std::num::NonZeroU64;

use ruint::aliases::{U256, U320};
use serde::{Deserialize, Serialize};

use crate::error::ConsensusError;
use crate::target::{CompactTarget, Target};

/// Fixed-point radix bits of the exponent.
const RADIX_BITS: u32 = 16;

/// Difficulty parameters, carried by genesis.json. Validated on construction and on
/// deserialisation, so a value of this type is always usable by [`next_target`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "RawDifficultyParams", into = "RawDifficultyParams")]
pub struct DifficultyParams {
    target_block_ms: NonZeroU64,
    half_life_ms: NonZeroU64,
    pow_limit: CompactTarget,
    pow_limit_target: Target,
}

/// The wire form of [`DifficultyParams`] (unknown fields rejected).
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDifficultyParams {
    target_block_ms: u64,
    half_life_ms: u64,
    pow_limit: CompactTarget,
}

impl DifficultyParams {
    /// Checks and builds the parameters.
    ///
    /// * `target_block_ms`: the block interval the rule steers toward (> 0).
    /// * `half_life_ms`: how far behind (ahead of) schedule doubles (halves) the
    ///   target (> 0). BCH uses 2 days for 10-minute blocks, i.e. 288 block times.
    /// * `pow_limit`: the easiest allowed target, the difficulty floor; must be a
    ///   canonical compact target.
    ///
    /// # Errors
    /// [`ConsensusError::ZeroDifficultyParam`] naming the zero field, or
    /// [`ConsensusError::InvalidPowLimit`].
    pub fn new(
        target_block_ms: u64,
        half_life_ms: u64,
        pow_limit: CompactTarget,
    ) -> Result<Self, ConsensusError> {
        let target_block_ms =
            NonZeroU64::new(target_block_ms).ok_or(ConsensusError::ZeroDifficultyParam {
                field: "target_block_ms",
            })?;
        let half_life_ms =
            NonZeroU64::new(half_life_ms).ok_or(ConsensusError::ZeroDifficultyParam {
                field: "half_life_ms",
            })?;
        let pow_limit_target =
            Target::from_compact(pow_limit).map_err(|e| ConsensusError::InvalidPowLimit {
                source: Box::new(e),
            })?;
        Ok(Self {
            target_block_ms,
            half_life_ms,
            pow_limit,
            pow_limit_target,
        })
    }

    /// The block interval the rule steers toward, in ms.
    #[must_use]
    pub const fn target_block_ms(&self) -> u64 {
        self.target_block_ms.get()
    }

    /// The ASERT half-life, in ms.
    #[must_use]
    pub const fn half_life_ms(&self) -> u64 {
        self.half_life_ms.get()
    }

    /// The easiest allowed target, in compact form.
    #[must_use]
    pub const fn pow_limit(&self) -> CompactTarget {
        self.pow_limit
    }

    /// The easiest allowed target, decoded.
    #[must_use]
    pub const fn pow_limit_target(&self) -> Target {
        self.pow_limit_target
    }

    /// Checks that an anchor (the genesis block) is admissible: its target no easier
    /// than `pow_limit`. Genesis loading calls this once.
    ///
    /// # Errors
    /// [`ConsensusError::AnchorAbovePowLimit`].
    pub fn check_anchor(&self, anchor: &Anchor) -> Result<(), ConsensusError> {
        if anchor.target > self.pow_limit_target {
            return Err(ConsensusError::AnchorAbovePowLimit {
                got: anchor.target,
                max: self.pow_limit_target,
            });
        }
        Ok(())
    }
}

impl TryFrom<RawDifficultyParams> for DifficultyParams {
    type Error = ConsensusError;

    fn try_from(raw: RawDifficultyParams) -> Result<Self, ConsensusError> {
        Self::new(raw.target_block_ms, raw.half_life_ms, raw.pow_limit)
    }
}

impl From<DifficultyParams> for RawDifficultyParams {
    fn from(p: DifficultyParams) -> Self {
        Self {
            target_block_ms: p.target_block_ms(),
            half_life_ms: p.half_life_ms(),
            pow_limit: p.pow_limit,
        }
    }
}

/// The ASERT anchor: the genesis block's target and timestamp (its height is 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Anchor {
    /// The genesis target, decoded.
    pub target: Target,
    /// The genesis timestamp, ms since the Unix epoch.
    pub timestamp_ms: u64,
}

/// The target a child of the given parent must carry: a pure function of genesis and
/// the parent's height and timestamp, clamped to `pow_limit` and never zero.
#[must_use]
pub fn next_target(
    params: &DifficultyParams,
    anchor: &Anchor,
    parent_height: u64,
    parent_timestamp_ms: u64,
) -> CompactTarget {
    // Time since genesis's virtual parent, one target block time before genesis.
    let time_diff = i128::from(parent_timestamp_ms)
        .saturating_sub(i128::from(anchor.timestamp_ms))
        .saturating_add(i128::from(params.target_block_ms()));
    aserti3_2d(
        &anchor.target,
        params.target_block_ms(),
        time_diff,
        parent_height,
        &params.pow_limit_target,
        params.half_life_ms,
    )
    .to_compact()
}

/// Checks a header's target against the rule's output.
///
/// # Errors
/// [`ConsensusError::TargetMismatch`] if they differ.
pub fn check_target(got: CompactTarget, expected: CompactTarget) -> Result<(), ConsensusError> {
    if got == expected {
        Ok(())
    } else {
        Err(ConsensusError::TargetMismatch { got, expected })
    }
}

/// Bitcoin Cash's `CalculateASERT`, unit-agnostic (spacing, time and half-life in the
/// same unit): the target for the block after one `height_diff` blocks past the anchor
/// whose timestamp is `time_diff` after the anchor's parent.
///
/// Public so BCH's test vectors can be run against it directly; the chain calls
/// [`next_target`].
#[must_use]
pub fn aserti3_2d(
    anchor_target: &Target,
    target_spacing: u64,
    time_diff: i128,
    height_diff: u64,
    pow_limit: &Target,
    half_life: NonZeroU64,
) -> Target {
    let ideal =
        i128::from(target_spacing).saturating_mul(i128::from(height_diff).saturating_add(1));
    // Truncating division, as C++ `/` (the spec's `trunc_div`). The divisor is positive,
    // so `checked_div` (which fails only on zero or `MIN / -1`) always succeeds.
    let exponent = time_diff
        .saturating_sub(ideal)
        .saturating_mul(1 << RADIX_BITS)
        .checked_div(i128::from(half_life.get()))
        .unwrap_or_default();
    // Arithmetic shift: floors, so `frac` below is the non-negative remainder.
    let shifts = exponent
        .wrapping_shr(RADIX_BITS)
        .saturating_sub(i128::from(RADIX_BITS));
    // Two's-complement low 16 bits, as C++ `uint16_t(exponent)`.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let frac = u64::from(exponent as u16);
    let factor = pow2_frac_factor(frac);

    let [l0, l1, l2, l3] = anchor_target.as_u256().into_limbs();
    // < 2^256 * 2^17: fits 320 bits, so the multiplication is exact.
    let product = U320::from_limbs([l0, l1, l2, l3, 0]).wrapping_mul(U320::from(factor));
    let limit = pow_limit.as_u256();
    let shifted = if shifts <= 0 {
        let right = usize::try_from(shifts.unsigned_abs()).unwrap_or(usize::MAX);
        Some(product.wrapping_shr(right))
    } else {
        let left = usize::try_from(shifts).unwrap_or(usize::MAX);
        // `None` when set bits leave 320 bits: far above any 256-bit limit.
        product.checked_shl(left)
    };
    let next = match shifted {
        None => limit,
        Some(value) => {
            let [l0, l1, l2, l3, l4] = value.into_limbs();
            let narrow = U256::from_limbs([l0, l1, l2, l3]);
            if l4 != 0 || narrow > limit {
                limit
            } else if narrow.is_zero() {
                U256::ONE
            } else {
                narrow
            }
        }
    };
    // `next` is in 1..=limit and `limit` is a valid (non-zero) target.
    Target::new(next).unwrap_or(*pow_limit)
}

/// `2^16 * 2^(frac / 2^16)`, BCH's cubic approximation, for `frac < 2^16`.
///
/// In `u64` exactly as the C++ (unsigned, so wrapping is the defined semantics); the
/// largest sum, at `frac = 65535`, is 18 446 563 080 438 344 768 < 2^64, so it never
/// wraps (checked for every `frac` in the tests). Result in 65536..=131071.
fn pow2_frac_factor(frac: u64) -> u64 {
    let f2 = frac.wrapping_mul(frac);
    let f3 = f2.wrapping_mul(frac);
    let poly = 195_766_423_245_049_u64
        .wrapping_mul(frac)
        .wrapping_add(971_821_376_u64.wrapping_mul(f2))
        .wrapping_add(5_127_u64.wrapping_mul(f3))
        .wrapping_add(1 << 47);
    (1_u64 << RADIX_BITS).wrapping_add(poly.wrapping_shr(48))
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn factor_never_wraps_and_stays_below_two() {
        for frac in 0..(1_u64 << 16) {
            let f = u128::from(frac);
            let exact =
                195_766_423_245_049 * f + 971_821_376 * f * f + 5_127 * f * f * f + (1 << 47);
            assert!(exact < 1 << 64, "wraps at {frac}");
            let factor = pow2_frac_factor(frac);
            assert_eq!(u128::from(factor), (1 << 16) + (exact >> 48));
            assert!((65_536..=131_071).contains(&factor));
        }
        assert_eq!(pow2_frac_factor(0), 65_536);
        assert_eq!(pow2_frac_factor(65_535), 131_071);
    }

    #[test]
    fn factor_is_monotone_and_close_to_exp2() {
        let mut last = 0;
        for frac in 0..(1_u64 << 16) {
            let factor = pow2_frac_factor(frac);
            assert!(factor >= last);
            last = factor;
            #[allow(clippy::cast_precision_loss)]
            let exact = 65_536.0 * (frac as f64 / 65_536.0).exp2();
            #[allow(clippy::cast_precision_loss)]
            let rel = (factor as f64 - exact).abs() / exact;
            assert!(rel < 1.5e-4, "frac {frac}: {factor} vs {exact}");
        }
    }

    fn params(limit: u32) -> DifficultyParams {
        DifficultyParams::new(10_000, 600_000, CompactTarget(limit)).unwrap()
    }

    #[test]
    fn params_reject_zero_and_bad_limit() {
        assert_eq!(
            DifficultyParams::new(0, 1, CompactTarget(0x1d00_ffff)),
            Err(ConsensusError::ZeroDifficultyParam {
                field: "target_block_ms"
            })
        );
        assert_eq!(
            DifficultyParams::new(1, 0, CompactTarget(0x1d00_ffff)),
            Err(ConsensusError::ZeroDifficultyParam {
                field: "half_life_ms"
            })
        );
        assert!(matches!(
            DifficultyParams::new(1, 1, CompactTarget(0x2100_0000)),
            Err(ConsensusError::InvalidPowLimit { .. })
        ));
    }

    #[test]
    fn params_serde_round_trip_and_validation() {
        let p = params(0x2000_ffff);
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(
            json,
            r#"{"target_block_ms":10000,"half_life_ms":600000,"pow_limit":"0x2000ffff"}"#
        );
        assert_eq!(serde_json::from_str::<DifficultyParams>(&json).unwrap(), p);
        let zero = r#"{"target_block_ms":0,"half_life_ms":1,"pow_limit":"0x2000ffff"}"#;
        let err = serde_json::from_str::<DifficultyParams>(zero)
            .unwrap_err()
            .to_string();
        assert!(err.contains("target_block_ms"), "{err}");
        let unknown = r#"{"target_block_ms":1,"half_life_ms":1,"pow_limit":"0x2000ffff","x":1}"#;
        let err = serde_json::from_str::<DifficultyParams>(unknown)
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field"), "{err}");
        let noncanonical = r#"{"target_block_ms":1,"half_life_ms":1,"pow_limit":"0x04001234"}"#;
        let err = serde_json::from_str::<DifficultyParams>(noncanonical)
            .unwrap_err()
            .to_string();
        assert!(err.contains("pow_limit"), "{err}");
    }

    #[test]
    fn anchor_must_not_be_easier_than_the_floor() {
        let p = params(0x1f00_ffff);
        let easy = Target::from_compact(CompactTarget(0x2000_ffff)).unwrap();
        let hard = Target::from_compact(CompactTarget(0x1e00_ffff)).unwrap();
        assert!(
            p.check_anchor(&Anchor {
                target: hard,
                timestamp_ms: 0
            })
            .is_ok()
        );
        assert_eq!(
            p.check_anchor(&Anchor {
                target: easy,
                timestamp_ms: 0
            }),
            Err(ConsensusError::AnchorAbovePowLimit {
                got: easy,
                max: p.pow_limit_target()
            })
        );
    }

    /// A canonical compact target with a random mantissa and size, at most `max_size`.
    fn compact_strategy(max_size: u32) -> impl Strategy<Value = CompactTarget> {
        (0x0001_0000_u32..=0x007f_ffff, 4..=max_size)
            .prop_map(|(m, s)| Target::from_compact(CompactTarget(s << 24 | m)))
            .prop_filter_map("canonical", Result::ok)
            .prop_map(|t| t.to_compact())
    }

    const LIMIT: u32 = 0x2100_ffff; // the easiest canonical compact with a 16-bit mantissa

    fn target(c: CompactTarget) -> Target {
        Target::from_compact(c).unwrap()
    }

    proptest! {
        #[test]
        fn on_schedule_keeps_the_target(
            c in compact_strategy(0x20), genesis in 0_u64..1 << 50, h in 0_u64..1 << 30,
            spacing in 1_u64..1 << 20, hl in 1_u64..1 << 30,
        ) {
            let p = DifficultyParams::new(spacing, hl, CompactTarget(LIMIT)).unwrap();
            let anchor = Anchor { target: target(c), timestamp_ms: genesis };
            let next = next_target(&p, &anchor, h, genesis + h * spacing);
            prop_assert_eq!(next, c);
        }

        #[test]
        fn one_half_life_behind_doubles_ahead_halves(
            c in compact_strategy(0x1f), genesis in 1_u64 << 40..1 << 50, h in 1_u64..1 << 20,
            spacing in 1_u64..1 << 12, hl in 1_u64..1 << 30,
        ) {
            let p = DifficultyParams::new(spacing, hl, CompactTarget(LIMIT)).unwrap();
            let t = target(c);
            let anchor = Anchor { target: t, timestamp_ms: genesis };
            let on_time = genesis + h * spacing;
            let late = next_target(&p, &anchor, h, on_time + hl);
            let early = next_target(&p, &anchor, h, on_time - hl);
            let doubled = Target::new(t.as_u256() << 1).unwrap().to_compact();
            let halved = Target::new(t.as_u256() >> 1).unwrap().to_compact();
            prop_assert_eq!(late, doubled);
            prop_assert_eq!(early, halved);
        }

        #[test]
        fn monotone_in_time_and_height(
            c in compact_strategy(0x20), genesis in 0_u64..1 << 50, h in 0_u64..1 << 30,
            t1 in 0_u64..1 << 52, t2 in 0_u64..1 << 52, dh in 0_u64..1 << 20,
        ) {
            let p = params(LIMIT);
            let anchor = Anchor { target: target(c), timestamp_ms: genesis };
            let (early, late) = (t1.min(t2), t1.max(t2));
            let at = |height, ts| target(next_target(&p, &anchor, height, ts));
            // Later parent -> easier (or equal) target; more blocks by the same time -> harder.
            prop_assert!(at(h, early) <= at(h, late));
            prop_assert!(at(h + dh, late) <= at(h, late));
        }

        #[test]
        fn result_is_a_valid_target_within_the_floor(
            c in compact_strategy(0x1e), genesis in any::<u64>(), h in any::<u64>(),
            ts in any::<u64>(), spacing in 1_u64.., hl in 1_u64..,
        ) {
            let p = DifficultyParams::new(spacing, hl, CompactTarget(0x1e7f_ffff)).unwrap();
            let anchor = Anchor { target: target(c), timestamp_ms: genesis };
            let next = next_target(&p, &anchor, h, ts);
            let decoded = Target::from_compact(next);
            prop_assert!(decoded.is_ok(), "{next} does not decode");
            prop_assert!(decoded.unwrap() <= p.pow_limit_target());
        }
    }

    #[test]
    fn clamps_at_the_floor_and_never_reaches_zero() {
        let p = params(0x1f00_ffff);
        let anchor = Anchor {
            target: target(CompactTarget(0x1e00_ffff)),
            timestamp_ms: 0,
        };
        // Far behind schedule: the floor exactly, however far.
        assert_eq!(next_target(&p, &anchor, 0, 100 * 600_000), p.pow_limit());
        assert_eq!(next_target(&p, &anchor, 0, u64::MAX), p.pow_limit());
        // Far ahead of schedule: the hardest target, 1, never 0.
        assert_eq!(
            next_target(&p, &anchor, u64::MAX, 0),
            CompactTarget(0x0101_0000)
        );
        assert_eq!(
            next_target(&p, &anchor, 1 << 40, 0),
            Target::MIN.to_compact()
        );
    }

    #[test]
    fn floor_above_bch_limit_is_handled_in_320_bits() {
        // A floor of ~2^255 (BCH would need < 2^224): one half-life late from 2^254
        // gives exactly 2^255 - no overflow, no clamp.
        let p = DifficultyParams::new(1_000, 10_000, CompactTarget(0x2100_ffff)).unwrap();
        let t = Target::new(U256::ONE << 254).unwrap();
        let anchor = Anchor {
            target: t,
            timestamp_ms: 0,
        };
        let next = next_target(&p, &anchor, 0, 10_000);
        assert_eq!(target(next).as_u256(), U256::ONE << 255);
        // Three half-lives late: clamped to the floor.
        assert_eq!(next_target(&p, &anchor, 0, 30_000), p.pow_limit());
    }

    #[test]
    fn check_target_reports_both() {
        assert_eq!(check_target(CompactTarget(1), CompactTarget(1)), Ok(()));
        assert_eq!(
            check_target(CompactTarget(1), CompactTarget(2)),
            Err(ConsensusError::TargetMismatch {
                got: CompactTarget(1),
                expected: CompactTarget(2)
            })
        );
    }
}
