//! The block store: checked blocks, the block index, the best chain, model states and the
//! tip, in one redb file (`chain.redb`) in the node's data directory.
//!
//! Only `blocktree.rs` writes here, and it writes each accepted block with ONE write transaction
//! ([`Store::commit`]): the block, its index record, its state (if kept), the best-chain
//! height index changes, the dropped states and the tip. redb commits are atomic and
//! durable (copy-on-write B-trees, `Durability::Immediate`), so a kill -9 at any instant
//! leaves the last committed tip with its state; a transaction dropped without commit
//! leaves no trace.
//!
//! States: with Adam a state is ~3 x 280 KB, too much per block. The store keeps the state
//! of every block at a height that is a multiple of the snapshot interval K (default 32,
//! genesis always) plus the current best tip's; any other block's state is rebuilt by
//! replaying at most K - 1 blocks from the nearest kept ancestor (blocktree.rs). Float updates
//! cannot be subtracted back exactly, so a reorg always reloads a kept state and replays.
//!
//! Tables (keys are raw 32-byte hashes):
//! * `index`: hash -> header (168 B) || cumulative work (32 B, big-endian) || seen (u64 LE,
//!   first-seen order, the fork-choice tie-break): every valid block on any branch;
//! * `blocks`: (hash, chunk) -> canonical block encoding, in chunks of < 64 KiB (see
//!   `BLOB_CHUNK`);
//! * `best`: height -> hash of the best chain;
//! * `states`: (hash, chunk) -> canonical `ModelState` encoding (snapshots and the tip);
//! * `invalid`: hash -> reason: headers that broke a rule (never a `Mutated` copy);
//! * `summaries`: hash -> the body's [`BodySummary`] (36 B): every block, never pruned;
//! * `meta`: `genesis`, `tip`, `format`, `anchor`.
//!
//! Pruning (blocktree.rs decides what): a commit may also delete old bodies and states and
//! move the `anchor`, the lowest height from which the chain can still rebuild states
//! and validate. Index records, `best` and summaries stay for every block, so headers,
//! work, fork choice and the learning curve survive; the anchor is written in the same
//! transaction as the deletions, so a crash never leaves it out of step with them.

use std::path::Path;

use redb::{Database, ReadableDatabase, ReadableTable, ReadableTableMetadata, TableDefinition};
use swarm_consensus::work::Work;

use crate::ChainError;
use crate::block::{Block, Checked, Unchecked};
use crate::encode::{Decode, DecodeLimits, Encode};
use crate::hash::BlockHash;
use crate::header::{HEADER_LEN, SealedHeader};
use crate::state::ModelState;
use crate::summary::BodySummary;

const INDEX: TableDefinition<'_, &[u8; 32], &[u8]> = TableDefinition::new("index");
const BLOCKS: BlobTable = TableDefinition::new("blocks");
const BEST: TableDefinition<'_, u64, &[u8; 32]> = TableDefinition::new("best");
const STATES: BlobTable = TableDefinition::new("states");
const INVALID: TableDefinition<'_, &[u8; 32], &str> = TableDefinition::new("invalid");
const META: TableDefinition<'_, &str, &[u8]> = TableDefinition::new("meta");
const SUMMARIES: TableDefinition<'_, &[u8; 32], &[u8]> = TableDefinition::new("summaries");

/// Store layout version, checked on open. Format 1 (no `summaries`) is upgraded in place.
const FORMAT: u32 = 2;
/// The database file inside the data directory.
pub const DB_FILE: &str = "chain.redb";
/// redb's page cache, in bytes. redb's own default is 1 GiB, a ceiling the node reached:
/// every block written (~0.9 MB on the devnet) stayed cached, and a devnet node's RSS grew
/// to ~1.2 GB in 12 minutes. The reads that matter are the table trees' interior pages
/// and the last few blocks (their bodies' keys for the replay window, the states of a
/// replay, what sync serves); 64 MiB holds those many times over.
pub const CACHE_BYTES: usize = 64 * 1024 * 1024;

const RECORD_LEN: usize = HEADER_LEN + 32 + 8;

