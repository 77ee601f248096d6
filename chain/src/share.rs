//! Proof-of-work shares: what an update's aggregation weight is made of.
//!
//! Pseudonyms are free, so a weight per signed update would let whoever signs the most
//! updates steer the model. With genesis `limits.shares` set, an update's weight is
//! instead the number of shares it carries: headers that would be children of the
//! update's base or of the base's parent, whose `miner` is the update's pseudonym, and
//! whose hash meets the *share target* of that parent: the target a child of it must
//! meet, made `2^ratio_log2` times easier. A node's block search finds them on the way
//! (every hash it tries is checked against both targets), so an attacker's weight in a
//! block tracks its hashing, the same honest-majority assumption that the blocks already
//! rest on, however many pseudonyms it signs with. A share cannot be made before the
//! base's parent exists (it names it), cannot serve another update (it names the
//! pseudonym, which is single-use), and cannot count twice (shares are listed in strictly
//! ascending hash order).
//!
//! Why the base's parent too: a worker publishes its update for base `B` soon after `B`
//! arrives, so the shares it found on `B` itself cover a fraction of a block interval;
//! the shares it found while `B`'s parent was the tip cover a whole one. An update may
//! carry both, so every honest update is weighed by about one interval of its node's
//! hashing, whenever in the interval it is sent.
//!
//! In a block, an update weighs only its shares on the block's parent or grandparent
//! ([`weight`]): an update stays includable for the whole staleness window, and counting
//! every share on its base would let a withholding attacker weigh several intervals of
//! its hashing in one block.
//!
//! Where it sits: genesis holds the [`ShareRule`]; `validate` runs [`check_shares`] on
//! every message of a block with the message's base header (rule 6d); aggregation reads
//! [`weight`]; the node's hash thread collects shares with
//! `swarm_consensus::pow::search_with_shares` and [`share_target`].

use std::ops::Range;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};
use swarm_consensus::Target;
use swarm_consensus::pow::search_with_shares;

use crate::error::ChainError;
use crate::genesis::Genesis;
use crate::hash::{BlockHash, ModelRoot, MsgsRoot};
use crate::header::{HEADER_VERSION, Header, SealedHeader};
use crate::update::{Pseudonym, UpdateMsg};
use crate::validate::next_target_for;

/// Most shares one update may ever carry, whatever genesis says (bounds message size and
/// the hashing a validator does per update).
pub const MAX_SHARES_CAP: u32 = 1024;

/// Genesis `limits.shares`: updates are weighted by proof-of-work shares.
///
/// JSON: `{"ratio_log2": 6, "max_per_update": 64}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShareRule {
    /// The share target is the block target shifted left by this many bits (saturating
    /// at 2^256 - 1): the swarm finds about `2^ratio_log2` shares per block interval.
    /// 1 to 32.
    pub ratio_log2: u32,
    /// Most shares one update may carry (its weight cap); 1 to [`MAX_SHARES_CAP`].
    pub max_per_update: u32,
    /// The block weight at which a block takes its whole `limits.max_step_norm` step: a
    /// block whose updates weigh `W < step_weight` in it may move the model at most
    /// `max_step_norm * W / step_weight` ([`step_bound`]). Absent: every block's bound
    /// is `max_step_norm`. Needs `limits.max_step_norm`; 1 to 2^32 - 1.
    ///
    /// Why: a miner chooses its block's updates, so a minority miner can fill its own
    /// blocks with its own updates and the weighted rules then weigh only its work. With
    /// the step scaled by the work in the block, a block moves the model only as far as
    /// the hashing its updates carry: the swarm finds about `2^ratio_log2` shares an
    /// interval and a block counts two intervals of anyone's shares, so with
    /// `step_weight = 2^ratio_log2` a miner with a fraction `f` of the hashing moves the
    /// model at most `2 f max_step_norm` with a block of its own updates, while a block of
    /// the whole swarm's updates takes (nearly) its full step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_weight: Option<u32>,
}

/// The most a block whose updates weigh `block_weight` in it may move the model:
/// `max_step_norm`, scaled by `block_weight / step_weight` (f64, one division and one
/// multiplication, both exact-rounded IEEE operations) when the share rule sets a
/// `step_weight` above the block's weight.
#[must_use]
#[allow(clippy::arithmetic_side_effects, clippy::cast_precision_loss)] // f64 only; u64 sums << 2^53
pub fn step_bound(max_step_norm: f64, rule: Option<&ShareRule>, block_weight: u64) -> f64 {
    match rule.and_then(|r| r.step_weight) {
        Some(full) if block_weight < u64::from(full) => {
            max_step_norm * (block_weight as f64 / f64::from(full))
        }
        _ => max_step_norm,
    }
}

/// The target a share on `parent` must meet: the target of a child of `parent`, made
/// `2^ratio_log2` times easier (saturating at the largest 256-bit value).
#[must_use]
pub fn share_target(genesis: &Genesis, rule: &ShareRule, parent: &SealedHeader) -> Target {
    let block = next_target_for(genesis, parent);
    // A target the difficulty rule computed always decodes; the floor is the fallback.
    let block = Target::from_compact(block)
        .unwrap_or_else(|_| genesis.config().difficulty.asert.pow_limit_target());
    block.easier_by_log2(rule.ratio_log2)
}

/// A header on `base` for `miner` that can only ever be a share: no body, and its block
/// target field is ignored by whoever hashes it against [`Target::MIN`]. What a miner
/// hashes while it has no block to build, so its worker's next update still gains weight.
#[must_use]
pub fn share_only_header(base: &SealedHeader, miner: Pseudonym, timestamp_ms: u64) -> Header {
    Header {
        version: HEADER_VERSION,
        height: base.height.saturating_add(1),
        parent: base.hash(),
        timestamp_ms,
        target: base.target,
        msgs_root: MsgsRoot::from_bytes([0; 32]),
        model_root: ModelRoot::from_bytes([0; 32]),
        update_count: 0,
        body_bytes: 0,
        miner,
        nonce: 0,
    }
}

