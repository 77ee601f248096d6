//! Aggregation: a block's updates (pseudo-gradients, in block order) -> one vector, the
//! `g_bar` that `state::apply` feeds to the server optimizer.
//!
//! Sits between validation (which has already checked every update's length and that every
//! value is finite) and `state.rs`. The rule is fixed by genesis; it is a consensus rule.
//!
//! # Determinism (why every machine computes the same bits)
//!
//! * Only IEEE 754 basic operations are used (`+ - * /`, and `sqrt` in state.rs), on `f32`
//!   (krum's distances on `f64`). IEEE 754 requires each to be correctly rounded
//!   (round-to-nearest-even), so each has exactly one result on every conforming machine.
//!   No libm function (`powf`, `exp`, ...) is used: those are not guaranteed bit-identical
//!   across platforms.
//! * Rust never contracts `a * b + c` into a fused multiply-add and never reassociates
//!   floating-point expressions (there is no fast-math), so the expression written is the
//!   one computed. Auto-vectorisation runs the same per-element operation in several lanes;
//!   it does not change the per-element order of a reduction across updates.
//! * The order is fixed: per element, updates are summed in block order starting from
//!   `0.0`, then the sum is scaled once. Krum's squared distances are f64 sums with a fixed
//!   8-lane order (`squared_distance`). Rules that sort (median, trimmed mean) sort each
//!   coordinate with `f32::total_cmp`, a total order, so the sorted sequence is unique (equal
//!   values have equal bits) whichever sort algorithm std uses; the kept values are then
//!   summed in ascending order. No parallel reduction.
//! * The thread doing this MUST NOT have flush-to-zero / denormals-are-zero set: those
//!   modes change subnormal results. The PPO training thread may set them (DESIGN §8); block
//!   validation and templating must run on a thread that has not. Targets must use SSE2 or
//!   better for f32 (all x86_64 and aarch64 targets do; no x87 extended precision).
//!
//! Inputs are finite (validation rule 6), so `total_cmp`'s NaN placement never matters;
//! an overflow to infinity here is caught by `state::apply`, which rejects any non-finite
//! state (the block is invalid).

use serde::{Deserialize, Serialize};

use crate::ChainError;

/// How a block's updates combine into one vector (genesis `aggregation`). A consensus rule.
///
/// JSON: `{"rule":"mean"}`, `{"rule":"sqrt_scaled_mean"}`, `{"rule":"weighted_mean"}`,
/// `{"rule":"median"}`, `{"rule":"sqrt_scaled_median"}`, `{"rule":"trimmed_mean","k":1}`,
/// `{"rule":"krum","f":1}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "snake_case", deny_unknown_fields)]
pub enum AggregationRule {
    /// The paper's plain average: `g_bar = (1/m) sum g_i`.
    Mean,
    /// The sum over the square root of the count, `g_bar = (1/sqrt(m)) sum g_i`: the mean
    /// scaled by `sqrt(m)`. With one update it is exactly `mean` (a solo node is plain PPO);
    /// with m updates from the same base, whose average has 1/m of one update's noise
    /// variance, the server step grows by `sqrt(m)` (the square-root scaling rule for larger
    /// batches). Plain `mean` moves the model no further per block than a single update,
    /// so more workers would mean no more progress per block.
    SqrtScaledMean,
    /// Average weighted by each update's `samples` (env steps used).
    WeightedMean,
    /// Coordinate-wise median (the mean of the two middle values for an even count).
    Median,
    /// The median scaled by `sqrt(n_eff)`, `n_eff = (sum w)^2 / sum w^2` (Kish's effective
    /// count; `n` with equal weights): the median's robustness with sqrt_scaled_mean's
    /// growth of the step with the number of independent updates. Pseudonyms that split a
    /// fixed weight into many small updates raise `n_eff` at most to the block's update
    /// count, so they can inflate the step by at most `sqrt(max_updates / n_honest)`,
    /// under the step bound; they cannot steer its direction past the median's.
    SqrtScaledMedian,
    /// Coordinate-wise mean after dropping the `k` smallest and `k` largest values.
    /// Needs at least `2k + 1` updates.
    TrimmedMean {
        /// Values dropped at each end, per coordinate.
        k: u32,
    },
    /// Krum (Blanchard et al. 2017): the single update whose summed squared distance to its
    /// `n - f - 2` nearest others is smallest (ties: the earliest in block order). Needs at
    /// least `2f + 3` updates.
    Krum {
        /// Number of Byzantine updates tolerated.
        f: u32,
    },
}

