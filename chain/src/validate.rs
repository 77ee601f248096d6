//! Every block validity rule in one place (DESIGN.md §3), as pure functions.
//!
//! Storage is reached through [`ChainView`] (the store/tree implements it; tests use a
//! `HashMap`), and the node passes the local clock in as `now_ms`: nothing here reads a
//! clock, a file or the network. Order (cheap and header-only first):
//!
//! 1. size: `HEADER_LEN + body_bytes <= max_block_bytes`, version;
//! 2. proof of work (`sha256d(header) <= target`), then the parent must be known, then
//!    `target == next_target(parent)` (ASERT from the genesis anchor);
//! 3. `median_time_past(parent and 10 ancestors) < timestamp <= now_ms + drift`;
//! 4. `height == parent.height + 1`; the body matches the header: `update_count`,
//!    `body_bytes` and `msgs_root` (a mismatch only condemns this copy: `Mutated`);
//! 5. `min_updates <= count <= max_updates`; no MsgId or pseudonym twice;
//! 6. per message ([`check_msg`] plus the base rule): chain id, the genesis codec, base is
//!    the parent or one of its `staleness_blocks` nearest ancestors, length, every value finite, L2 norm
//!    `<= max_update_norm`, `samples <= max_samples` (when set), stats in range, then the
//!    signature (`verify_strict`);
//!
//!    6b. no replay ([`BaseWindow`]): a message's MsgId, and its pseudonym (single use),
//!    must not appear in any block on the path from the message's base (exclusive) to
//!    the block's parent (inclusive). Older blocks cannot matter: an older base is stale.
//!
//!    6c. with genesis `max_norm_to_median = r`: every update's norm `<= r * median`, the
//!    weighted median of the block's update norms ([`weighted_norm_bound`], weights
//!    `share::weight`; checked after rule 6, so every norm is of a finite vector within
//!    the absolute bound);
//!
//!    6d. shares ([`crate::share::check_shares`], with the message's base header): none
//!    without genesis `limits.shares`; with it, 1 to `max_per_update` headers on the base
//!    or its parent (at that parent's height + 1), mined by the pseudonym, meeting that
//!    parent's share target, in ascending hash order, at least one of them on the
//!    block's parent or grandparent (what the update weighs in this block);
//! 7. `model_root == apply(parent_state, aggregate(updates)).model_root()`, through
//!    `state::apply_updates`, the same code the miner runs (with `max_step_norm` set, the
//!    block's step bounded there).
//!
//! Norm. `sqrt(sum x_i^2)` is computed in f64 (each f32 is exact in f64), summing element
//! `i` into accumulator `i mod 16` in index order, then adding the 16 accumulators left to
//! right, then one correctly rounded `sqrt`. Every step is an IEEE 754 basic operation in
//! a fixed order, so every machine gets the same bits and the same verdict; the lanes only
//! let the compiler vectorise.

use std::collections::{HashMap, HashSet};

use swarm_consensus::{CompactTarget, MEDIAN_TIME_SPAN, Target};

use crate::block::{Block, Checked, Unchecked, body_encoded_len};
use crate::error::ChainError;
use crate::genesis::Genesis;
use crate::hash::{BlockHash, MsgId};
use crate::header::{HEADER_LEN, HEADER_VERSION, SealedHeader};
use crate::merkle::msgs_root;
use crate::share::{check_shares, weight};
use crate::state::ModelState;
use crate::state::apply_updates;
use crate::update::{Pseudonym, UpdateMsg};

/// What validation needs to know about already accepted blocks.
pub trait ChainView {
    /// The header of a known, valid block (on any branch), or `None` if unknown.
    fn header(&self, hash: &BlockHash) -> Option<SealedHeader>;

