//! Staleness weights: how much an update counts in aggregation when its base lies behind
//! the block's parent (genesis `limits.lag_weights`). A consensus rule.
//!
//! Sits between validation and aggregation. Rule 6b has already put every base in the
//! staleness window, so an update's lag, `block height - 1 - base height`, is `0` (based on
//! the parent) to `staleness_blocks`; `lag_weights[lag]` then multiplies the update's share
//! weight (`share::weight`) into the weight `aggregate` reads.
//!
//! Why: an update trained from an older model points where the model was, not where it
//! is. A pipelined worker sends most of its updates one block late, so asynchronous
//! federated learning (FedAsync: Xie et al. 2019; FedBuff: Nguyen et al. 2022) weighs an
//! update by a decreasing function of its staleness, `1 / sqrt(1 + lag)` in FedBuff. Here
//! the weights are small integers in genesis, so the rule stays exact integer arithmetic
//! before the aggregation's own (DESIGN.md §3.11); the work a block carries, which bounds
//! its step (§3.12), is the share weight alone: lateness changes what an update says
//! about the direction, not how much hashing stands behind it.

use crate::error::ChainError;
use crate::genesis::LimitsConfig;
use crate::hash::BlockHash;
use crate::update::UpdateMsg;

/// Largest entry of `limits.lag_weights`: enough for ratios like FedBuff's `1 / sqrt(2)`
/// (16 : 11) while every block's weight total stays far below the 2^24 that f32 holds
/// exactly (genesis checks the product of the caps).
pub const MAX_LAG_WEIGHT: u32 = 16;

/// The factor `m`'s weight is multiplied by in a block at `height`: 1 without
/// `limits.lag_weights`, else `lag_weights[height - 1 - base_height]`, where
/// `base_height` finds a known block's height (storage as a closure).
///
/// # Errors
/// `LagOutsideWindow` when the base is unknown or its lag has no entry (a block that passed
/// rule 6b never has one).
pub fn lag_factor(
    limits: &LimitsConfig,
    index: usize,
    m: &UpdateMsg,
    height: u64,
    base_height: impl Fn(&BlockHash) -> Option<u64>,
) -> Result<u64, ChainError> {
    let Some(weights) = &limits.lag_weights else {
        return Ok(1);
    };
    let outside = || ChainError::LagOutsideWindow {
        index,
        base: m.base(),
        staleness: limits.staleness_blocks,
    };
    let lag = base_height(&m.base())
        .and_then(|b| height.checked_sub(1)?.checked_sub(b))
        .ok_or_else(outside)?;
    usize::try_from(lag)
        .ok()
        .and_then(|lag| weights.get(lag))
        .map(|&w| u64::from(w))
        .ok_or_else(outside)
}
