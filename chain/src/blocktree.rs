//! The block tree: every valid block this node knows, on every branch, with the best chain
//! chosen among them by work. [`Chain`] accepts blocks (validating each against its
//! parent), keeps them in the store, picks the best tip (fork choice), reorgs to a heavier
//! branch and holds orphans until their parent arrives. The node owns one [`Chain`]
//! (single owner, no locks; its `chain_service` thread) and feeds it every block it hears
//! of.
//!
//! Data flow: network/miner -> [`Chain::accept_block`] -> `validate.rs` (header, body and
//! state rules, against this chain as its [`ChainView`]) -> `store.rs` (one write
//! transaction) -> fork choice -> [`Accepted`] back to the node (new tip, reorg with the
//! messages to return to the mempool, side chain, orphan, duplicate).
//!
//! Every block is fully validated (state rule included) when it arrives, on whichever
//! branch, before it is stored; so switching branches never needs re-validation, only
//! moving the tip. The state of a block's parent comes from, in order: the in-memory tip
//! state, the state of the last block validated off the best chain (a one-entry cache, so a
//! side branch arriving block by block costs one apply per block), a kept state in the store,
//! or a replay of at most K - 1 stored blocks from the nearest kept ancestor (store.rs).
//!
//! Fork choice: most cumulative work; a block switches the tip only with strictly more work
//! than the current tip (ties: first seen wins; block count never matters).
//!
//! Error handling by [`Disposition`]: `Invalid` persists an invalid mark on the header hash
//! (and descendants are rejected and marked); `Mutated` (a body that does not match its
//! header, an undecodable copy) rejects without marking, so the honest block with the same
//! header can still be accepted; `Transient` (future timestamp) marks nothing; `Internal`
//! (store failure) marks nothing.
//!
//! An in-memory index of every valid block's header and cumulative work (like Bitcoin
//! Core's block index) and of the best chain by height is loaded at open; a few hundred
//! bytes per block.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use swarm_consensus::target::Target;
use swarm_consensus::work::{TipChoice, Work, choose_tip};

use crate::ChainError;
use crate::block::{Block, Checked, Unchecked};
use crate::encode::Encode;
use crate::error::Disposition;
use crate::genesis::Genesis;
use crate::hash::{BlockHash, ModelRoot, MsgId};
use crate::header::SealedHeader;
use crate::orphans::{DEFAULT_MAX_ORPHAN_BYTES, DEFAULT_MAX_ORPHANS, OrphanPool};
use crate::snapshot::{first_body_height, replay_window};
use crate::state::ModelState;
use crate::state::apply_updates;
use crate::store::{BestChange, Commit, GenesisInit, IndexRecord, Prune, Store};
use crate::summary::BodySummary;
use crate::update::{Pseudonym, UpdateMsg};
use crate::validate::{self, ChainView};

/// Tunables of the chain service that are not consensus rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChainOptions {
    /// Keep a state snapshot every this many heights (>= 1). Larger saves disk, smaller
    /// makes rebuilding an old state (reorg, side chain, `state_at`) cheaper.
    pub snapshot_interval: u64,
    /// Most orphans held in memory.
    pub max_orphans: usize,
    /// Most orphan bytes held in memory.
    pub max_orphan_bytes: usize,
    /// Keep the bodies of (at least) this many blocks below the best tip and delete older
    /// ones (Bitcoin Core's `-prune`); `None` keeps every body (an archival node).
    pub keep_blocks: Option<u64>,
}

/// States kept every this many heights by default (`ChainOptions::snapshot_interval`):
/// also the heights at which a peer can serve a snapshot cheaply.
pub const DEFAULT_SNAPSHOT_INTERVAL: u64 = 32;

/// Bodies kept below the tip by default: Bitcoin Core's floor (`MIN_BLOCKS_TO_KEEP`). Far
/// beyond any reorg a proof-of-work chain sees in practice, and beyond the replay rule's
/// window (`staleness_blocks + 2`); the floor moves in steps of the snapshot interval,
/// so between `keep` and `keep + interval - 1` bodies are kept.
pub const DEFAULT_KEEP_BLOCKS: u64 = 288;

