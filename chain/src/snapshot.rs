//! Starting a chain from a snapshot instead of replaying every block (Bitcoin's assumeutxo
//! and Ethereum's snap sync, without a trusted hash): every header from genesis, checked
//! as a header chain (proof of work, difficulty, timestamps, heights); the model state of
//! one block on it, the anchor, checked against that header's `model_root`; and the bodies
//! of the replay rule's window below the anchor, checked against their headers. What is
//! taken on trust is only what the headers' work vouches for: that the anchor's state was
//! computed by the state rule from the bodies below it, as every miner on top of it
//! claimed by building on it.
//!
//! A chain opened so is a pruned chain whose anchor is the snapshot's: it validates every
//! block above the anchor in full, and refuses branches forking below it. The node's
//! snapshot sync and `swarm-cli verify` of a pruned store both start here.

use std::collections::HashMap;
use std::path::Path;

use crate::ChainError;
use crate::block::{Block, Unchecked};
use crate::blocktree::{Chain, ChainOptions, block_work, open_store};
use crate::genesis::Genesis;
use crate::hash::{BlockHash, MsgId};
use crate::header::SealedHeader;
use crate::state::ModelState;
use crate::store::IndexRecord;
use crate::update::Pseudonym;
use crate::validate::{self, ChainView};

/// Blocks below a block whose bodies the replay rule (6b) reads to check it:
/// `staleness_blocks + 2`. A pruned chain keeps them below its anchor, and a snapshot
/// carries them.
#[must_use]
pub fn replay_window(genesis: &Genesis) -> u64 {
    u64::from(genesis.limits().staleness_blocks).saturating_add(2)
}

/// The lowest height whose body a chain anchored at `anchor` keeps, and a snapshot at
/// `anchor` carries: `max(1, anchor - replay_window + 1)`.
#[must_use]
pub fn first_body_height(genesis: &Genesis, anchor: u64) -> u64 {
    anchor
        .saturating_sub(replay_window(genesis))
        .saturating_add(1)
        .max(1)
}

/// What a snapshot carries.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// The headers at heights 1 ..= anchor, in height order (the anchor's last).
    pub headers: Vec<SealedHeader>,
    /// The model state after the anchor block.
    pub state: ModelState,
    /// The blocks at heights `max(1, anchor - W + 1) ..= anchor`, `W = staleness_blocks +
    /// 2` (what the replay rule reads for the anchor's child), in height order.
    pub bodies: Vec<Block<Unchecked>>,
}

/// Headers accepted so far, as the header rules read them.
struct Headers(HashMap<BlockHash, SealedHeader>);

impl ChainView for Headers {
    fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        self.0.get(hash).copied()
    }

    fn state(&self, _: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        Ok(None)
    }

    fn body_keys(&self, _: &BlockHash) -> Result<Option<Vec<(MsgId, Pseudonym)>>, ChainError> {
        Ok(None)
    }
}

impl Chain {
    /// Replaces this chain, which must hold nothing but genesis, by one started from
    /// `snap` in the same directory with the same options (what a node does when it
    /// syncs from a snapshot).
    ///
    /// # Errors
    /// As [`Chain::open_from_snapshot`], with the chain as it was (reopened) when the
    /// snapshot is refused, or `None` if even that failed (a store error).
    pub fn into_snapshot(
        self,
        snap: Snapshot,
        now_ms: u64,
    ) -> Result<Self, Box<(Option<Self>, ChainError)>> {
        if self.tip().height != 0 {
            let e = ChainError::Snapshot(format!(
                "the chain is at height {}, not at genesis",
                self.tip().height
            ));
            return Err(Box::new((Some(self), e)));
        }
        let (dir, genesis, opts) = (self.dir.clone(), self.genesis().clone(), self.opts);
        drop(self);
        match Self::open_from_snapshot(&dir, genesis.clone(), opts, snap, now_ms) {
            Ok(c) => Ok(c),
            Err(e) => Err(Box::new((Self::open_with(&dir, genesis, opts).ok(), e))),
        }
    }

    /// Opens a chain in the empty data directory `dir` from `snap` (module docs), then as
    /// [`Chain::open_with`]. `now_ms` bounds the headers' timestamps as for any block.
    ///
    /// # Errors
    /// `Snapshot` (a store that already holds blocks, no headers, bodies that are not the
    /// window's), the header rule a header broke (`BadProofOfWork`, `WrongTarget`,
    /// `UnknownParent` for a header that does not link to the one before it, ...), a body
    /// that does not match its header, `ModelRootMismatch` for a state that is not the
    /// anchor's, or a store error. Nothing is written unless every check passes.
    pub fn open_from_snapshot(
        dir: &Path,
        genesis: Genesis,
        opts: ChainOptions,
        snap: Snapshot,
        now_ms: u64,
    ) -> Result<Self, ChainError> {
        let g_header = *genesis.header();
        let (store, g_work) = open_store(dir, &genesis)?;
        if store.tip()? != g_header.hash() {
            return Err(ChainError::Snapshot(format!(
                "the store in {} already holds a chain",
                dir.display()
            )));
        }
        let anchor = *snap
            .headers
            .last()
            .ok_or_else(|| ChainError::Snapshot("no headers".into()))?;

        let mut view = Headers(HashMap::from([(g_header.hash(), g_header)]));
        let mut records = Vec::with_capacity(snap.headers.len());
        let (mut prev, mut work) = (g_header.hash(), g_work);
        for header in &snap.headers {
            if header.parent != prev {
                return Err(ChainError::UnknownParent {
                    parent: header.parent,
                });
            }
            validate::check_header(&genesis, &view, header, now_ms)?;
            work = work.saturating_add(block_work(header)?);
            records.push(IndexRecord {
                header: *header,
                work,
                seen: header.height,
            });
            view.0.insert(header.hash(), *header);
            prev = header.hash();
        }

        let got = snap.state.model_root();
        if got != anchor.model_root {
            return Err(ChainError::ModelRootMismatch {
                got,
                expected: anchor.model_root,
            });
        }
        if snap.state.params().len() != genesis.state().params().len() {
            return Err(ChainError::Snapshot(format!(
                "a state of {} parameters, the model has {}",
                snap.state.params().len(),
                genesis.state().params().len()
            )));
        }

        let first = first_body_height(&genesis, anchor.height);
        let want: Vec<SealedHeader> = snap
            .headers
            .iter()
            .filter(|h| h.height >= first)
            .copied()
            .collect();
        if snap.bodies.len() != want.len() {
            return Err(ChainError::Snapshot(format!(
                "{} bodies, the window below the anchor at {} holds {}",
                snap.bodies.len(),
                anchor.height,
                want.len()
            )));
        }
        let mut bodies = Vec::with_capacity(want.len());
        for (block, header) in snap.bodies.into_iter().zip(&want) {
            if block.header() != header {
                return Err(ChainError::Snapshot(format!(
                    "the body at height {} belongs to block {}",
                    header.height,
                    block.hash()
                )));
            }
            validate::check_body_matches_header(&block)?;
            // Its header is on a chain of checked headers and its body is the one that
            // header commits to; its state is the anchor's to vouch for.
            bodies.push(block.assume_checked());
        }
        store.commit_snapshot(&records, &bodies, &snap.state)?;
        drop(store);
        Self::open_with(dir, genesis, opts)
    }
}