    /// The model state after a known block. `Ok(None)` when the block is unknown or its
    /// state is not kept; `Err` for a store failure.
    fn state(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError>;

    /// The `(MsgId, pseudonym)` of every message in a known block's body, in block order
    /// (rule 6b). `Ok(None)` when the body is not kept; `Err` for a store failure.
    fn body_keys(&self, hash: &BlockHash) -> Result<Option<Vec<(MsgId, Pseudonym)>>, ChainError>;
}

/// A block that passed every rule, with the state it implies.
#[derive(Debug, Clone)]
pub struct Validated {
    /// The checked block (what the store accepts).
    pub block: Block<Checked>,
    /// The model state after it.
    pub state: ModelState,
}

/// A block that failed a rule, handed back with the reason (so a `Transient` one can wait
/// in the orphan pool).
#[derive(Debug)]
pub struct Rejected {
    /// The failed rule.
    pub error: ChainError,
    /// The block, unchanged.
    pub block: Block<Unchecked>,
}

impl From<Box<Rejected>> for ChainError {
    fn from(r: Box<Rejected>) -> Self {
        r.error
    }
}

/// Validates `block` against its parent in `view`, the genesis rules and the local clock.
///
/// # Errors
/// The first rule broken, with the block handed back; see the module docs for the order
/// and `ChainError::disposition` for what each error means for the block's hash.
pub fn validate_block<V: ChainView + ?Sized>(
    genesis: &Genesis,
    view: &V,
    block: Block<Unchecked>,
    now_ms: u64,
) -> Result<Validated, Box<Rejected>> {
    match check_block(genesis, view, &block, now_ms) {
        Ok(state) => Ok(Validated {
            block: block.assume_checked(),
            state,
        }),
        Err(error) => Err(Box::new(Rejected { error, block })),
    }
}

/// Rules 1-7 on a borrowed block; returns the state after it.
///
/// # Errors
/// As [`validate_block`].
pub fn check_block<V: ChainView + ?Sized>(
    genesis: &Genesis,
    view: &V,
    block: &Block<Unchecked>,
    now_ms: u64,
) -> Result<ModelState, ChainError> {
    let parent = check_header(genesis, view, block.header(), now_ms)?;
    check_body_matches_header(block)?;
    check_body(genesis, view, &parent, block.msgs())?;
    let parent_state = view
        .state(&parent.hash())?
        .ok_or(ChainError::MissingState {
            block: parent.hash(),
        })?;
    let state = apply_updates(
        genesis,
        block.header().height,
        &parent_state,
        block.msgs(),
        |h| view.header(h).map(|h| h.height),
    )?;
    let got = state.model_root();
    if got != block.header().model_root {
        return Err(ChainError::ModelRootMismatch {
            got,
            expected: block.header().model_root,
        });
    }
    Ok(state)
}

/// Header rules 1-4 (size, version, proof of work, parent, target, time, height); returns
/// the parent's header. Usable alone, before a body is fetched.
///
/// # Errors
/// `HeaderVersion`, `BlockTooLarge`, `Consensus` (invalid compact target),
/// `BadProofOfWork`, `UnknownParent`, `WrongTarget`, `TimestampTooOld`,
/// `TimestampTooFarAhead`, `WrongHeight`.
pub fn check_header<V: ChainView + ?Sized>(
    genesis: &Genesis,
    view: &V,
    header: &SealedHeader,
    now_ms: u64,
) -> Result<SealedHeader, ChainError> {
    check_header_alone(genesis, header)?;
    let parent = view
        .header(&header.parent)
        .ok_or(ChainError::UnknownParent {
            parent: header.parent,
        })?;
    let expected = next_target_for(genesis, &parent);
    if header.target != expected {
        return Err(ChainError::WrongTarget {
            got: header.target,
            expected,
        });
    }
    let median = median_time_past(view, &parent);
    if header.timestamp_ms <= median {
        return Err(ChainError::TimestampTooOld {
            got: header.timestamp_ms,
            median,
        });
    }
    let latest = now_ms.saturating_add(genesis.config().difficulty.max_future_drift_ms);
    if header.timestamp_ms > latest {
        return Err(ChainError::TimestampTooFarAhead {
            got: header.timestamp_ms,
            max: latest,
        });
    }
    let expected_height = parent.height.saturating_add(1);
    if header.height != expected_height {
        return Err(ChainError::WrongHeight {
            got: header.height,
            expected: expected_height,
        });
    }
    Ok(parent)
}

/// The header rules that need no parent: version, size bound, a valid compact target and
/// proof of work. Cheap; the node runs them before holding a block as an orphan, so
/// unmined junk cannot fill the orphan pool.
///
/// # Errors
/// `HeaderVersion`, `BlockTooLarge`, `Consensus` (invalid compact target), `BadProofOfWork`.
pub fn check_header_alone(genesis: &Genesis, header: &SealedHeader) -> Result<(), ChainError> {
    if header.version != HEADER_VERSION {
        return Err(ChainError::HeaderVersion {
            got: header.version,
            expected: HEADER_VERSION,
        });
    }
    let size = u64::from(header.body_bytes).saturating_add(HEADER_LEN as u64);
    let max = u64::from(genesis.limits().max_block_bytes);
    if size > max {
        return Err(ChainError::BlockTooLarge { got: size, max });
    }
    let target = Target::from_compact(header.target)?;
    if !target.is_met_by(header.hash().as_bytes()) {
        return Err(ChainError::BadProofOfWork {
            hash: header.hash(),
            target: header.target,
        });
    }
    Ok(())
}

/// What a header claims that can be checked before its parent or body is at hand:
/// [`check_header_alone`], and a target no easier than the genesis floor (a valid block's
/// target is the difficulty rule's output, never above `pow_limit`). Cheap, so a node runs
/// it before it fetches anything for a relayed block or holds one as an orphan: a header
/// that passes cost its maker real work at no less than the floor's difficulty.
///
/// # Errors
/// As [`check_header_alone`], and `WrongTarget` (expected: the floor) for an easier target.
pub fn check_header_claims(genesis: &Genesis, header: &SealedHeader) -> Result<(), ChainError> {
    let floor = genesis.config().difficulty.asert.pow_limit_target();
    let target = Target::from_compact(header.target)?;
    if target > floor {
        return Err(ChainError::WrongTarget {
            got: header.target,
            expected: genesis.config().difficulty.asert.pow_limit(),
        });
    }
    check_header_alone(genesis, header)
}

/// Rule 4's body half: the body is the one the header commits to (count, encoded length,
/// Merkle root). A failure means this copy was altered, not that the header is bad.
///
/// # Errors
/// `UpdateCountMismatch`, `BodyBytesMismatch`, `MsgsRootMismatch` (all `Mutated`).
pub fn check_body_matches_header<S>(block: &Block<S>) -> Result<(), ChainError> {
    let h = block.header();
    let count = block.msgs().len() as u64;
    if count != u64::from(h.update_count) {
        return Err(ChainError::UpdateCountMismatch {
            got: count,
            expected: h.update_count,
        });
    }
    let len = body_encoded_len(block.msgs()) as u64;
    if len != u64::from(h.body_bytes) {
        return Err(ChainError::BodyBytesMismatch {
            got: len,
            expected: h.body_bytes,
        });
    }
    let root = msgs_root(&block.msg_ids());
    if root != h.msgs_root {
        return Err(ChainError::MsgsRootMismatch {
            got: root,
            expected: h.msgs_root,
        });
    }
    Ok(())
}

/// Rules 5, 6 and 6b on a body whose parent is `parent`.
///
/// # Errors
/// `TooFewUpdates`, `TooManyUpdates`, `DuplicateMsg`, `DuplicatePseudonym`, any error of
/// [`BaseWindow::new`] and [`BaseWindow::check`], or any error of [`check_msg`].
pub fn check_body<V: ChainView + ?Sized>(
    genesis: &Genesis,
    view: &V,
    parent: &SealedHeader,
    msgs: &[UpdateMsg],
) -> Result<(), ChainError> {
    let limits = genesis.limits();
    let count = msgs.len() as u64;
    if count < u64::from(limits.min_updates) {
        return Err(ChainError::TooFewUpdates {
            got: count,
            min: limits.min_updates,
        });
    }
    if count > u64::from(limits.max_updates) {
        return Err(ChainError::TooManyUpdates {
            got: count,
            max: limits.max_updates,
        });
    }
    let mut ids = HashSet::with_capacity(msgs.len());
    let mut pseudonyms = HashSet::with_capacity(msgs.len());
    for m in msgs {
        if !ids.insert(m.id()) {
            return Err(ChainError::DuplicateMsg { id: m.id() });
        }
        if !pseudonyms.insert(*m.pseudonym()) {
            return Err(ChainError::DuplicatePseudonym {
                pseudonym: hex::encode(m.pseudonym()),
            });
        }
    }
    let window = BaseWindow::new(view, parent, limits.staleness_blocks)?;
    let height = parent.height.saturating_add(1);
    for (index, m) in msgs.iter().enumerate() {
        let base = window.check(m, index)?;
        check_msg(genesis, m, index)?;
        check_shares(genesis, base, |h| window.header(h), m, index, height)?;
    }
    if let Some(ratio) = limits.max_norm_to_median {
        let norms: Vec<(f64, u64)> = msgs
            .iter()
            .map(|m| (l2_norm(m.update()), weight(genesis, m, height)))
            .collect();
        let max = weighted_norm_bound(&norms, ratio);
        if let Some((index, &(got, _))) = norms.iter().enumerate().find(|&(_, &(n, _))| n > max) {
            return Err(ChainError::NormOutlier { index, got, max });
        }
    }
    Ok(())
}

/// Rule 6c's bound with every weight 1: `ratio * median(norms)`.
#[must_use]
pub fn relative_norm_bound(norms: &[f64], ratio: f64) -> f64 {
    let weighted: Vec<(f64, u64)> = norms.iter().map(|&n| (n, 1)).collect();
    weighted_norm_bound(&weighted, ratio)
}

/// Rule 6c's bound: `ratio * median`, the median of the multiset in which each norm
/// appears as many times as its weight (`total` values): after sorting by
/// `f64::total_cmp`, the values at 0-based positions `(total - 1) / 2` and `total / 2`,
/// and their mean `a * 0.5 + b * 0.5` when those differ: the same bits on every
/// machine. `0.0` for no norms or zero total weight.
#[must_use]
pub fn weighted_norm_bound(norms: &[(f64, u64)], ratio: f64) -> f64 {
    let mut sorted = norms.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total = sorted.iter().fold(0u64, |t, &(_, w)| t.saturating_add(w));
    if total == 0 {
        return 0.0;
    }
    let (lo, hi) = (total.saturating_sub(1) / 2, total / 2);
    let at = |position: u64| {
        let mut seen = 0u64;
        for &(n, w) in &sorted {
            seen = seen.saturating_add(w);
            if position < seen {
                return n;
            }
        }
        0.0
    };
    let median = if lo == hi {
        at(lo)
    } else {
        at(lo) * 0.5 + at(hi) * 0.5
    };
    ratio * median
}

/// Rules 6 (base) and 6b (no replay) for the messages of a child of one parent: the
/// allowed bases and the messages already on the chain since each of them. Built once
/// per block (validation) or per template (miner), so both apply the same rule.
#[derive(Debug)]
pub struct BaseWindow {
    parent: BlockHash,
    staleness: u32,
    /// Allowed base -> its distance from the parent (0 = the parent) and its header.
    bases: HashMap<BlockHash, (usize, SealedHeader)>,
    /// MsgId -> (distance, hash) of the nearest block in the window that holds it.
    ids: HashMap<MsgId, (usize, BlockHash)>,
    /// Pseudonym -> (distance, hash) of the nearest block in the window that uses it.
    pseudonyms: HashMap<Pseudonym, (usize, BlockHash)>,
    /// The oldest base's parent, when there is one: a share may sit on it (rule 6d).
    beyond: Option<SealedHeader>,
}

impl BaseWindow {
    /// Reads the parent and its `staleness` nearest ancestors and the bodies of all but
    /// the oldest of them (no message can be based before the oldest, so its body and
    /// anything older never matter).
    ///
    /// # Errors
    /// `MissingBody` if a body in the window is not kept, or a store error.
    pub fn new<V: ChainView + ?Sized>(
        view: &V,
        parent: &SealedHeader,
        staleness: u32,
    ) -> Result<Self, ChainError> {
        let chain = base_chain(view, parent, staleness);
        let bases = chain
            .iter()
            .enumerate()
            .map(|(d, h)| (h.hash(), (d, *h)))
            .collect();
        let mut ids = HashMap::new();
        let mut pseudonyms = HashMap::new();
        let with_body = chain.len().saturating_sub(1);
        // Nearest first, so `or_insert` keeps the smallest distance of each key.
        for (d, h) in chain.iter().enumerate().take(with_body) {
            let block = h.hash();
            let keys = view
                .body_keys(&block)?
                .ok_or(ChainError::MissingBody { block })?;
            for (id, pseudonym) in keys {
                ids.entry(id).or_insert((d, block));
                pseudonyms.entry(pseudonym).or_insert((d, block));
            }
        }
        let beyond = chain
            .last()
            .filter(|h| h.height > 0)
            .and_then(|h| view.header(&h.parent));
        Ok(Self {
            parent: parent.hash(),
            staleness,
            bases,
            ids,
            pseudonyms,
            beyond,
        })
    }