impl Default for ChainOptions {
    fn default() -> Self {
        Self {
            snapshot_interval: DEFAULT_SNAPSHOT_INTERVAL,
            max_orphans: DEFAULT_MAX_ORPHANS,
            max_orphan_bytes: DEFAULT_MAX_ORPHAN_BYTES,
            keep_blocks: Some(DEFAULT_KEEP_BLOCKS),
        }
    }
}

/// The best tip, as the node reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TipInfo {
    /// Its hash.
    pub hash: BlockHash,
    /// Its height.
    pub height: u64,
    /// Cumulative work through it.
    pub work: Work,
    /// Root of the model state after it.
    pub model_root: ModelRoot,
}

/// A change of branch.
#[derive(Debug, Clone, PartialEq)]
pub struct Reorg {
    /// The last block both branches share.
    pub fork_point: BlockHash,
    /// Blocks that left the best chain, old tip first.
    pub disconnected: Vec<BlockHash>,
    /// Updates from the disconnected blocks that the new branch does not carry (in block
    /// order); the mempool re-admits those that are still valid for the new tip.
    pub returned_msgs: Vec<UpdateMsg>,
}

/// What [`Chain::accept_block`] did with a block.
#[derive(Debug, Clone, PartialEq)]
pub enum Accepted {
    /// The best tip moved (to this block, or further through orphans it unlocked).
    NewTip {
        /// The new tip.
        tip: TipInfo,
        /// Blocks that joined the best chain, oldest first (the new tip last).
        connected: Vec<BlockHash>,
        /// Set when blocks also left the best chain.
        reorg: Option<Reorg>,
    },
    /// Valid and stored, but its branch does not have more work than the tip.
    SideChain,
    /// Parent unknown: held in the orphan pool.
    Orphan {
        /// The block to ask peers for (the missing bottom of the orphan chain).
        missing_parent: BlockHash,
    },
    /// Already known (stored, or already waiting as an orphan).
    Duplicate,
}

/// The chain service (module docs).
#[derive(Debug)]
pub struct Chain {
    store: Store,
    /// Where the store lives (to reopen it from a snapshot).
    pub(crate) dir: PathBuf,
    /// As opened, made valid: `snapshot_interval >= 1`, and `keep_blocks` at least the
    /// replay window plus one interval.
    pub(crate) opts: ChainOptions,
    genesis: Genesis,
    /// The prune anchor: states below it are gone, and bodies at and below `anchor - W`
    /// (`W = staleness_blocks + 2`, the replay rule's window: the bodies a child of the
    /// anchor is checked against stay). 0 until the first prune.
    anchor: u64,
    index: HashMap<BlockHash, IndexRecord>,
    /// Best chain by height; `best[h]` is the block at height h, the last is the tip.
    best: Vec<BlockHash>,
    tip_state: ModelState,
    /// State of the last block validated off the best chain.
    side_state: Option<(BlockHash, ModelState)>,
    next_seen: u64,
    orphans: OrphanPool<Block<Unchecked>>,
    /// (MsgId, pseudonym) of recently connected blocks, for the replay rule (rule 6b): it
    /// reads the bodies of the staleness window on every validation and template, and
    /// decoding whole stored blocks for that would re-hash megabytes of payload. Entries
    /// older than the window are pruned; a miss (after a restart, or a deep side branch)
    /// falls back to the store.
    recent_keys: HashMap<BlockHash, (u64, Vec<(MsgId, Pseudonym)>)>,
    /// Test hook: the next block write is dropped without commit (a crash mid-write).
    crash_next_commit: bool,
}

impl Chain {
    /// Opens the chain in data directory `dir` with default options.
    ///
    /// # Errors
    /// As [`Chain::open_with`].
    pub fn open(dir: &Path, genesis: Genesis) -> Result<Self, ChainError> {
        Self::open_with(dir, genesis, ChainOptions::default())
    }

