//! `verify`: re-validates the stored best chain from genesis. Every stored best-chain
//! block is read as its stored bytes, decoded, and replayed into a fresh
//! `swarm_chain::blocktree::Chain` in a temporary directory, which applies every block rule
//! (proof of work, difficulty, timestamps, body, signatures, norms, replay, and the state
//! rule: `model_root` equals the hash of the model the block's updates produce). The
//! first block that fails is reported with the rule it broke.
//!
//! A pruned source has no bodies below its anchor. Its chain is then verified from the
//! snapshot at the anchor (`swarm_chain::snapshot`): every header from genesis by the
//! header rules, the anchor's state against its header's `model_root`, the bodies of the
//! replay window below it against their headers, and every block above it in full. The
//! report names the anchor, so what was taken on the headers' work is explicit.

use serde::{Deserialize, Serialize};
use std::path::Path;

use swarm_chain::blocktree::{Accepted, Chain, ChainOptions};
use swarm_chain::snapshot::Snapshot;
use swarm_chain::state::ModelState;
use swarm_chain::{Block, BlockHash, Decode, Genesis, ModelRoot, Unchecked};

use super::source::Source;
use crate::NodeError;
use crate::chain_service::now_ms;

/// The first block that failed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BadBlock {
    /// Its height on the stored best chain.
    pub height: u64,
    /// The hash the stored best chain names at that height.
    pub hash: BlockHash,
    /// What is wrong with it.
    pub reason: String,
}

/// The outcome of a verification.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct VerifyReport {
    /// `true` when every block passed.
    pub ok: bool,
    /// Blocks after genesis that passed (from the anchor on, in full; below it, by their
    /// headers).
    pub blocks: u64,
    /// The height whose stored state the replay started from: 0 for a full replay from
    /// genesis; for a pruned source, its anchor.
    pub from_height: u64,
    /// The last block that passed (genesis if none did).
    pub tip: BlockHash,
    /// Its model root, as recomputed by the replay.
    pub model_root: ModelRoot,
    /// The first block that failed, if one did.
    pub bad: Option<BadBlock>,
}

impl VerifyReport {
    /// Whether the whole chain passed.
    #[must_use]
    pub fn is_ok(&self) -> bool {
        self.bad.is_none()
    }
}

/// Replays the source's best chain (module docs).
///
/// # Errors
/// The source failed to answer, or the temporary chain could not be created. A block
/// that breaks a rule is not an error: it is the report's `bad`.
pub fn verify(src: &dyn Source) -> Result<VerifyReport, NodeError> {
    let status = src.status()?.chain;
    let height = status.height;
    let anchor = status.anchor.min(height);
    let hashes = src.best_hashes(0, height)?;
    let genesis = src.genesis().genesis.clone();
    let limits = genesis.decode_limits();
    let tmp = tempfile::tempdir().map_err(|source| NodeError::Io {
        context: "creating a temporary directory for the replay".to_owned(),
        source,
    })?;
    let report = |fresh: &Chain, from_height: u64, bad: Option<BadBlock>| {
        let tip = fresh.tip();
        VerifyReport {
            ok: bad.is_none(),
            blocks: tip.height,
            from_height,
            tip: tip.hash,
            model_root: fresh.tip_state().model_root(),
            bad,
        }
    };
    let genesis_hash = genesis.header().hash();
    if hashes.first() != Some(&genesis_hash) {
        let fresh = Chain::open(tmp.path(), genesis)?;
        let bad = BadBlock {
            height: 0,
            hash: hashes.first().copied().unwrap_or(BlockHash::ZERO),
            reason: format!("the stored chain does not start at genesis {genesis_hash}"),
        };
        return Ok(report(&fresh, 0, Some(bad)));
    }
    let mut fresh = if anchor == 0 {
        Chain::open(tmp.path(), genesis)?
    } else {
        match open_at_anchor(src, tmp.path(), genesis.clone(), &hashes, anchor) {
            Ok(c) => c,
            Err(reason) => {
                // A refused snapshot wrote nothing: the directory holds genesis alone.
                let fresh = Chain::open(tmp.path(), genesis)?;
                let bad = BadBlock {
                    height: anchor,
                    hash: hashes
                        .get(usize::try_from(anchor).unwrap_or(usize::MAX))
                        .copied()
                        .unwrap_or(BlockHash::ZERO),
                    reason: format!("the snapshot at the prune anchor does not check: {reason}"),
                };
                return Ok(report(&fresh, anchor, Some(bad)));
            }
        }
    };
    let skip = usize::try_from(anchor)
        .unwrap_or(usize::MAX)
        .saturating_add(1);
    for (height, hash) in (0u64..).zip(&hashes).skip(skip) {
        if let Err(reason) = replay_one(src, &mut fresh, *hash, &limits) {
            let bad = BadBlock {
                height,
                hash: *hash,
                reason,
            };
            return Ok(report(&fresh, anchor, Some(bad)));
        }
    }
    let missing = u64::try_from(hashes.len()).map_or(true, |n| n != height.saturating_add(1));
    let bad = missing.then(|| BadBlock {
        height: fresh.tip().height.saturating_add(1),
        hash: BlockHash::ZERO,
        reason: format!("the best-chain index ends before the tip height {height}"),
    });
    Ok(report(&fresh, anchor, bad))
}

