//! The block template: the one pure function the miner uses to build a block.
//!
//! [`build_template`] picks the candidates that pass every per-message rule (the same
//! `validate::check_msg` and `validate::BaseWindow` base and no-replay checks that
//! validation applies) in the caller's priority order (the first message per MsgId and per
//! pseudonym kept, up to `max_updates` and the block size limit), puts the chosen ones in
//! ascending MsgId order (the block order), computes the state they imply
//! with [`crate::state::apply_updates`] (the state transition validation rule 7 replays,
//! so the two cannot drift), and returns a header (nonce 0) with the target the difficulty
//! rule demands and a timestamp the time rule accepts.

use std::collections::HashSet;

use crate::aggregate::AggregationRule;
use crate::block::body_encoded_len;
use crate::encode::Encode;
use crate::error::ChainError;
use crate::genesis::Genesis;
use crate::header::{HEADER_LEN, HEADER_VERSION, Header, SealedHeader};
use crate::merkle::msgs_root;
use crate::share::{check_shares, weight};
use crate::state::{ModelState, apply_updates};
use crate::update::UpdateMsg;
use crate::validate::{
    BaseWindow, ChainView, check_msg, l2_norm, median_time_past, next_target_for,
    weighted_norm_bound,
};

/// What the miner hashes: the header (nonce 0), the body, and the state it implies.
#[derive(Debug, Clone)]
pub struct Template {
    /// The header to search nonces for.
    pub header: Header,
    /// The chosen messages, in block order.
    pub msgs: Vec<UpdateMsg>,
    /// The model state after the block.
    pub state: ModelState,
}

/// Builds the next block on `parent` (whose state is `parent_state`) from `candidates`.
///
/// `now_ms` is the miner's clock; the header gets `max(now_ms, median_time_past + 1)`, the
/// earliest timestamp the time rule accepts if the clock lags. Candidates that fail any
/// per-message rule (wrong chain, stale base, already on the chain since its base, bad
/// signature, ...) are skipped, not errors.
///
/// # Errors
/// `TooFewUpdates` when fewer than `min_updates` valid
/// candidates remain, a state error from applying them, or a `BaseWindow::new` error
/// (a body in the window not stored, a store failure).
pub fn build_template<V: ChainView + ?Sized>(
    genesis: &Genesis,
    view: &V,
    parent: &SealedHeader,
    parent_state: &ModelState,
    candidates: impl IntoIterator<Item = UpdateMsg>,
    now_ms: u64,
) -> Result<Template, ChainError> {
    let limits = genesis.limits();
    let window = BaseWindow::new(view, parent, limits.staleness_blocks)?;
    let height = parent.height.saturating_add(1);
    // Selection follows the caller's order (the node's mempool puts its own worker first,
    // then relaying peers in turn), never the MsgId: an id is free to grind, so choosing by
    // it would let an attacker with many candidates take every slot.
    let mut ids = HashSet::new();
    let mut pool: Vec<UpdateMsg> = candidates
        .into_iter()
        .filter(|m| ids.insert(m.id()))
        .collect();

    // Rules 6, 6b (window) and 6d (shares, against the base) and the stateless ones.
    let valid = |m: &UpdateMsg| {
        window.check(m, 0).is_ok_and(|base| {
            check_msg(genesis, m, 0).is_ok()
                && check_shares(genesis, base, |h| window.header(h), m, 0, height).is_ok()
        })
    };
    // With rule 6c every candidate is checked up front (below); the loop then only cuts.
    let prechecked = limits.max_norm_to_median.is_some();
    if let Some(ratio) = limits.max_norm_to_median {
        // Rule 6c over every valid candidate first: the outliers cut by max_updates from
        // one block stay candidates for the next, and must not crowd honest updates out
        // of it until they are the median.
        let mut seen = HashSet::new();
        pool.retain(|m| valid(m) && seen.insert(*m.pseudonym()));
        drop_norm_outliers(genesis, height, &mut pool, ratio);
    }
    let max_updates = usize::try_from(limits.max_updates).unwrap_or(usize::MAX);
    let max_body = usize::try_from(limits.max_block_bytes)
        .unwrap_or(usize::MAX)
        .saturating_sub(HEADER_LEN);
    // weighted_mean divides by the exact u64 sum of the samples: a candidate that would
    // overflow it, or that carries no weight, is left out, so no message (a peer may send
    // samples = u64::MAX) can make the miner's own block invalid and stop it mining.
    let weighted = matches!(genesis.config().aggregation, AggregationRule::WeightedMean);
    let mut samples = 0u64;
    let mut seen = HashSet::new();
    let mut body_len = body_encoded_len(&[]);
    let mut msgs = Vec::new();
    for m in pool {
        if msgs.len() >= max_updates {
            break;
        }
        let next_len = body_len.saturating_add(m.encoded_len());
        let next_samples = samples.checked_add(m.samples());
        if weighted && (m.samples() == 0 || next_samples.is_none()) {
            continue;
        }
        if next_len > max_body || (!prechecked && (seen.contains(m.pseudonym()) || !valid(&m))) {
            continue;
        }
        seen.insert(*m.pseudonym());
        body_len = next_len;
        samples = next_samples.unwrap_or(samples);
        msgs.push(m);
    }
    if let Some(ratio) = limits.max_norm_to_median {
        drop_norm_outliers(genesis, height, &mut msgs, ratio);
        body_len = body_encoded_len(&msgs);
    }
    msgs.sort_by_key(UpdateMsg::id);
    let count = u32::try_from(msgs.len()).unwrap_or(u32::MAX);
    if count < limits.min_updates {
        return Err(ChainError::TooFewUpdates {
            got: u64::from(count),
            min: limits.min_updates,
        });
    }

    let state = apply_updates(genesis, height, parent_state, &msgs, |h| {
        view.header(h).map(|h| h.height)
    })?;
    let mtp = median_time_past(view, parent);
    let ids: Vec<_> = msgs.iter().map(UpdateMsg::id).collect();
    let header = Header {
        version: HEADER_VERSION,
        height,
        parent: parent.hash(),
        timestamp_ms: now_ms.max(mtp.saturating_add(1)),
        target: next_target_for(genesis, parent),
        msgs_root: msgs_root(&ids),
        model_root: state.model_root(),
        update_count: count,
        body_bytes: u32::try_from(body_len).unwrap_or(u32::MAX),
        miner: [0; 32],
        nonce: 0,
    };
    Ok(Template {
        header,
        msgs,
        state,
    })
}

/// Rule 6c for a template: drops the updates longer than `ratio` times the median norm
/// until none is (dropping the longest lowers the median, which may condemn another).
fn drop_norm_outliers(genesis: &Genesis, height: u64, msgs: &mut Vec<UpdateMsg>, ratio: f64) {
    let mut norms: Vec<(f64, u64)> = msgs
        .iter()
        .map(|m| (l2_norm(m.update()), weight(genesis, m, height)))
        .collect();
    loop {
        let max = weighted_norm_bound(&norms, ratio);
        if norms.iter().all(|&(n, _)| n <= max) {
            return;
        }
        let mut keep = norms.iter().map(|&(n, _)| n <= max);
        msgs.retain(|_| keep.next().unwrap_or(false));
        norms.retain(|&(n, _)| n <= max);
    }
}