    /// Opens (or initialises) the chain in `dir`, resuming at the stored tip.
    ///
    /// # Errors
    /// A store of another genesis (`WrongGenesis`), a store error, or an inconsistent store.
    pub fn open_with(dir: &Path, genesis: Genesis, opts: ChainOptions) -> Result<Self, ChainError> {
        let (store, _) = open_store(dir, &genesis)?;
        let mut index = HashMap::new();
        let mut next_seen = 0u64;
        for record in store.load_index()? {
            next_seen = next_seen.max(record.seen.saturating_add(1));
            index.insert(record.header.hash(), record);
        }
        let tip = store.tip()?;
        let tip_rec = index
            .get(&tip)
            .copied()
            .ok_or_else(|| ChainError::StoreCorrupt(format!("tip {tip} not in the index")))?;
        let best = store.best_range(0, tip_rec.header.height)?;
        let expected_len = usize::try_from(tip_rec.header.height)
            .ok()
            .and_then(|h| h.checked_add(1));
        if Some(best.len()) != expected_len || best.last() != Some(&tip) {
            return Err(ChainError::StoreCorrupt(format!(
                "best-chain index has {} entries ending at {:?}, expected {} ending at {tip}",
                best.len(),
                best.last(),
                tip_rec.header.height.saturating_add(1)
            )));
        }
        let tip_state = store
            .state(&tip)?
            .ok_or_else(|| ChainError::StoreCorrupt(format!("no state kept for tip {tip}")))?;
        if tip_state.model_root() != tip_rec.header.model_root {
            return Err(ChainError::StoreCorrupt(format!(
                "tip state hashes to {}, the tip header says {}",
                tip_state.model_root(),
                tip_rec.header.model_root
            )));
        }
        let snapshot_interval = opts.snapshot_interval.max(1);
        // The anchor trails the tip by `keep .. keep + interval - 1`, and bodies reach
        // the replay window below it.
        let window = replay_window(&genesis);
        let opts = ChainOptions {
            snapshot_interval,
            keep_blocks: opts
                .keep_blocks
                .map(|k| k.max(window.saturating_add(snapshot_interval))),
            ..opts
        };
        let anchor = store.anchor()?;
        Ok(Self {
            store,
            dir: dir.to_owned(),
            opts,
            genesis,
            anchor,
            index,
            best,
            tip_state,
            side_state: None,
            next_seen,
            orphans: OrphanPool::new(opts.max_orphans, opts.max_orphan_bytes),
            recent_keys: HashMap::new(),
            crash_next_commit: false,
        })
    }

    /// The genesis this chain follows.
    #[must_use]
    pub fn genesis(&self) -> &Genesis {
        &self.genesis
    }