    /// The header of an allowed base, or of the oldest base's parent.
    #[must_use]
    pub fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        self.bases
            .get(hash)
            .map(|(_, h)| *h)
            .or_else(|| self.beyond.filter(|b| b.hash() == *hash))
    }

    /// Rule 6 then 6b for `m`; `index` only labels errors. A key is a replay when the
    /// block holding it is nearer the parent than `m`'s base, i.e. strictly after it.
    /// Returns the base's header (rule 6d checks shares against it).
    ///
    /// # Errors
    /// `StaleBase`, `MsgAlreadyInChain`, `PseudonymAlreadyInChain`.
    pub fn check(&self, m: &UpdateMsg, index: usize) -> Result<&SealedHeader, ChainError> {
        let Some((base, header)) = self.bases.get(&m.base()) else {
            return Err(ChainError::StaleBase {
                index,
                got: m.base(),
                parent: self.parent,
                staleness: self.staleness,
            });
        };
        if let Some(&(at, block)) = self.ids.get(&m.id())
            && at < *base
        {
            return Err(ChainError::MsgAlreadyInChain {
                index,
                id: m.id(),
                block,
            });
        }
        if let Some(&(at, block)) = self.pseudonyms.get(m.pseudonym())
            && at < *base
        {
            return Err(ChainError::PseudonymAlreadyInChain {
                index,
                pseudonym: hex::encode(m.pseudonym()),
                block,
            });
        }
        Ok(header)
    }
}