macro_rules! from_redb {
    ($($t:ty),*) => {$(
        impl From<$t> for ChainError {
            fn from(e: $t) -> Self {
                Self::Store(redb::Error::from(e))
            }
        }
    )*};
}
from_redb!(
    redb::DatabaseError,
    redb::TransactionError,
    redb::TableError,
    redb::StorageError,
    redb::CommitError
);

/// What the index knows about a valid block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexRecord {
    /// The block's header (height and parent live here).
    pub header: SealedHeader,
    /// Cumulative work from genesis through this block.
    pub work: Work,
    /// Arrival order (0 = genesis): on equal work the earlier-seen block wins.
    pub seen: u64,
}

impl IndexRecord {
    fn to_bytes(self) -> [u8; RECORD_LEN] {
        let mut out = [0u8; RECORD_LEN];
        let (h, rest) = out.split_at_mut(HEADER_LEN);
        h.copy_from_slice(&self.header.to_bytes());
        let (w, s) = rest.split_at_mut(32);
        w.copy_from_slice(&self.work.to_be_bytes());
        s.copy_from_slice(&self.seen.to_le_bytes());
        out
    }

    fn from_bytes(bytes: &[u8]) -> Result<Self, ChainError> {
        let corrupt = || ChainError::StoreCorrupt(format!("index record of {} bytes", bytes.len()));
        if bytes.len() != RECORD_LEN {
            return Err(corrupt());
        }
        let (h, rest) = bytes.split_at(HEADER_LEN);
        let (w, s) = rest.split_at(32);
        let header = SealedHeader::from_bytes(h)?;
        let work = Work::from_be_bytes(w.try_into().map_err(|_| corrupt())?);
        let seen = u64::from_le_bytes(s.try_into().map_err(|_| corrupt())?);
        Ok(Self { header, work, seen })
    }
}

/// Changes to the best-chain height index in a commit.
#[derive(Debug, Clone, Default)]
pub struct BestChange {
    /// Remove every best-chain entry above this height (the fork point on a reorg).
    pub truncate_above: u64,
    /// Then set these `height -> hash` entries (the newly connected blocks).
    pub connect: Vec<(u64, BlockHash)>,
    /// The new tip.
    pub tip: BlockHash,
}

/// Everything one accepted block changes, written in one transaction.
#[derive(Debug, Default)]
pub struct Commit<'a> {
    /// The new block and its index record (absent for a commit that only moves states).
    pub block: Option<(&'a Block<Checked>, IndexRecord)>,
    /// States to keep, by block hash (the new tip's, snapshots).
    pub put_states: Vec<(BlockHash, &'a ModelState)>,
    /// States no longer kept (the previous tip's, when it is not a snapshot).
    pub drop_states: Vec<BlockHash>,
    /// Best-chain change, if the tip moves.
    pub best: Option<BestChange>,
    /// Bodies and states to delete below a new prune floor.
    pub prune: Option<Prune>,
}

/// What a commit prunes.
#[derive(Debug, Clone, Default)]
pub struct Prune {
    /// The new anchor: the lowest height whose states the chain can still rebuild.
    pub anchor: u64,
    /// Blocks whose bodies go.
    pub bodies: Vec<BlockHash>,
    /// Blocks whose kept states go.
    pub states: Vec<BlockHash>,
}

/// The block store (see the module docs).
#[derive(Debug)]
pub struct Store {
    db: Database,
    limits: DecodeLimits,
    n_params: usize,
    genesis: BlockHash,
}

/// The genesis data a fresh store is initialised with.
#[derive(Debug, Clone, Copy)]
pub struct GenesisInit<'a> {
    /// The genesis block (checked by construction from genesis.json).
    pub block: &'a Block<Checked>,
    /// Its work (from its target).
    pub work: Work,
    /// The genesis model state.
    pub state: &'a ModelState,
    /// Decoding limits for reading back blocks.
    pub limits: DecodeLimits,
}