    /// Validates and stores `block` and runs fork choice; connects any orphans it unlocks.
    /// `now_ms` is the local clock (for the future-timestamp rule).
    ///
    /// # Errors
    /// The rule the block broke (its [`Disposition`] says whether the hash was marked
    /// invalid), `KnownInvalid` / `InvalidAncestor`, or a store error.
    pub fn accept_block(
        &mut self,
        block: Block<Unchecked>,
        now_ms: u64,
    ) -> Result<Accepted, ChainError> {
        let hash = block.hash();
        if self.index.contains_key(&hash) {
            return Ok(Accepted::Duplicate);
        }
        if let Some(reason) = self.store.invalid_reason(&hash)? {
            return Err(ChainError::KnownInvalid { hash, reason });
        }
        if self.orphans.contains(&hash) {
            return Ok(Accepted::Duplicate);
        }
        let parent = block.header().parent;
        if !self.index.contains_key(&parent) {
            self.check_parent_not_invalid(hash, parent)?;
            // Before it takes pool space: junk without real work never does.
            crate::validate::check_header_claims(&self.genesis, block.header())?;
            let bytes = block.encoded_len();
            self.orphans.insert(hash, parent, bytes, block);
            return Ok(Accepted::Orphan {
                missing_parent: self.orphans.missing_root(&hash),
            });
        }
        let old_tip = self.tip_hash();
        if let Err(e) = self.connect(block, now_ms) {
            if e.disposition() == Disposition::Invalid {
                self.reject_orphan_descendants(hash)?;
            }
            return Err(e);
        }
        // Orphans waiting on this block (and on those, ...). Their failures are theirs.
        let mut queue = vec![hash];
        while let Some(h) = queue.pop() {
            for (child_hash, child) in self.orphans.take_children(&h) {
                match self.connect(child, now_ms) {
                    Ok(()) => queue.push(child_hash),
                    Err(e) if e.disposition() == Disposition::Invalid => {
                        self.reject_orphan_descendants(child_hash)?;
                    }
                    Err(_) => {}
                }
            }
        }
        let new_tip = self.tip_hash();
        if new_tip == old_tip {
            return Ok(Accepted::SideChain);
        }
        let fork = self.fork_point(old_tip, new_tip);
        let connected = self.path_down_to(new_tip, fork);
        let disconnected = self.path_down_to(old_tip, fork);
        let reorg = if disconnected.is_empty() {
            None
        } else {
            let mut new_ids = HashSet::new();
            for h in &connected {
                new_ids.extend(self.stored_block(h)?.msg_ids());
            }
            let mut returned_msgs = Vec::new();
            for h in disconnected.iter().rev() {
                let (_, msgs) = self.stored_block(h)?.into_parts();
                returned_msgs.extend(msgs.into_iter().filter(|m| !new_ids.contains(&m.id())));
            }
            Some(Reorg {
                fork_point: fork,
                disconnected,
                returned_msgs,
            })
        };
        let mut connected = connected;
        connected.reverse();
        Ok(Accepted::NewTip {
            tip: self.tip(),
            connected,
            reorg,
        })
    }

    fn stored_block(&self, hash: &BlockHash) -> Result<Block<Checked>, ChainError> {
        self.store
            .block(hash)?
            .ok_or_else(|| ChainError::StoreCorrupt(format!("indexed block {hash} has no body")))
    }

    /// Marks every orphan waiting (transitively) on the invalid block `bad` invalid too.
    fn reject_orphan_descendants(&mut self, bad: BlockHash) -> Result<(), ChainError> {
        let mut queue = vec![bad];
        while let Some(parent) = queue.pop() {
            for (child, _) in self.orphans.take_children(&parent) {
                self.store
                    .mark_invalid(&child, &format!("descends from invalid block {parent}"))?;
                queue.push(child);
            }
        }
        Ok(())
    }

    fn check_parent_not_invalid(
        &self,
        hash: BlockHash,
        parent: BlockHash,
    ) -> Result<(), ChainError> {
        if self.store.invalid_reason(&parent)?.is_some() {
            let reason = format!("descends from invalid block {parent}");
            self.store.mark_invalid(&hash, &reason)?;
            return Err(ChainError::InvalidAncestor {
                hash,
                ancestor: parent,
            });
        }
        Ok(())
    }