/// Hashes the `nonces` of [`share_only_header`] on `base` for `miner` and returns the
/// shares found, at most `max` (the first found), in the strictly ascending hash order
/// rule 6d wants. Without a share rule there are none.
#[must_use]
pub fn mine(
    genesis: &Genesis,
    base: &SealedHeader,
    miner: Pseudonym,
    nonces: Range<u64>,
    max: usize,
) -> Vec<SealedHeader> {
    let Some(rule) = genesis.limits().shares else {
        return Vec::new();
    };
    let header = share_only_header(base, miner, base.timestamp_ms.saturating_add(1));
    let target = share_target(genesis, &rule, base);
    let cancel = AtomicBool::new(false);
    let mut found = Vec::new();
    let _ = search_with_shares(
        &header.to_bytes(),
        nonces,
        &Target::MIN,
        &target,
        &cancel,
        &mut |nonce, hash| {
            if found.len() < max {
                found.push((hash, nonce));
            }
            if found.len() >= max {
                cancel.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        },
    );
    found.sort_unstable();
    found
        .into_iter()
        .map(|(_, nonce)| Header { nonce, ..header }.seal())
        .collect()
}

/// An update's aggregation weight in a block at `height`: when genesis weighs by shares,
/// how many of its shares sit on the block's parent or grandparent (share height
/// `>= height - 1`; rule 6d ties a share's height to its parent's); otherwise 1 (every
/// update counts the same).
///
/// Why a window relative to the block and not to the update's base: an update stays
/// includable while its base is within the staleness window, so counting every share on
/// its base would let an attacker that withholds updates pour the hashing of
/// `staleness + 2` block intervals into one block. Counted from the block, any block
/// weighs at most two intervals of anyone's hashing; an honest update, sent about one
/// interval after its previous one, loses only the shares of a late arrival.
#[must_use]
pub fn weight(genesis: &Genesis, m: &UpdateMsg, height: u64) -> u64 {
    if genesis.limits().shares.is_some() {
        counted_shares(m, height)
    } else {
        1
    }
}

/// How many of `m`'s shares count in a block at `height`: those with share height
/// `>= height - 1` (the block's parent or grandparent), [`weight`] under a share rule.
#[must_use]
pub fn counted_shares(m: &UpdateMsg, height: u64) -> u64 {
    m.shares()
        .iter()
        .filter(|s| s.height.saturating_add(1) >= height)
        .count() as u64
}

/// Rule 6d for message `m` (at `index` in a block at `height`) whose base header is
/// `base`: without a share rule, no shares; with one, between 1 and `max_per_update`
/// shares, each a header whose parent is the base or the base's parent (`header_of` finds
/// the latter; storage as a closure), whose height is its parent's + 1 and whose miner is
/// the pseudonym, meeting its parent's share target, in strictly ascending hash order;
/// and at least one of them counting in a block at `height` ([`weight`]).
///
/// # Errors
/// `TooManyShares`, `NoShares`, `ShareParent`, `ShareHeight`, `ShareMiner`,
/// `ShareAboveTarget`, `ShareOrder`, `SharesTooOld`.
pub fn check_shares(
    genesis: &Genesis,
    base: &SealedHeader,
    header_of: impl Fn(&BlockHash) -> Option<SealedHeader>,
    m: &UpdateMsg,
    index: usize,
    height: u64,
) -> Result<(), ChainError> {
    let got = m.shares().len();
    let Some(rule) = genesis.limits().shares else {
        if got > 0 {
            return Err(ChainError::TooManyShares {
                index,
                got: got as u64,
                max: 0,
            });
        }
        return Ok(());
    };
    if got == 0 {
        return Err(ChainError::NoShares { index });
    }
    if got as u64 > u64::from(rule.max_per_update) {
        return Err(ChainError::TooManyShares {
            index,
            got: got as u64,
            max: rule.max_per_update,
        });
    }
    let on_base = (share_target(genesis, &rule, base), base.height);
    // The base's parent, when the base has one (genesis has none).
    let grandparent = (base.height > 0)
        .then(|| header_of(&base.parent))
        .flatten()
        .map(|p| (p.hash(), (share_target(genesis, &rule, &p), p.height)));
    let mut previous: Option<[u8; 32]> = None;
    for (share, s) in m.shares().iter().enumerate() {
        let (target, parent_height) = if s.parent == base.hash() {
            on_base
        } else if let Some((_, t)) = grandparent.filter(|(h, _)| *h == s.parent) {
            t
        } else {
            return Err(ChainError::ShareParent {
                index,
                share,
                got: s.parent,
                expected: base.hash(),
            });
        };
        let expected = parent_height.saturating_add(1);
        if s.height != expected {
            return Err(ChainError::ShareHeight {
                index,
                share,
                got: s.height,
                expected,
            });
        }
        if s.miner != *m.pseudonym() {
            return Err(ChainError::ShareMiner { index, share });
        }
        let hash = s.hash().to_bytes();
        if !target.is_met_by(&hash) {
            return Err(ChainError::ShareAboveTarget {
                index,
                share,
                hash: s.hash(),
            });
        }
        // Big-endian byte order is numeric order, the order targets compare in.
        if previous.is_some_and(|p| p >= hash) {
            return Err(ChainError::ShareOrder { index, share });
        }
        previous = Some(hash);
    }
    if weight(genesis, m, height) == 0 {
        return Err(ChainError::SharesTooOld { index, height });
    }
    Ok(())
}