/// Starts the replay from the source's snapshot at `anchor` (module docs); `Err` says
/// what does not check.
fn open_at_anchor(
    src: &dyn Source,
    dir: &Path,
    genesis: Genesis,
    hashes: &[BlockHash],
    anchor: u64,
) -> Result<Chain, String> {
    let at = |h: u64| {
        hashes
            .get(usize::try_from(h).unwrap_or(usize::MAX))
            .copied()
            .ok_or_else(|| format!("no best-chain hash at height {h}"))
    };
    let headers = src.raw_headers(1, anchor).map_err(|e| e.to_string())?;
    for (h, header) in (1u64..).zip(&headers) {
        if header.hash() != at(h)? {
            return Err(format!("the header at height {h} is not the best chain's"));
        }
    }
    let anchor_hash = at(anchor)?;
    let bytes = src.raw_state(anchor_hash).map_err(|e| e.to_string())?;
    let state = ModelState::decode(&bytes, genesis.state().params().len())
        .map_err(|e| format!("the stored state does not decode: {e}"))?;
    let first = swarm_chain::snapshot::first_body_height(&genesis, anchor);
    let limits = genesis.decode_limits();
    let mut bodies = Vec::new();
    for h in first..=anchor {
        let raw = src
            .raw_block(at(h)?)
            .map_err(|e| format!("the body at height {h}: {e}"))?;
        bodies.push(
            Block::<Unchecked>::decode(&raw, &limits)
                .map_err(|e| format!("the body at height {h} does not decode: {e}"))?,
        );
    }
    let snap = Snapshot {
        headers,
        state,
        bodies,
    };
    Chain::open_from_snapshot(dir, genesis, ChainOptions::default(), snap, now_ms())
        .map_err(|e| e.to_string())
}

/// Reads, decodes and replays one stored block; `Err` says what is wrong with it.
fn replay_one(
    src: &dyn Source,
    fresh: &mut Chain,
    hash: BlockHash,
    limits: &swarm_chain::DecodeLimits,
) -> Result<(), String> {
    let bytes = match src.raw_block(hash) {
        Ok(b) => b,
        Err(NodeError::NotFound(_)) => {
            return Err("its body is missing from the store".to_owned());
        }
        Err(e) => return Err(format!("cannot be read: {e}")),
    };
    let block = Block::<Unchecked>::decode(&bytes, limits)
        .map_err(|e| format!("the stored bytes do not decode: {e}"))?;
    if block.hash() != hash {
        return Err(format!("the stored bytes hold block {}", block.hash()));
    }
    match fresh.accept_block(block, now_ms()) {
        Ok(Accepted::NewTip { tip, .. }) if tip.hash == hash => Ok(()),
        Ok(Accepted::NewTip { tip, .. }) => Err(format!("moved the replayed tip to {}", tip.hash)),
        Ok(Accepted::SideChain) => Err("did not extend the replayed chain".to_owned()),
        Ok(Accepted::Orphan { missing_parent }) => Err(format!(
            "its parent {missing_parent} is not the block below it"
        )),
        Ok(Accepted::Duplicate) => Err("appears twice on the best chain".to_owned()),
        Err(e) => Err(e.to_string()),
    }
}