    /// Validates a block whose parent is known, stores it, and moves the tip if it wins.
    fn connect(&mut self, block: Block<Unchecked>, now_ms: u64) -> Result<(), ChainError> {
        let hash = block.hash();
        let parent = block.header().parent;
        let parent_rec = self
            .index
            .get(&parent)
            .copied()
            .ok_or(ChainError::UnknownParent { parent })?;
        let (checked, state) = match validate::validate_block(&self.genesis, self, block, now_ms) {
            Ok(v) => (v.block, v.state),
            Err(rejected) => {
                let e = rejected.error;
                // A bad proof of work costs nothing to make: recheck it rather than let
                // anyone grow the invalid table for free.
                let free = matches!(e, ChainError::BadProofOfWork { .. });
                if e.disposition() == Disposition::Invalid && !free {
                    self.store.mark_invalid(&hash, &e.to_string())?;
                }
                return Err(e);
            }
        };
        let header = *checked.header();
        let work = parent_rec.work.saturating_add(block_work(&header)?);
        let record = IndexRecord {
            header,
            work,
            seen: self.next_seen,
        };
        let snapshot = header.height.is_multiple_of(self.opts.snapshot_interval);
        let tip = self.tip_record();
        let mut commit = Commit {
            block: Some((&checked, record)),
            ..Commit::default()
        };
        let wins = choose_tip(tip.work, work) == TipChoice::SwitchToCandidate;
        if wins {
            let fork = self.fork_point(tip.header.hash(), parent);
            let fork_height = self.height_of(fork);
            if fork_height < self.anchor {
                // Its parent's state came from a cache, but the blocks it would disconnect
                // may have no bodies left to return to the mempool: refuse, as for any
                // branch forking below the anchor.
                return Err(ChainError::Pruned {
                    height: fork_height,
                    anchor: self.anchor,
                });
            }
            let mut connect: Vec<(u64, BlockHash)> = self
                .path_down_to(parent, fork)
                .into_iter()
                .map(|h| (self.height_of(h), h))
                .collect();
            connect.reverse();
            connect.push((header.height, hash));
            commit.best = Some(BestChange {
                truncate_above: fork_height,
                connect,
                tip: hash,
            });
            commit.put_states.push((hash, &state));
            let old_tip = tip.header;
            if !old_tip.height.is_multiple_of(self.opts.snapshot_interval) {
                commit.drop_states.push(old_tip.hash());
            }
            commit.prune = self.prune_plan(header.height, fork_height);
            self.write(&commit)?;
            if let Some(p) = &commit.prune {
                self.anchor = p.anchor;
            }
            let connect = commit.best.map(|b| b.connect).unwrap_or_default();
            self.best.truncate(
                usize::try_from(fork_height)
                    .unwrap_or(usize::MAX)
                    .saturating_add(1),
            );
            self.best.extend(connect.into_iter().map(|(_, h)| h));
            // The old tip's state is the side state now (cheap continuation of its branch).
            let old_state = std::mem::replace(&mut self.tip_state, state);
            self.side_state = Some((old_tip.hash(), old_state));
        } else {
            if snapshot {
                commit.put_states.push((hash, &state));
            }
            self.write(&commit)?;
            self.side_state = Some((hash, state));
        }
        self.index.insert(hash, record);
        self.next_seen = self.next_seen.saturating_add(1);
        self.remember_keys(hash, &checked);
        Ok(())
    }

    /// What to delete when the tip reaches `tip_height`: the new anchor is the highest
    /// multiple of the snapshot interval at least `keep_blocks` below the tip (so the best
    /// block there has a kept state to replay from), never above the fork point of the
    /// reorg being committed (its disconnected bodies are still read). Every body at
    /// heights `(old - W, new - W]` goes, on any branch, and every state at heights
    /// `[old, new]` except the best block's at the new anchor.
    fn prune_plan(&self, tip_height: u64, fork_height: u64) -> Option<Prune> {
        let keep = self.opts.keep_blocks?;
        let k = self.opts.snapshot_interval;
        let below = tip_height.checked_sub(keep)?.min(fork_height);
        // k >= 1 (open_with clamps it), so neither step can fail.
        let anchor = below.checked_div(k)?.checked_mul(k)?;
        if anchor <= self.anchor {
            return None;
        }
        let w = replay_window(&self.genesis);
        let (old_bodies, new_bodies) = (self.anchor.saturating_sub(w), anchor.saturating_sub(w));
        let kept_state = self.best_hash(anchor);
        let mut plan = Prune {
            anchor,
            ..Prune::default()
        };
        for (hash, r) in &self.index {
            let h = r.header.height;
            if h == 0 {
                continue;
            }
            if h > old_bodies && h <= new_bodies {
                plan.bodies.push(*hash);
            }
            // The old anchor's state may sit off the interval's multiples (a snapshot's).
            let kept = h.is_multiple_of(k) || h == self.anchor;
            if kept && h >= self.anchor && h <= anchor && Some(*hash) != kept_state {
                plan.states.push(*hash);
            }
        }
        Some(plan)
    }