impl Store {
    /// Opens (or creates) the store in `dir`. A fresh store gets the genesis block, its
    /// state and tip in one transaction; an existing one must belong to this genesis.
    ///
    /// # Errors
    /// `WrongGenesis` naming both hashes, `StoreFormat`, or a database error.
    pub fn open(dir: &Path, genesis: GenesisInit<'_>) -> Result<Self, ChainError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| ChainError::StoreIo(format!("creating {}: {e}", dir.display())))?;
        let db = redb::Builder::new()
            .set_cache_size(CACHE_BYTES)
            .create(dir.join(DB_FILE))?;
        let store = Self {
            db,
            limits: genesis.limits,
            n_params: genesis.state.params().len(),
            genesis: genesis.block.hash(),
        };
        let stored = {
            let rtx = store.db.begin_read()?;
            match rtx.open_table(META) {
                Ok(meta) => meta.get("genesis")?.map(|g| g.value().to_vec()),
                Err(redb::TableError::TableDoesNotExist(_)) => None,
                Err(e) => return Err(e.into()),
            }
        };
        match stored {
            None => store.init(genesis)?,
            Some(bytes) => {
                let got = hash_from(&bytes)?;
                if got != store.genesis {
                    return Err(ChainError::WrongGenesis {
                        got,
                        expected: store.genesis,
                    });
                }
                let mut format = store.meta_u32("format")?;
                if format == Some(1) {
                    store.upgrade_from_1()?;
                    format = store.meta_u32("format")?;
                }
                if format != Some(FORMAT) {
                    return Err(ChainError::StoreCorrupt(format!(
                        "store format {format:?}, expected {FORMAT}"
                    )));
                }
            }
        }
        Ok(store)
    }

    fn init(&self, g: GenesisInit<'_>) -> Result<(), ChainError> {
        let hash = g.block.hash();
        let record = IndexRecord {
            header: *g.block.header(),
            work: g.work,
            seen: 0,
        };
        let tx = self.db.begin_write()?;
        {
            tx.open_table(INDEX)?
                .insert(hash.as_bytes(), record.to_bytes().as_slice())?;
            put_blob(&mut tx.open_table(BLOCKS)?, &hash, &g.block.encode())?;
            tx.open_table(BEST)?.insert(0, hash.as_bytes())?;
            put_blob(&mut tx.open_table(STATES)?, &hash, &g.state.encode())?;
            tx.open_table(INVALID)?;
            tx.open_table(SUMMARIES)?.insert(
                hash.as_bytes(),
                BodySummary::of(g.block).to_bytes().as_slice(),
            )?;
            let mut meta = tx.open_table(META)?;
            meta.insert("genesis", hash.as_bytes().as_slice())?;
            meta.insert("tip", hash.as_bytes().as_slice())?;
            meta.insert("format", FORMAT.to_le_bytes().as_slice())?;
        }
        tx.commit()?;
        Ok(())
    }

    /// Format 1 had no summaries: computes them from the stored bodies (all of them: that
    /// format never pruned), in one transaction with the new format number.
    fn upgrade_from_1(&self) -> Result<(), ChainError> {
        let tx = self.db.begin_write()?;
        {
            let blocks = tx.open_table(BLOCKS)?;
            let mut summaries = tx.open_table(SUMMARIES)?;
            let index = tx.open_table(INDEX)?;
            for row in index.iter()? {
                let (k, _) = row?;
                let hash = BlockHash::from_bytes(*k.value());
                let Some(bytes) = get_blob(&blocks, &hash)? else {
                    continue;
                };
                let block = Block::<Unchecked>::decode(&bytes, &self.limits)?.assume_checked();
                summaries.insert(
                    hash.as_bytes(),
                    BodySummary::of(&block).to_bytes().as_slice(),
                )?;
            }
            tx.open_table(META)?
                .insert("format", FORMAT.to_le_bytes().as_slice())?;
        }
        tx.commit()?;
        Ok(())
    }

    /// The prune anchor (0: nothing pruned).
    ///
    /// # Errors
    /// Database error or a corrupt value.
    pub fn anchor(&self) -> Result<u64, ChainError> {
        let rtx = self.db.begin_read()?;
        let meta = rtx.open_table(META)?;
        let Some(v) = meta.get("anchor")? else {
            return Ok(0);
        };
        let b: [u8; 8] = v
            .value()
            .try_into()
            .map_err(|_| ChainError::StoreCorrupt("meta anchor".into()))?;
        Ok(u64::from_le_bytes(b))
    }