impl AggregationRule {
    /// The fewest updates a block must carry for this rule to be defined. Genesis loading
    /// checks `min_updates >= rule.min_updates()`.
    #[must_use]
    pub fn min_updates(&self) -> usize {
        let need = match *self {
            Self::Mean
            | Self::SqrtScaledMean
            | Self::WeightedMean
            | Self::Median
            | Self::SqrtScaledMedian => 1,
            Self::TrimmedMean { k } => u64::from(k).saturating_mul(2).saturating_add(1),
            Self::Krum { f } => u64::from(f).saturating_mul(2).saturating_add(3),
        };
        usize::try_from(need).unwrap_or(usize::MAX)
    }
}

impl AggregationRule {
    /// Whether the rule is defined for per-update weights (genesis `limits.shares`):
    /// the means weigh each update, the medians count it as many times as its weight.
    /// Trimmed mean and krum trim or pick by update count and `weighted_mean` weighs by
    /// self-reported samples, so none of them may run on share weights.
    #[must_use]
    pub const fn takes_weights(&self) -> bool {
        matches!(
            self,
            Self::Mean | Self::SqrtScaledMean | Self::Median | Self::SqrtScaledMedian
        )
    }
}

impl std::fmt::Display for AggregationRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mean => f.write_str("mean"),
            Self::SqrtScaledMean => f.write_str("sqrt_scaled_mean"),
            Self::WeightedMean => f.write_str("weighted_mean"),
            Self::Median => f.write_str("median"),
            Self::SqrtScaledMedian => f.write_str("sqrt_scaled_median"),
            Self::TrimmedMean { k } => write!(f, "trimmed_mean(k={k})"),
            Self::Krum { f: byz } => write!(f, "krum(f={byz})"),
        }
    }
}

/// One update as aggregation sees it: its values, how many env steps produced it, and
/// its weight (`share::weight`: its proof-of-work share count, or 1).
#[derive(Debug, Clone, Copy)]
pub struct UpdateView<'a> {
    /// The pseudo-gradient (`base params - locally trained params`), in the model's layout.
    pub values: &'a [f32],
    /// Env steps used (the `weighted_mean` weight).
    pub samples: u64,
    /// Aggregation weight of `mean`, `sqrt_scaled_mean` and `median` (1 when genesis
    /// weighs no shares: the unweighted rules, bit for bit).
    pub weight: u64,
}