    /// Caches a connected block's keys and forgets those below the replay window.
    fn remember_keys(&mut self, hash: BlockHash, block: &Block<Checked>) {
        let keys = block
            .msgs()
            .iter()
            .map(|m| (m.id(), *m.pseudonym()))
            .collect();
        let height = block.header().height;
        self.recent_keys.insert(hash, (height, keys));
        let floor = self
            .tip_record()
            .header
            .height
            .saturating_sub(replay_window(&self.genesis));
        self.recent_keys.retain(|_, (h, _)| *h >= floor);
    }

    fn write(&mut self, commit: &Commit<'_>) -> Result<(), ChainError> {
        if std::mem::take(&mut self.crash_next_commit) {
            self.store.write_then_crash(commit)?;
            return Err(ChainError::StoreIo("simulated crash before commit".into()));
        }
        self.store.commit(commit)
    }

    /// Test hook: makes the next block write run its transaction and drop it without
    /// committing, as a crash between the writes and the commit would. The `Chain` must be
    /// dropped and reopened afterwards.
    #[doc(hidden)]
    pub fn simulate_crash_before_next_commit(&mut self) {
        self.crash_next_commit = true;
    }

    // ---------------------------------------------------------------- queries

    fn tip_hash(&self) -> BlockHash {
        self.best
            .last()
            .copied()
            .unwrap_or_else(|| self.store.genesis())
    }

    fn tip_record(&self) -> IndexRecord {
        let tip = self.tip_hash();
        // The tip is always indexed (open and connect keep it so).
        self.index.get(&tip).map_or_else(
            || IndexRecord {
                header: *self.genesis.header(),
                work: Work::ZERO,
                seen: 0,
            },
            |r| *r,
        )
    }

    /// The best tip.
    #[must_use]
    pub fn tip(&self) -> TipInfo {
        let r = self.tip_record();
        TipInfo {
            hash: r.header.hash(),
            height: r.header.height,
            work: r.work,
            model_root: r.header.model_root,
        }
    }

    /// The model state after the best tip.
    #[must_use]
    pub fn tip_state(&self) -> &ModelState {
        &self.tip_state
    }