/// The per-message rules that need no chain context (the mempool runs them on gossip):
/// chain id, vector length, finite values, norm bound, stats ranges, signature. `index`
/// only labels errors.
///
/// # Errors
/// `WrongChainId`, `UpdateLength`, `NonFiniteUpdate`, `NormTooLarge`, `BadStats`,
/// `NonCanonicalPseudonym`, `BadSignature`.
pub fn check_msg(genesis: &Genesis, m: &UpdateMsg, index: usize) -> Result<(), ChainError> {
    if m.chain_id() != genesis.chain_id() {
        return Err(ChainError::WrongChainId {
            index,
            got: m.chain_id(),
            expected: genesis.chain_id(),
        });
    }
    if m.codec() != genesis.config().codec {
        return Err(ChainError::WrongCodec {
            index,
            got: m.codec().to_string(),
            expected: genesis.config().codec.to_string(),
        });
    }
    let expected = usize::try_from(genesis.config().model.param_count).unwrap_or(usize::MAX);
    if m.update().len() != expected {
        return Err(ChainError::UpdateLength {
            index,
            got: m.update().len(),
            expected,
        });
    }
    let norm = l2_norm(m.update());
    if !norm.is_finite() {
        let (position, value) = m
            .update()
            .iter()
            .enumerate()
            .find(|(_, x)| !x.is_finite())
            .map_or((0, f32::NAN), |(i, x)| (i, *x));
        return Err(ChainError::NonFiniteUpdate {
            index,
            position,
            value,
        });
    }
    let max = genesis.limits().max_update_norm;
    if norm > max {
        return Err(ChainError::NormTooLarge {
            index,
            got: norm,
            max,
        });
    }
    if let Some(max) = genesis.limits().max_samples
        && m.samples() > max
    {
        return Err(ChainError::TooManySamples {
            index,
            got: m.samples(),
            max,
        });
    }
    let stats = m.stats();
    if !stats.mean_return.is_finite() {
        return Err(ChainError::BadStats {
            index,
            field: "mean_return",
            got: stats.mean_return,
            expected: "finite",
        });
    }
    if !(0.0..=1.0).contains(&stats.success_rate) {
        return Err(ChainError::BadStats {
            index,
            field: "success_rate",
            got: stats.success_rate,
            expected: "in [0, 1]",
        });
    }
    m.verify_signature()
}

