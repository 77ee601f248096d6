//! `verify`: re-validates the stored best chain from genesis. Every stored best-chain
//! block is read as its stored bytes, decoded, and replayed into a fresh
//! `swarm_chain::blocktree::Chain` in a temporary directory, which applies every block rule
//! (proof of work, difficulty, timestamps, body, signatures, norms, replay, and the state
//! rule: `model_root` equals the hash of the model the block's updates produce). The
//! first block that fails is reported with the rule it broke.

use serde::{Deserialize, Serialize};
use swarm_chain::blocktree::{Accepted, Chain};
use swarm_chain::{Block, BlockHash, Decode, ModelRoot, Unchecked};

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
    /// Blocks after genesis that passed.
    pub blocks: u64,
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
    let height = src.status()?.chain.height;
    let hashes = src.best_hashes(0, height)?;
    let genesis = src.genesis().genesis.clone();
    let limits = genesis.decode_limits();
    let tmp = tempfile::tempdir().map_err(|source| NodeError::Io {
        context: "creating a temporary directory for the replay".to_owned(),
        source,
    })?;
    let mut fresh = Chain::open(tmp.path(), genesis)?;
    let report = |fresh: &Chain, bad: Option<BadBlock>| {
        let tip = fresh.tip();
        VerifyReport {
            ok: bad.is_none(),
            blocks: tip.height,
            tip: tip.hash,
            model_root: fresh.tip_state().model_root(),
            bad,
        }
    };
    let genesis_hash = fresh.tip().hash;
    match hashes.first() {
        Some(h) if *h == genesis_hash => {}
        other => {
            let bad = BadBlock {
                height: 0,
                hash: other.copied().unwrap_or(BlockHash::ZERO),
                reason: format!("the stored chain does not start at genesis {genesis_hash}"),
            };
            return Ok(report(&fresh, Some(bad)));
        }
    }
    for (height, hash) in (0u64..).zip(&hashes).skip(1) {
        if let Err(reason) = replay_one(src, &mut fresh, *hash, &limits) {
            let bad = BadBlock {
                height,
                hash: *hash,
                reason,
            };
            return Ok(report(&fresh, Some(bad)));
        }
    }
    let missing = u64::try_from(hashes.len()).map_or(true, |n| n != height.saturating_add(1));
    let bad = missing.then(|| BadBlock {
        height: fresh.tip().height.saturating_add(1),
        hash: BlockHash::ZERO,
        reason: format!("the best-chain index ends before the tip height {height}"),
    });
    Ok(report(&fresh, bad))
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