    /// Header of a valid block on any branch.
    #[must_use]
    pub fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        self.index.get(hash).map(|r| r.header)
    }

    /// Cumulative work through a valid block.
    #[must_use]
    pub fn work_of(&self, hash: &BlockHash) -> Option<Work> {
        self.index.get(hash).map(|r| r.work)
    }

    /// Whether `hash` is a stored valid block.
    #[must_use]
    pub fn contains(&self, hash: &BlockHash) -> bool {
        self.index.contains_key(hash)
    }

    /// Whether `hash` is on the best chain.
    #[must_use]
    pub fn is_best(&self, hash: &BlockHash) -> bool {
        self.header(hash)
            .is_some_and(|h| self.best_hash(h.height) == Some(*hash))
    }

    /// Why `hash` was marked invalid, if it was.
    ///
    /// # Errors
    /// Store error.
    pub fn invalid_reason(&self, hash: &BlockHash) -> Result<Option<String>, ChainError> {
        self.store.invalid_reason(hash)
    }

    /// Hash of the best-chain block at `height`.
    #[must_use]
    pub fn best_hash(&self, height: u64) -> Option<BlockHash> {
        self.best.get(usize::try_from(height).ok()?).copied()
    }

    /// Header of the best-chain block at `height`.
    #[must_use]
    pub fn header_at(&self, height: u64) -> Option<SealedHeader> {
        self.best_hash(height).and_then(|h| self.header(&h))
    }

    /// A stored block.
    ///
    /// # Errors
    /// Store error.
    pub fn block(&self, hash: &BlockHash) -> Result<Option<Block<Checked>>, ChainError> {
        self.store.block(hash)
    }

    /// Encoded bytes of a stored block.
    ///
    /// # Errors
    /// Store error.
    pub fn block_bytes(&self, hash: &BlockHash) -> Result<Option<Vec<u8>>, ChainError> {
        self.store.block_bytes(hash)
    }

    /// The best-chain block at `height`.
    ///
    /// # Errors
    /// Store error.
    pub fn block_at(&self, height: u64) -> Result<Option<Block<Checked>>, ChainError> {
        match self.best_hash(height) {
            Some(h) => self.store.block(&h),
            None => Ok(None),
        }
    }

    /// Best-chain blocks at heights `from..from + max`, clipped to the tip and to the
    /// bodies kept (a pruned chain's start at `anchor - W + 1`).
    ///
    /// # Errors
    /// Store error.
    pub fn block_range(&self, from: u64, max: usize) -> Result<Vec<Block<Checked>>, ChainError> {
        let first_body = if self.anchor == 0 {
            0
        } else {
            first_body_height(&self.genesis, self.anchor)
        };
        let start = usize::try_from(from.max(first_body)).unwrap_or(usize::MAX);
        self.best
            .iter()
            .skip(start)
            .take(max)
            .map(|h| {
                self.store
                    .block(h)?
                    .ok_or_else(|| ChainError::StoreCorrupt(format!("best block {h} missing")))
            })
            .collect()
    }

    /// A block locator for the best chain (Bitcoin's): the tip, the 9 blocks below it, then
    /// exponentially sparser, always ending with genesis.
    #[must_use]
    pub fn locator(&self) -> Vec<BlockHash> {
        let mut out = Vec::new();
        let mut height = self.best.len().saturating_sub(1);
        let mut step = 1usize;
        loop {
            if let Some(h) = self.best.get(height) {
                out.push(*h);
            }
            if height == 0 {
                break;
            }
            if out.len() >= 10 {
                step = step.saturating_mul(2);
            }
            height = height.saturating_sub(step);
        }
        out
    }

    /// Best-chain headers after the first locator entry on our best chain (genesis if none
    /// is), at most `max`. What a peer's `getheaders` is answered with.
    #[must_use]
    pub fn headers_after(&self, locator: &[BlockHash], max: usize) -> Vec<SealedHeader> {
        let start = locator
            .iter()
            .find(|h| self.is_best(h))
            .and_then(|h| self.header(h))
            .map_or(1, |h| h.height.saturating_add(1));
        let start = usize::try_from(start).unwrap_or(usize::MAX);
        self.best
            .iter()
            .skip(start)
            .take(max)
            .filter_map(|h| self.header(h))
            .collect()
    }

    /// The model state after any valid block (rebuilt by replay if not kept).
    ///
    /// # Errors
    /// Store error, or a stored chain that no longer replays (corruption).
    pub fn state_at(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        if !self.index.contains_key(hash) {
            return Ok(None);
        }
        if *hash == self.tip_hash() {
            return Ok(Some(self.tip_state.clone()));
        }
        if let Some((_, s)) = self.side_state.as_ref().filter(|(h, _)| h == hash) {
            return Ok(Some(s.clone()));
        }
        // Walk back to the nearest ancestor whose state is at hand, then replay forward.
        let mut path = Vec::new();
        let mut cur = *hash;
        let mut base = loop {
            let height = self.height_of(cur);
            if height < self.anchor {
                return Err(ChainError::Pruned {
                    height,
                    anchor: self.anchor,
                });
            }
            if let Some(s) = self.store.state(&cur)? {
                break s;
            }
            if let Some((_, s)) = self.side_state.as_ref().filter(|(h, _)| *h == cur) {
                break s.clone();
            }
            if cur == self.tip_hash() {
                break self.tip_state.clone();
            }
            path.push(cur);
            cur = self
                .header(&cur)
                .map(|h| h.parent)
                .filter(|p| self.index.contains_key(p))
                .ok_or_else(|| ChainError::StoreCorrupt(format!("no kept state below {hash}")))?;
        };
        for h in path.iter().rev() {
            let block = self
                .store
                .block(h)?
                .ok_or_else(|| ChainError::StoreCorrupt(format!("block {h} missing")))?;
            base = self.replay(&base, &block)?;
        }
        Ok(Some(base))
    }

    /// Re-applies a stored (already validated) block to its parent's state, through the
    /// same `state::apply_updates` that validation and the miner use.
    fn replay(
        &self,
        parent: &ModelState,
        block: &Block<Checked>,
    ) -> Result<ModelState, ChainError> {
        apply_updates(
            &self.genesis,
            block.header().height,
            parent,
            block.msgs(),
            |h| self.header(h).map(|h| h.height),
        )
    }

    /// What a valid block's body reported (kept for every block, pruned or not).
    ///
    /// # Errors
    /// Store error.
    pub fn summary(&self, hash: &BlockHash) -> Result<Option<BodySummary>, ChainError> {
        self.store.summary(hash)
    }

    /// The prune anchor: the lowest height whose state this chain can rebuild (0: every
    /// height). Bodies are kept above `anchor - (staleness_blocks + 2)`; branches forking
    /// below the anchor are refused.
    #[must_use]
    pub fn anchor(&self) -> u64 {
        self.anchor
    }

    /// Whether this chain deletes old bodies.
    #[must_use]
    pub fn prunes(&self) -> bool {
        self.opts.keep_blocks.is_some()
    }

    /// Number of orphans held.
    #[must_use]
    pub fn orphan_count(&self) -> usize {
        self.orphans.len()
    }

    fn height_of(&self, hash: BlockHash) -> u64 {
        self.header(&hash).map_or(0, |h| h.height)
    }

    fn parent_of(&self, hash: BlockHash) -> Option<BlockHash> {
        self.header(&hash)
            .filter(|h| h.height > 0)
            .map(|h| h.parent)
    }

    /// The last common ancestor of two indexed blocks.
    fn fork_point(&self, mut a: BlockHash, mut b: BlockHash) -> BlockHash {
        while a != b {
            let (ha, hb) = (self.height_of(a), self.height_of(b));
            let step = if ha >= hb { &mut a } else { &mut b };
            match self.parent_of(*step) {
                Some(p) => *step = p,
                None => break,
            }
        }
        a
    }

    /// Blocks from `from` down to (excluding) its ancestor `to`, `from` first.
    fn path_down_to(&self, from: BlockHash, to: BlockHash) -> Vec<BlockHash> {
        let mut out = Vec::new();
        let mut cur = from;
        while cur != to {
            out.push(cur);
            match self.parent_of(cur) {
                Some(p) => cur = p,
                None => break,
            }
        }
        out
    }
}