    /// The body summary of a valid block.
    ///
    /// # Errors
    /// Database error or a corrupt value.
    pub fn summary(&self, hash: &BlockHash) -> Result<Option<BodySummary>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(SUMMARIES)?;
        t.get(hash.as_bytes())?
            .map(|v| BodySummary::from_bytes(v.value()))
            .transpose()
    }

    /// The genesis hash this store belongs to.
    #[must_use]
    pub fn genesis(&self) -> BlockHash {
        self.genesis
    }

    /// The committed tip.
    ///
    /// # Errors
    /// Database error or a missing tip.
    pub fn tip(&self) -> Result<BlockHash, ChainError> {
        let rtx = self.db.begin_read()?;
        let meta = rtx.open_table(META)?;
        let tip = meta
            .get("tip")?
            .ok_or_else(|| ChainError::StoreCorrupt("no tip".into()))?;
        hash_from(tip.value())
    }

    fn meta_u32(&self, key: &str) -> Result<Option<u32>, ChainError> {
        let rtx = self.db.begin_read()?;
        let meta = rtx.open_table(META)?;
        let Some(v) = meta.get(key)? else {
            return Ok(None);
        };
        let b: [u8; 4] = v
            .value()
            .try_into()
            .map_err(|_| ChainError::StoreCorrupt(format!("meta {key}")))?;
        Ok(Some(u32::from_le_bytes(b)))
    }

    /// Every index record (what `Chain::open` loads into memory), in no particular order.
    ///
    /// # Errors
    /// Database error or a corrupt record.
    pub fn load_index(&self) -> Result<Vec<IndexRecord>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(INDEX)?;
        let mut out = Vec::with_capacity(usize::try_from(t.len()?).unwrap_or(0));
        for row in t.iter()? {
            let (k, v) = row?;
            let rec = IndexRecord::from_bytes(v.value())?;
            if rec.header.hash().as_bytes() != k.value() {
                return Err(ChainError::StoreCorrupt(format!(
                    "index key {} holds header {}",
                    hex::encode(k.value()),
                    rec.header.hash()
                )));
            }
            out.push(rec);
        }
        Ok(out)
    }

    /// The index record of a valid block.
    ///
    /// # Errors
    /// Database error or a corrupt record.
    pub fn record(&self, hash: &BlockHash) -> Result<Option<IndexRecord>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(INDEX)?;
        t.get(hash.as_bytes())?
            .map(|v| IndexRecord::from_bytes(v.value()))
            .transpose()
    }

    /// The stored block.
    ///
    /// # Errors
    /// Database error, or stored bytes that no longer decode.
    pub fn block(&self, hash: &BlockHash) -> Result<Option<Block<Checked>>, ChainError> {
        let rtx = self.db.begin_read()?;
        let Some(bytes) = get_blob(&rtx.open_table(BLOCKS)?, hash)? else {
            return Ok(None);
        };
        let block = Block::<Unchecked>::decode(&bytes, &self.limits)?;
        if block.hash() != *hash {
            return Err(ChainError::StoreCorrupt(format!(
                "block {hash} holds {}",
                block.hash()
            )));
        }
        // It was validated before it was stored.
        Ok(Some(block.assume_checked()))
    }

    /// Raw encoded bytes of a stored block (for serving peers without re-encoding).
    ///
    /// # Errors
    /// Database error.
    pub fn block_bytes(&self, hash: &BlockHash) -> Result<Option<Vec<u8>>, ChainError> {
        let rtx = self.db.begin_read()?;
        get_blob(&rtx.open_table(BLOCKS)?, hash)
    }

    /// The best-chain block at `height`.
    ///
    /// # Errors
    /// Database error.
    pub fn best_at(&self, height: u64) -> Result<Option<BlockHash>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(BEST)?;
        Ok(t.get(height)?.map(|v| BlockHash::from_bytes(*v.value())))
    }

    /// Best-chain hashes for heights `from..=to` (clipped to the chain).
    ///
    /// # Errors
    /// Database error.
    pub fn best_range(&self, from: u64, to: u64) -> Result<Vec<BlockHash>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(BEST)?;
        let mut out = Vec::new();
        for row in t.range(from..=to)? {
            let (_, v) = row?;
            out.push(BlockHash::from_bytes(*v.value()));
        }
        Ok(out)
    }

    /// The kept state of `hash` (snapshot or tip), if any.
    ///
    /// # Errors
    /// Database error or bytes that do not decode.
    pub fn state(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        let rtx = self.db.begin_read()?;
        get_blob(&rtx.open_table(STATES)?, hash)?
            .map(|b| ModelState::decode(&b, self.n_params))
            .transpose()
    }

    /// Whether a state is kept for `hash`.
    ///
    /// # Errors
    /// Database error.
    pub fn has_state(&self, hash: &BlockHash) -> Result<bool, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(STATES)?;
        Ok(t.get((hash.as_bytes(), 0))?.is_some())
    }

    /// Why `hash` was marked invalid, if it was.
    ///
    /// # Errors
    /// Database error.
    pub fn invalid_reason(&self, hash: &BlockHash) -> Result<Option<String>, ChainError> {
        let rtx = self.db.begin_read()?;
        let t = rtx.open_table(INVALID)?;
        Ok(t.get(hash.as_bytes())?.map(|v| v.value().to_owned()))
    }

    /// Persists an invalid mark (its own transaction: nothing else changes).
    ///
    /// # Errors
    /// Database error.
    pub fn mark_invalid(&self, hash: &BlockHash, reason: &str) -> Result<(), ChainError> {
        let tx = self.db.begin_write()?;
        tx.open_table(INVALID)?.insert(hash.as_bytes(), reason)?;
        tx.commit()?;
        Ok(())
    }

    /// Writes `c` in one transaction (see the module docs).
    ///
    /// # Errors
    /// Database error; then nothing of `c` is stored.
    pub fn commit(&self, c: &Commit<'_>) -> Result<(), ChainError> {
        let tx = self.db.begin_write()?;
        Self::write(&tx, c)?;
        tx.commit()?;
        Ok(())
    }

    /// Writes a checked snapshot (snapshot.rs) into a store holding only genesis, in one
    /// transaction: every header's index record and best-chain entry, the window's bodies
    /// and summaries, the anchor's state, the tip and the anchor (the last header).
    ///
    /// # Errors
    /// Database error; then nothing is stored.
    pub fn commit_snapshot(
        &self,
        records: &[IndexRecord],
        bodies: &[Block<Checked>],
        state: &ModelState,
    ) -> Result<(), ChainError> {
        let Some(anchor) = records.last() else {
            return Ok(());
        };
        let anchor_hash = anchor.header.hash();
        let tx = self.db.begin_write()?;
        {
            let mut index = tx.open_table(INDEX)?;
            let mut best = tx.open_table(BEST)?;
            for r in records {
                let hash = r.header.hash();
                index.insert(hash.as_bytes(), r.to_bytes().as_slice())?;
                best.insert(r.header.height, hash.as_bytes())?;
            }
            let mut blocks = tx.open_table(BLOCKS)?;
            let mut summaries = tx.open_table(SUMMARIES)?;
            for b in bodies {
                let hash = b.hash();
                put_blob(&mut blocks, &hash, &b.encode())?;
                summaries.insert(hash.as_bytes(), BodySummary::of(b).to_bytes().as_slice())?;
            }
            put_blob(&mut tx.open_table(STATES)?, &anchor_hash, &state.encode())?;
            let mut meta = tx.open_table(META)?;
            meta.insert("tip", anchor_hash.as_bytes().as_slice())?;
            meta.insert("anchor", anchor.header.height.to_le_bytes().as_slice())?;
        }
        tx.commit()?;
        Ok(())
    }

    /// Runs the writes of `c` in a transaction and drops it without committing: what a
    /// crash between the writes and the commit leaves behind (crash-safety tests).
    ///
    /// # Errors
    /// Database error.
    #[doc(hidden)]
    pub fn write_then_crash(&self, c: &Commit<'_>) -> Result<(), ChainError> {
        let tx = self.db.begin_write()?;
        Self::write(&tx, c)?;
        drop(tx);
        Ok(())
    }

    fn write(tx: &redb::WriteTransaction, c: &Commit<'_>) -> Result<(), ChainError> {
        if let Some((block, record)) = &c.block {
            let hash = block.hash();
            tx.open_table(INDEX)?
                .insert(hash.as_bytes(), record.to_bytes().as_slice())?;
            put_blob(&mut tx.open_table(BLOCKS)?, &hash, &block.encode())?;
            tx.open_table(SUMMARIES)?.insert(
                hash.as_bytes(),
                BodySummary::of(block).to_bytes().as_slice(),
            )?;
        }
        {
            let mut states = tx.open_table(STATES)?;
            for h in &c.drop_states {
                delete_blob(&mut states, h)?;
            }
            if let Some(p) = &c.prune {
                for h in &p.states {
                    delete_blob(&mut states, h)?;
                }
            }
            for (h, s) in &c.put_states {
                put_blob(&mut states, h, &s.encode())?;
            }
        }
        if let Some(best) = &c.best {
            let mut t = tx.open_table(BEST)?;
            let above = best.truncate_above.saturating_add(1);
            t.retain_in(above.., |_, _| false)?;
            for (height, hash) in &best.connect {
                t.insert(height, hash.as_bytes())?;
            }
            tx.open_table(META)?
                .insert("tip", best.tip.as_bytes().as_slice())?;
        }
        if let Some(p) = &c.prune {
            let mut blocks = tx.open_table(BLOCKS)?;
            for h in &p.bodies {
                delete_blob(&mut blocks, h)?;
            }
            tx.open_table(META)?
                .insert("anchor", p.anchor.to_le_bytes().as_slice())?;
        }
        Ok(())
    }
}