/// Accumulators of the norm: enough independent lanes for SSE2 to keep its adders busy.
const LANES: usize = 16;

/// L2 norm in f64 with a fixed summation order (see the module docs).
#[must_use]
#[allow(clippy::arithmetic_side_effects)] // f64 only: no overflow panics
pub fn l2_norm(v: &[f32]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (chunks, rest) = v.as_chunks::<LANES>();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            let x = f64::from(x);
            *a += x * x;
        }
    }
    for (a, &x) in acc.iter_mut().zip(rest) {
        let x = f64::from(x);
        *a += x * x;
    }
    acc.iter().fold(0.0, |s, &a| s + a).sqrt()
}

/// The hashes an update in a child of `parent` may be based on: the parent and its
/// `staleness` nearest ancestors.
pub fn allowed_bases<V: ChainView + ?Sized>(
    view: &V,
    parent: &SealedHeader,
    staleness: u32,
) -> HashSet<BlockHash> {
    base_chain(view, parent, staleness)
        .iter()
        .map(SealedHeader::hash)
        .collect()
}

/// The headers rule 6d may read for a child of `parent`: every allowed base and the
/// oldest one's parent (what a node's mempool checks shares against before a block).
pub fn share_window<V: ChainView + ?Sized>(
    view: &V,
    parent: &SealedHeader,
    staleness: u32,
) -> HashMap<BlockHash, SealedHeader> {
    base_chain(view, parent, staleness.saturating_add(1))
        .into_iter()
        .map(|h| (h.hash(), h))
        .collect()
}