impl ChainView for Chain {
    fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        Self::header(self, hash)
    }

    fn state(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        self.state_at(hash)
    }

    fn body_keys(&self, hash: &BlockHash) -> Result<Option<Vec<(MsgId, Pseudonym)>>, ChainError> {
        if let Some((_, keys)) = self.recent_keys.get(hash) {
            return Ok(Some(keys.clone()));
        }
        if let Some(b) = self.block(hash)? {
            return Ok(Some(
                b.msgs().iter().map(|m| (m.id(), *m.pseudonym())).collect(),
            ));
        }
        match self.header(hash).map(|h| h.height) {
            Some(height) if height > 0 && height < self.anchor => Err(ChainError::Pruned {
                height,
                anchor: self.anchor,
            }),
            _ => Ok(None),
        }
    }
}

/// Opens (or initialises) the store of `genesis` in `dir`; also returns genesis' work.
pub(crate) fn open_store(dir: &Path, genesis: &Genesis) -> Result<(Store, Work), ChainError> {
    let g_block = genesis.block();
    let g_work = block_work(g_block.header())?;
    let store = Store::open(
        dir,
        GenesisInit {
            block: &g_block,
            work: g_work,
            state: genesis.state(),
            limits: genesis.decode_limits(),
        },
    )?;
    Ok((store, g_work))
}

/// The work a header's target proves.
pub(crate) fn block_work(header: &SealedHeader) -> Result<Work, ChainError> {
    let target = Target::from_compact(header.target)?;
    Ok(Work::from_target(&target))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_can_move_to_the_node_thread() {
        fn send<T: Send>() {}
        send::<Chain>();
        send::<Accepted>();
    }
}