/// Large values (a block ~2.3 MB, an Adam state ~0.85 MB) are stored as rows of at most
/// this many bytes, keyed by `(hash, chunk index)`. redb gives each page a power-of-two
/// size, so a single 2.3 MB value would occupy (and write) 4 MB; chunks that fit a 64 KiB
/// page waste almost nothing.
const BLOB_CHUNK: usize = 64 * 1024 - 512;

type BlobTable = TableDefinition<'static, (&'static [u8; 32], u32), &'static [u8]>;

fn put_blob(
    t: &mut redb::Table<'_, (&'static [u8; 32], u32), &'static [u8]>,
    hash: &BlockHash,
    bytes: &[u8],
) -> Result<(), ChainError> {
    delete_blob(t, hash)?;
    for (i, chunk) in bytes.chunks(BLOB_CHUNK).enumerate() {
        let i = u32::try_from(i)
            .map_err(|_| ChainError::StoreCorrupt(format!("value of {} bytes", bytes.len())))?;
        t.insert((hash.as_bytes(), i), chunk)?;
    }
    Ok(())
}

fn delete_blob(
    t: &mut redb::Table<'_, (&'static [u8; 32], u32), &'static [u8]>,
    hash: &BlockHash,
) -> Result<(), ChainError> {
    t.retain_in(
        (hash.as_bytes(), 0)..=(hash.as_bytes(), u32::MAX),
        |_, _| false,
    )?;
    Ok(())
}

fn get_blob(
    t: &impl ReadableTable<(&'static [u8; 32], u32), &'static [u8]>,
    hash: &BlockHash,
) -> Result<Option<Vec<u8>>, ChainError> {
    let mut out = Vec::new();
    let mut chunks = 0u32;
    for row in t.range((hash.as_bytes(), 0)..=(hash.as_bytes(), u32::MAX))? {
        let (k, v) = row?;
        if k.value().1 != chunks {
            return Err(ChainError::StoreCorrupt(format!(
                "{hash}: chunk {chunks} missing"
            )));
        }
        chunks = chunks.saturating_add(1);
        out.extend_from_slice(v.value());
    }
    Ok((chunks > 0).then_some(out))
}

fn hash_from(bytes: &[u8]) -> Result<BlockHash, ChainError> {
    let b: [u8; 32] = bytes
        .try_into()
        .map_err(|_| ChainError::StoreCorrupt(format!("hash of {} bytes", bytes.len())))?;
    Ok(BlockHash::from_bytes(b))
}