/// `parent` and its up to `staleness` nearest ancestors, parent first: the allowed bases
/// in order of distance.
fn base_chain<V: ChainView + ?Sized>(
    view: &V,
    parent: &SealedHeader,
    staleness: u32,
) -> Vec<SealedHeader> {
    let mut out = vec![*parent];
    let mut cur = *parent;
    for _ in 0..staleness {
        if cur.height == 0 {
            break;
        }
        let Some(p) = view.header(&cur.parent) else {
            break;
        };
        out.push(p);
        cur = p;
    }
    out
}

/// Median of the timestamps of `parent` and its up to 10 nearest ancestors.
pub fn median_time_past<V: ChainView + ?Sized>(view: &V, parent: &SealedHeader) -> u64 {
    let mut ts = Vec::with_capacity(MEDIAN_TIME_SPAN);
    ts.push(parent.timestamp_ms);
    let mut cur = *parent;
    while ts.len() < MEDIAN_TIME_SPAN && cur.height > 0 {
        let Some(p) = view.header(&cur.parent) else {
            break;
        };
        ts.push(p.timestamp_ms);
        cur = p;
    }
    ts.reverse();
    swarm_consensus::median_time_past(&ts).unwrap_or(parent.timestamp_ms)
}

/// The target a child of `parent` must carry.
#[must_use]
pub fn next_target_for(genesis: &Genesis, parent: &SealedHeader) -> CompactTarget {
    swarm_consensus::next_target(
        &genesis.config().difficulty.asert,
        genesis.anchor(),
        parent.height,
        parent.timestamp_ms,
    )
}

#[cfg(test)]
#[allow(clippy::arithmetic_side_effects)]
mod tests {
    use super::*;

    #[test]
    fn norm_is_exact_where_it_can_be_and_close_to_sequential() {
        assert_eq!(l2_norm(&[3.0, 4.0]), 5.0);
        assert_eq!(l2_norm(&[]), 0.0);
        let v: Vec<f32> = (0..1001)
            .map(|i| ((i * 7 % 13) as f32 - 6.0) * 0.37)
            .collect();
        let seq = v
            .iter()
            .map(|&x| f64::from(x) * f64::from(x))
            .sum::<f64>()
            .sqrt();
        assert!((l2_norm(&v) - seq).abs() <= 1e-12 * seq);
        // Squares of large finite f32 do not overflow in f64.
        assert!(l2_norm(&[f32::MAX, f32::MAX]).is_finite());
        assert!(l2_norm(&[1.0, f32::NAN]).is_nan());
    }
}