/// Combines `updates` (in block order) by `rule`.
///
/// # Errors
/// No updates, vectors of different lengths (the first one's length is the expected one),
/// fewer updates than the rule needs, or (weighted_mean) a zero or overflowing sample total.
pub fn aggregate(
    rule: AggregationRule,
    updates: &[UpdateView<'_>],
) -> Result<Vec<f32>, ChainError> {
    let first = updates.first().ok_or(ChainError::NoUpdates)?;
    let dim = first.values.len();
    for (index, u) in updates.iter().enumerate() {
        if u.values.len() != dim {
            return Err(ChainError::UpdateLength {
                index,
                got: u.values.len(),
                expected: dim,
            });
        }
    }
    let need = rule.min_updates();
    if updates.len() < need {
        return Err(ChainError::TooFewForRule {
            rule: rule.to_string(),
            got: updates.len(),
            expected: need,
        });
    }
    if updates.iter().any(|u| u.weight != 1) {
        let total = updates
            .iter()
            .try_fold(0u64, |acc, u| acc.checked_add(u.weight))
            .filter(|&t| t > 0 && t < 1 << 24)
            .ok_or(ChainError::BadWeightTotal)?;
        let n = updates.len() as f32;
        return match rule {
            AggregationRule::Mean => Ok(weighted_sum_divided(updates, dim, total, n)),
            AggregationRule::SqrtScaledMean => {
                Ok(weighted_sum_divided(updates, dim, total, n.sqrt()))
            }
            AggregationRule::Median => Ok(weighted_median(updates, dim, total)),
            AggregationRule::SqrtScaledMedian => {
                let mut g = weighted_median(updates, dim, total);
                scale(&mut g, effective_count(updates, total).sqrt());
                Ok(g)
            }
            other => Err(ChainError::UnweightedRule {
                rule: other.to_string(),
            }),
        };
    }
    Ok(match rule {
        AggregationRule::Mean => mean(updates, dim),
        AggregationRule::SqrtScaledMean => sqrt_scaled_mean(updates, dim),
        AggregationRule::WeightedMean => weighted_mean(updates, dim)?,
        AggregationRule::Median => median(updates, dim),
        AggregationRule::SqrtScaledMedian => {
            let mut g = median(updates, dim);
            scale(&mut g, (updates.len() as f32).sqrt());
            g
        }
        AggregationRule::TrimmedMean { k } => {
            let n = updates.len();
            let k = usize::try_from(k).unwrap_or(usize::MAX);
            // 2k + 1 <= n checked above.
            let kept = n.saturating_sub(k.saturating_mul(2));
            let scale = kept as f32;
            per_coordinate_sorted(updates, dim, |rows, out| {
                out.fill(0.0);
                // Ascending order per coordinate, then one division.
                for row in rows.iter().skip(k).take(kept) {
                    for (o, &key) in out.iter_mut().zip(*row) {
                        *o += from_key(key);
                    }
                }
                for o in out.iter_mut() {
                    *o /= scale;
                }
            })
        }
        AggregationRule::Krum { f } => krum(updates, usize::try_from(f).unwrap_or(usize::MAX)),
    })
}

/// The unweighted median: per coordinate the middle value, or `a * 0.5 + b * 0.5` of the
/// two middle ones for an even count.
fn median(updates: &[UpdateView<'_>], dim: usize) -> Vec<f32> {
    let n = updates.len();
    // n >= 1 checked above; for odd n both middles are the same row.
    let lo = n.saturating_sub(1) / 2;
    let hi = n / 2;
    per_coordinate_sorted(updates, dim, |rows, out| {
        let (Some(&a), Some(&b)) = (rows.get(lo), rows.get(hi)) else {
            return;
        };
        if lo == hi {
            for (o, &ka) in out.iter_mut().zip(a) {
                *o = from_key(ka);
            }
        } else {
            for ((o, &ka), &kb) in out.iter_mut().zip(a).zip(b) {
                // Halve before adding: no overflow, exact unless subnormal.
                *o = from_key(ka) * 0.5 + from_key(kb) * 0.5;
            }
        }
    })
}

/// Multiplies every coordinate by `s` (one rounding each): the medians' sqrt scaling.
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic only
fn scale(g: &mut [f32], s: f32) {
    for x in g {
        *x *= s;
    }
}

/// Kish's effective count `W^2 / Q` as one f32: `W = sum w_i < 2^24` and `Q = sum w_i^2 <=
/// W^2 < 2^48` are exact u64, each converted to f32 with one rounding, then one division.
/// Equal weights `w` give exactly `n` while `(n w)^2 < 2^24` (both integers exact, their
/// quotient `n` exact); all weights 1 give `n` always, the unweighted rule bit for bit.
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic; u64 products below 2^48
fn effective_count(updates: &[UpdateView<'_>], total: u64) -> f32 {
    let squares = updates.iter().fold(0u64, |acc, u| {
        acc.saturating_add(u.weight.saturating_mul(u.weight))
    });
    let total_sq = total.saturating_mul(total);
    total_sq as f32 / squares.max(1) as f32
}

/// `sum_i u_i` in block order, then `/ n` (n is exact in f32 for any block size < 2^24).
fn mean(updates: &[UpdateView<'_>], dim: usize) -> Vec<f32> {
    sum_divided(updates, dim, updates.len() as f32)
}

/// `sum_i u_i` in block order from `0.0` (as [`mean`]), then `/ s` with
/// `s = (n as f32).sqrt()`, one correctly rounded f32 (exactly 1 for n = 1, 2 for n = 4).
fn sqrt_scaled_mean(updates: &[UpdateView<'_>], dim: usize) -> Vec<f32> {
    sum_divided(updates, dim, (updates.len() as f32).sqrt())
}

/// `sum_i u_i` coordinate-wise in block order starting from `0.0`, then each sum `/ divisor`:
/// the one summation order both mean rules share, so they agree bit for bit on one update.
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic only; no integer overflow possible
fn sum_divided(updates: &[UpdateView<'_>], dim: usize, divisor: f32) -> Vec<f32> {
    let mut acc = vec![0.0f32; dim];
    for u in updates {
        for (a, &x) in acc.iter_mut().zip(u.values) {
            *a += x;
        }
    }
    for a in &mut acc {
        *a /= divisor;
    }
    acc
}

/// The weighted means: `sum_i c_i * u_i` in block order from `0.0`, with the coefficient
/// `c_i = (n * w_i as f32) / (total as f32)` (the weight relative to the mean weight; n
/// updates, `total` their weight), then each sum `/ divisor` (`n` for mean, `sqrt(n)` for
/// sqrt_scaled_mean). `n * w_i` and `total` are below 2^24, hence exact in f32, and the
/// division is one correctly rounded f32. With equal weights every `c_i` is exactly 1,
/// so this is [`sum_divided`] bit for bit.
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic only; integers checked below 2^24
fn weighted_sum_divided(
    updates: &[UpdateView<'_>],
    dim: usize,
    total: u64,
    divisor: f32,
) -> Vec<f32> {
    let n = updates.len() as u64;
    let total_f = total as f32;
    let mut acc = vec![0.0f32; dim];
    for u in updates {
        let c = n.saturating_mul(u.weight) as f32 / total_f;
        for (a, &x) in acc.iter_mut().zip(u.values) {
            *a += c * x;
        }
    }
    for a in &mut acc {
        *a /= divisor;
    }
    acc
}

/// The weighted median: per coordinate, the median of the multiset in which update i's
/// value appears `w_i` times (`total` values): sorted ascending by `f32::total_cmp`, the
/// values at 0-based positions `lo = (total - 1) / 2` and `hi = total / 2`, and for
/// `lo != hi` their mean `a * 0.5 + b * 0.5`, as the unweighted median (which this is,
/// bit for bit, when every weight is 1). Ties between equal values cannot change the
/// result (equal keys are equal bits).
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic; integer sums below 2^24
fn weighted_median(updates: &[UpdateView<'_>], dim: usize, total: u64) -> Vec<f32> {
    let lo = total.saturating_sub(1) / 2;
    let hi = total / 2;
    let mut out = vec![0.0f32; dim];
    let mut column: Vec<i64> = Vec::with_capacity(updates.len());
    for (c, o) in out.iter_mut().enumerate() {
        column.clear();
        for (i, u) in updates.iter().enumerate() {
            let key = i64::from(sort_key(u.values.get(c).copied().unwrap_or(0.0)));
            // Key in the high half, update index in the low: sorts by value, then index.
            column.push((key << 32) | i64::try_from(i).unwrap_or(0));
        }
        column.sort_unstable();
        let (mut a, mut b) = (0i32, 0i32);
        let mut seen = 0u64;
        for &packed in &column {
            let index = usize::try_from(packed & 0xffff_ffff).unwrap_or(usize::MAX);
            let key = i32::try_from(packed >> 32).unwrap_or(0);
            let before = seen;
            seen += updates.get(index).map_or(0, |u| u.weight);
            if before <= lo && lo < seen {
                a = key;
            }
            if hi < seen {
                b = key;
                break;
            }
        }
        *o = if lo == hi {
            from_key(a)
        } else {
            from_key(a) * 0.5 + from_key(b) * 0.5
        };
    }
    out
}

/// `sum_i w_i * u_i` in block order with `w_i = (samples_i as f32) / (total as f32)`, where
/// `total` is the exact u64 sum of the samples. Both u64 -> f32 conversions and the division
/// are correctly rounded, so `w_i` is one well-defined f32 per update.
#[allow(clippy::arithmetic_side_effects)] // f32 arithmetic only; the u64 sum is checked
fn weighted_mean(updates: &[UpdateView<'_>], dim: usize) -> Result<Vec<f32>, ChainError> {
    let total = updates
        .iter()
        .try_fold(0u64, |acc, u| acc.checked_add(u.samples))
        .ok_or(ChainError::BadSampleTotal { got: u64::MAX })?;
    if total == 0 {
        return Err(ChainError::BadSampleTotal { got: 0 });
    }
    let total_f = total as f32;
    let mut acc = vec![0.0f32; dim];
    for u in updates {
        let w = u.samples as f32 / total_f;
        for (a, &x) in acc.iter_mut().zip(u.values) {
            *a += w * x;
        }
    }
    Ok(acc)
}

/// Coordinates per block of the sorting pass (n rows of this many keys stay in L1).
const CHUNK: usize = 512;
/// Up to this many updates, columns are sorted with a sorting network run across a whole
/// chunk of coordinates at once (vectorised min/max); above it, column by column.
const NETWORK_MAX: usize = 32;

/// Sorts every coordinate's n values (block order in, ascending `f32::total_cmp` order
/// out) and lets `reduce` turn the sorted rows of each chunk of coordinates into output:
/// `rows[r][c]` is the r-th smallest value (as a [`sort_key`]) of coordinate `start + c`.
///
/// The sorted sequence of each coordinate is unique (a total order; equal keys are equal
/// bits), so the network and the fallback sort give identical results.
fn per_coordinate_sorted(
    updates: &[UpdateView<'_>],
    dim: usize,
    reduce: impl Fn(&[&[i32]], &mut [f32]),
) -> Vec<f32> {
    let n = updates.len();
    let mut out = vec![0.0f32; dim];
    let mut rows: Vec<Vec<i32>> = vec![vec![0; CHUNK]; n];
    let mut column = Vec::with_capacity(n);
    for (ci, out_chunk) in out.chunks_mut(CHUNK).enumerate() {
        let start = ci.saturating_mul(CHUNK);
        let len = out_chunk.len();
        for (row, u) in rows.iter_mut().zip(updates) {
            let src = u
                .values
                .get(start..start.saturating_add(len))
                .unwrap_or(&[]);
            for (key, &x) in row.iter_mut().zip(src) {
                *key = sort_key(x);
            }
        }
        if n <= NETWORK_MAX {
            odd_even_transposition(&mut rows, len);
        } else {
            for c in 0..len {
                column.clear();
                column.extend(rows.iter().filter_map(|r| r.get(c).copied()));
                column.sort_unstable();
                for (r, &key) in rows.iter_mut().zip(&column) {
                    if let Some(slot) = r.get_mut(c) {
                        *slot = key;
                    }
                }
            }
        }
        let views: Vec<&[i32]> = rows.iter().map(|r| r.get(..len).unwrap_or(&[])).collect();
        reduce(&views, out_chunk);
    }
    out
}

/// Odd-even transposition sort of the columns of `rows` (n rounds of compare-exchange of
/// neighbouring rows sort n values), each compare-exchange applied to `len` columns at once.
fn odd_even_transposition(rows: &mut [Vec<i32>], len: usize) {
    let n = rows.len();
    for round in 0..n {
        let mut i = round % 2;
        while i.saturating_add(1) < n {
            let (head, tail) = rows.split_at_mut(i.saturating_add(1));
            if let (Some(a), Some(b)) = (head.last_mut(), tail.first_mut()) {
                for (x, y) in a.iter_mut().zip(b.iter_mut()).take(len) {
                    let (lo, hi) = ((*x).min(*y), (*x).max(*y));
                    *x = lo;
                    *y = hi;
                }
            }
            i = i.saturating_add(2);
        }
    }
}

/// An i32 whose integer order is `f32::total_cmp`'s order (the same transform std uses):
/// negative values get their magnitude bits flipped. Its own inverse is [`from_key`].
#[allow(clippy::cast_possible_wrap, clippy::cast_sign_loss)] // bit reinterpretation
fn sort_key(x: f32) -> i32 {
    let bits = x.to_bits() as i32;
    bits ^ ((((bits >> 31) as u32) >> 1) as i32)
}

/// Inverse of [`sort_key`].
#[allow(clippy::cast_possible_wrap, clippy::cast_sign_loss)] // bit reinterpretation
fn from_key(key: i32) -> f32 {
    f32::from_bits((key ^ ((((key >> 31) as u32) >> 1) as i32)) as u32)
}

/// `sum (a_i - b_i)^2` in f64 (each f32 is exact in f64): element `i` goes into accumulator
/// `i mod 8` in index order, then the eight are added left to right. A fixed order (so the
/// same bits everywhere) that still lets the compiler vectorise.
#[allow(clippy::arithmetic_side_effects)] // f64 only
fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, ra) = a.as_chunks::<8>();
    let (cb, rb) = b.as_chunks::<8>();
    for (x, y) in ca.iter().zip(cb) {
        for ((s, &x), &y) in acc.iter_mut().zip(x).zip(y) {
            let e = f64::from(x) - f64::from(y);
            *s += e * e;
        }
    }
    for ((s, &x), &y) in acc.iter_mut().zip(ra).zip(rb) {
        let e = f64::from(x) - f64::from(y);
        *s += e * e;
    }
    acc.iter().fold(0.0, |t, &s| t + s)
}

/// Krum: picks the update minimising the sum of squared distances (f64, coordinates in
/// order) to its `n - f - 2` nearest others; ties go to the earliest update.
#[allow(clippy::arithmetic_side_effects)] // float arithmetic; n >= 2f + 3 checked by caller
fn krum(updates: &[UpdateView<'_>], f: usize) -> Vec<f32> {
    let n = updates.len();
    let mut dist = vec![0.0f64; n * n];
    for (i, a) in updates.iter().enumerate() {
        for (j, b) in updates.iter().enumerate().skip(i + 1) {
            let d = squared_distance(a.values, b.values);
            if let Some(slot) = dist.get_mut(i * n + j) {
                *slot = d;
            }
            if let Some(slot) = dist.get_mut(j * n + i) {
                *slot = d;
            }
        }
    }
    let neighbours = n - f - 2;
    let mut best: Option<(f64, usize)> = None;
    let mut row = Vec::with_capacity(n);
    for i in 0..n {
        row.clear();
        row.extend(
            (0..n)
                .filter(|&j| j != i)
                .filter_map(|j| dist.get(i * n + j).copied()),
        );
        row.sort_unstable_by(f64::total_cmp);
        let mut score = 0.0f64;
        for &d in row.iter().take(neighbours) {
            score += d;
        }
        if best.is_none_or(|(s, _)| score.total_cmp(&s).is_lt()) {
            best = Some((score, i));
        }
    }
    best.and_then(|(_, i)| updates.get(i))
        .map(|u| u.values.to_vec())
        .unwrap_or_default()
}

#[cfg(test)]
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::unwrap_used
)]
mod tests {
    use super::*;

    fn views<'a>(vs: &'a [Vec<f32>], samples: &[u64]) -> Vec<UpdateView<'a>> {
        vs.iter()
            .zip(samples)
            .map(|(v, &s)| UpdateView {
                values: v,
                samples: s,
                weight: 1,
            })
            .collect()
    }

    #[test]
    fn mean_is_sum_then_divide() {
        let vs = vec![
            vec![1.0, -2.0, 0.1],
            vec![3.0, 2.0, 0.2],
            vec![5.0, 6.0, 0.3],
        ];
        let got = aggregate(AggregationRule::Mean, &views(&vs, &[1, 1, 1])).unwrap();
        assert_eq!(got[0], 3.0);
        assert_eq!(got[1], 2.0);
        // Exactly the documented order: ((0 + 0.1) + 0.2) + 0.3, then / 3.
        assert_eq!(
            got[2].to_bits(),
            ((0.1f32 + 0.2f32 + 0.3f32) / 3.0).to_bits()
        );
    }

    #[test]
    fn sqrt_scaled_mean_is_sum_over_root_count() {
        let vs = vec![
            vec![1.0, -2.0, 0.1],
            vec![3.0, 2.0, 0.2],
            vec![5.0, 6.0, 0.3],
            vec![-1.0, 2.0, 0.4],
        ];
        let four = aggregate(AggregationRule::SqrtScaledMean, &views(&vs, &[1; 4])).unwrap();
        // sqrt(4) = 2 exactly: the sum halved, summed in block order from 0.
        assert_eq!(four[0], 4.0);
        assert_eq!(four[1], 4.0);
        assert_eq!(
            four[2].to_bits(),
            ((((0.0f32 + 0.1) + 0.2) + 0.3 + 0.4) / 2.0).to_bits()
        );
        // One update: exactly `mean` (a solo node trains as plain PPO).
        let one = &vs[..1];
        assert_eq!(
            aggregate(AggregationRule::SqrtScaledMean, &views(one, &[1])).unwrap(),
            aggregate(AggregationRule::Mean, &views(one, &[1])).unwrap()
        );
        // Three updates: the sum over the rounded sqrt(3), about the mean times 1.732.
        let three = aggregate(AggregationRule::SqrtScaledMean, &views(&vs[..3], &[1; 3])).unwrap();
        assert_eq!(three[0].to_bits(), (9.0f32 / 3.0f32.sqrt()).to_bits());
        assert!((three[0] - 3.0 * 3.0f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn weighted_mean_by_samples() {
        let vs = vec![vec![1.0, 10.0], vec![4.0, -2.0]];
        let got = aggregate(AggregationRule::WeightedMean, &views(&vs, &[1, 3])).unwrap();
        assert_eq!(
            got,
            vec![0.25 * 1.0 + 0.75 * 4.0, 0.25 * 10.0 + 0.75 * -2.0]
        );
        let err = aggregate(AggregationRule::WeightedMean, &views(&vs, &[0, 0])).unwrap_err();
        assert!(matches!(err, ChainError::BadSampleTotal { got: 0 }));
        let err =
            aggregate(AggregationRule::WeightedMean, &views(&vs, &[u64::MAX, 1])).unwrap_err();
        assert!(matches!(err, ChainError::BadSampleTotal { .. }));
    }

    #[test]
    fn median_odd_and_even() {
        let odd = vec![vec![5.0, -1.0], vec![1.0, -3.0], vec![3.0, 7.0]];
        assert_eq!(
            aggregate(AggregationRule::Median, &views(&odd, &[1; 3])).unwrap(),
            vec![3.0, -1.0]
        );
        let even = vec![vec![4.0], vec![1.0], vec![100.0], vec![2.0]];
        assert_eq!(
            aggregate(AggregationRule::Median, &views(&even, &[1; 4])).unwrap(),
            vec![3.0]
        );
        // Huge values do not overflow (halve before adding).
        let big = vec![vec![f32::MAX], vec![f32::MAX]];
        assert_eq!(
            aggregate(AggregationRule::Median, &views(&big, &[1; 2])).unwrap(),
            vec![f32::MAX]
        );
    }

    fn weighted<'a>(vs: &'a [Vec<f32>], weights: &[u64]) -> Vec<UpdateView<'a>> {
        vs.iter()
            .zip(weights)
            .map(|(v, &w)| UpdateView {
                values: v,
                samples: 1,
                weight: w,
            })
            .collect()
    }

    #[test]
    fn sqrt_scaled_median_is_the_median_times_root_effective_count() {
        let vs = vec![vec![5.0, -1.0], vec![1.0, -3.0], vec![3.0, 7.0]];
        let got = aggregate(AggregationRule::SqrtScaledMedian, &views(&vs, &[1; 3])).unwrap();
        let root3 = 3.0f32.sqrt();
        assert_eq!(got, vec![3.0 * root3, -root3]);
        // One update: the update itself (a solo node trains as plain PPO).
        assert_eq!(
            aggregate(AggregationRule::SqrtScaledMedian, &views(&vs[..1], &[1])).unwrap(),
            vs[0]
        );
        // Equal weights are the unweighted rule bit for bit.
        assert_eq!(
            aggregate(AggregationRule::SqrtScaledMedian, &weighted(&vs, &[64; 3])).unwrap(),
            got
        );
        // Weights 4, 1, 1: n_eff = 36 / 18 = 2; the weighted median is the heavy update's.
        let heavy = aggregate(
            AggregationRule::SqrtScaledMedian,
            &weighted(&vs, &[4, 1, 1]),
        );
        assert_eq!(heavy.unwrap(), vec![5.0 * 2.0f32.sqrt(), -2.0f32.sqrt()]);
    }

    #[test]
    fn pseudonyms_splitting_a_weight_raise_the_scale_only_to_the_update_count() {
        // Three honest updates of weight 10 near +1; an attacker with weight 10 (a quarter)
        // split over ten pseudonyms of weight 1 at -100.
        let mut vs = vec![vec![0.9], vec![1.0], vec![1.1]];
        let mut ws = vec![10u64; 3];
        vs.extend(std::iter::repeat_n(vec![-100.0], 10));
        ws.extend([1; 10]);
        let got = aggregate(AggregationRule::SqrtScaledMedian, &weighted(&vs, &ws)).unwrap();
        // W = 40, Q = 310: n_eff 5.16 of 13 updates. The median stays between honest
        // values (positions 19 and 20 of 40: 0.9 and 1.0).
        let scale = (1600.0f32 / 310.0).sqrt();
        assert_eq!(got, vec![(0.9f32 * 0.5 + 1.0 * 0.5) * scale]);
        assert!(scale < 13.0f32.sqrt());
        let honest = aggregate(
            AggregationRule::SqrtScaledMedian,
            &weighted(&vs[..3], &ws[..3]),
        );
        assert_eq!(honest.unwrap(), vec![1.0 * 3.0f32.sqrt()]);
    }

    #[test]
    fn trimmed_mean_drops_extremes() {
        let vs = vec![vec![-100.0], vec![1.0], vec![2.0], vec![3.0], vec![1000.0]];
        let got = aggregate(AggregationRule::TrimmedMean { k: 1 }, &views(&vs, &[1; 5])).unwrap();
        assert_eq!(got, vec![2.0]);
        let got = aggregate(AggregationRule::TrimmedMean { k: 0 }, &views(&vs, &[1; 5])).unwrap();
        assert_eq!(
            got,
            aggregate(AggregationRule::Mean, &views(&vs, &[1; 5])).unwrap()
        );
        // 2k >= n is rejected.
        let err = aggregate(
            AggregationRule::TrimmedMean { k: 2 },
            &views(&vs[..4], &[1; 4]),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            ChainError::TooFewForRule {
                got: 4,
                expected: 5,
                ..
            }
        ));
        assert_eq!(AggregationRule::TrimmedMean { k: 2 }.min_updates(), 5);
    }

    #[test]
    fn krum_picks_the_central_update() {
        let vs = vec![
            vec![0.0, 0.0],
            vec![0.1, 0.0],
            vec![0.0, 0.1],
            vec![0.1, 0.1],
            vec![50.0, -50.0],
        ];
        let got = aggregate(AggregationRule::Krum { f: 1 }, &views(&vs, &[1; 5])).unwrap();
        assert!(vs[..4].contains(&got), "picked the outlier: {got:?}");
        let err = aggregate(AggregationRule::Krum { f: 1 }, &views(&vs[..4], &[1; 4])).unwrap_err();
        assert!(matches!(
            err,
            ChainError::TooFewForRule {
                got: 4,
                expected: 5,
                ..
            }
        ));
    }

    /// Median and trimmed mean computed the slow obvious way (sort each column).
    fn naive(rule: AggregationRule, vs: &[Vec<f32>]) -> Vec<f32> {
        let n = vs.len();
        (0..vs[0].len())
            .map(|j| {
                let mut col: Vec<f32> = vs.iter().map(|v| v[j]).collect();
                col.sort_by(f32::total_cmp);
                match rule {
                    AggregationRule::Median if n % 2 == 1 => col[n / 2],
                    AggregationRule::Median => col[n / 2 - 1] * 0.5 + col[n / 2] * 0.5,
                    AggregationRule::TrimmedMean { k } => {
                        let k = k as usize;
                        let mut acc = 0.0f32;
                        for &x in &col[k..n - k] {
                            acc += x;
                        }
                        acc / (n - 2 * k) as f32
                    }
                    _ => unreachable!(),
                }
            })
            .collect()
    }

    #[test]
    fn sorting_network_and_fallback_match_a_plain_sort() {
        // n = 7 and 8 use the network, n = 40 the per-column sort; 1300 columns span
        // several chunks and a partial one. Values include both zeros and ties.
        for n in [7usize, 8, 40] {
            let vs: Vec<Vec<f32>> = (0..n)
                .map(|i| {
                    (0..1300)
                        .map(|j| match (i * 31 + j * 17) % 23 {
                            0 => 0.0,
                            1 => -0.0,
                            r => (r as f32 - 11.0) / 7.0 * (1.0 + i as f32),
                        })
                        .collect()
                })
                .collect();
            let views = views(&vs, &vec![1; n]);
            for rule in [
                AggregationRule::Median,
                AggregationRule::TrimmedMean { k: 2 },
            ] {
                let got = aggregate(rule, &views).unwrap();
                let want = naive(rule, &vs);
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{rule} with n = {n}");
            }
        }
        for x in [
            0.0f32,
            -0.0,
            1.5,
            -1.5,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            -1e-42,
        ] {
            assert_eq!(from_key(sort_key(x)).to_bits(), x.to_bits());
        }
        assert!(sort_key(-0.0) < sort_key(0.0) && sort_key(-2.0) < sort_key(-1.0));
    }

    #[test]
    fn shape_errors() {
        assert!(matches!(
            aggregate(AggregationRule::Mean, &[]),
            Err(ChainError::NoUpdates)
        ));
        let vs = vec![vec![1.0, 2.0], vec![1.0]];
        let err = aggregate(AggregationRule::Mean, &views(&vs, &[1, 1])).unwrap_err();
        assert!(matches!(
            err,
            ChainError::UpdateLength {
                index: 1,
                got: 1,
                expected: 2
            }
        ));
    }

    #[test]
    fn serde_forms() {
        let cases = [
            (r#"{"rule":"mean"}"#, AggregationRule::Mean),
            (r#"{"rule":"weighted_mean"}"#, AggregationRule::WeightedMean),
            (
                r#"{"rule":"sqrt_scaled_median"}"#,
                AggregationRule::SqrtScaledMedian,
            ),
            (
                r#"{"rule":"sqrt_scaled_mean"}"#,
                AggregationRule::SqrtScaledMean,
            ),
            (r#"{"rule":"median"}"#, AggregationRule::Median),
            (
                r#"{"rule":"trimmed_mean","k":1}"#,
                AggregationRule::TrimmedMean { k: 1 },
            ),
            (r#"{"rule":"krum","f":2}"#, AggregationRule::Krum { f: 2 }),
        ];
        for (json, rule) in cases {
            assert_eq!(serde_json::from_str::<AggregationRule>(json).unwrap(), rule);
            assert_eq!(serde_json::to_string(&rule).unwrap(), json);
        }
        assert!(serde_json::from_str::<AggregationRule>(r#"{"rule":"mode"}"#).is_err());
        assert!(serde_json::from_str::<AggregationRule>(r#"{"rule":"trimmed_mean"}"#).is_err());
    }
}
