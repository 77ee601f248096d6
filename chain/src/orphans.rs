//! The orphan pool: blocks whose parent this node does not have yet, held in memory (never in
//! the store) until the parent arrives, indexed by parent hash.
//!
//! Sits in front of `blocktree.rs`: `Chain::accept_block` parks a block here when its parent is
//! unknown and, after connecting a block, takes the orphans waiting on it. The pool is
//! bounded by count and by bytes (a peer can send any number of blocks that claim unknown
//! parents); when full, the oldest arrival is evicted first. Orphans are unvalidated, so
//! nothing here is trusted beyond the hashes used as keys.

use std::collections::{BTreeMap, HashMap};

use crate::hash::BlockHash;

/// Default bounds: enough for a sync burst, small enough to ignore as an attack surface.
pub const DEFAULT_MAX_ORPHANS: usize = 256;
/// Default byte bound (a block is at most a few MB).
pub const DEFAULT_MAX_ORPHAN_BYTES: usize = 64 * 1024 * 1024;

#[derive(Debug)]
struct Entry<B> {
    parent: BlockHash,
    bytes: usize,
    seq: u64,
    block: B,
}

/// A bounded pool of parentless blocks of type `B`.
#[derive(Debug)]
pub struct OrphanPool<B> {
    max_count: usize,
    max_bytes: usize,
    bytes: usize,
    next_seq: u64,
    by_hash: HashMap<BlockHash, Entry<B>>,
    by_parent: HashMap<BlockHash, Vec<BlockHash>>,
    by_age: BTreeMap<u64, BlockHash>,
}

impl<B> OrphanPool<B> {
    /// An empty pool holding at most `max_count` blocks and `max_bytes` bytes.
    #[must_use]
    pub fn new(max_count: usize, max_bytes: usize) -> Self {
        Self {
            max_count,
            max_bytes,
            bytes: 0,
            next_seq: 0,
            by_hash: HashMap::new(),
            by_parent: HashMap::new(),
            by_age: BTreeMap::new(),
        }
    }

    /// Number of orphans held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.by_hash.len()
    }

    /// True when no orphan is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.by_hash.is_empty()
    }

    /// Total encoded bytes held.
    #[must_use]
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Whether the block `hash` is held.
    #[must_use]
    pub fn contains(&self, hash: &BlockHash) -> bool {
        self.by_hash.contains_key(hash)
    }

    /// Adds `block` (named `hash`, child of `parent`, `bytes` long). Returns false (and drops
    /// it) if it is already held or alone exceeds the byte bound; otherwise evicts the oldest
    /// orphans until both bounds hold.
    pub fn insert(&mut self, hash: BlockHash, parent: BlockHash, bytes: usize, block: B) -> bool {
        if self.by_hash.contains_key(&hash) || bytes > self.max_bytes || self.max_count == 0 {
            return false;
        }
        while self.by_hash.len() >= self.max_count
            || self.bytes.saturating_add(bytes) > self.max_bytes
        {
            let Some((_, oldest)) = self.by_age.pop_first() else {
                break;
            };
            self.remove(&oldest);
        }
        let seq = self.next_seq;
        self.next_seq = self.next_seq.saturating_add(1);
        self.bytes = self.bytes.saturating_add(bytes);
        self.by_age.insert(seq, hash);
        self.by_parent.entry(parent).or_default().push(hash);
        self.by_hash.insert(
            hash,
            Entry {
                parent,
                bytes,
                seq,
                block,
            },
        );
        true
    }

    /// Removes and returns the orphans whose parent is `parent`, oldest first.
    pub fn take_children(&mut self, parent: &BlockHash) -> Vec<(BlockHash, B)> {
        let Some(children) = self.by_parent.remove(parent) else {
            return Vec::new();
        };
        children
            .into_iter()
            .filter_map(|h| {
                let e = self.by_hash.remove(&h)?;
                self.by_age.remove(&e.seq);
                self.bytes = self.bytes.saturating_sub(e.bytes);
                Some((h, e.block))
            })
            .collect()
    }

    /// The missing ancestor at the bottom of the orphan chain containing `hash` (what to ask
    /// a peer for). For a block not in the pool, `hash` itself.
    #[must_use]
    pub fn missing_root(&self, hash: &BlockHash) -> BlockHash {
        let mut cur = *hash;
        // Bounded by the pool size, so a parent cycle (impossible with real hashes) ends.
        for _ in 0..=self.by_hash.len() {
            match self.by_hash.get(&cur) {
                Some(e) => cur = e.parent,
                None => break,
            }
        }
        cur
    }

    fn remove(&mut self, hash: &BlockHash) {
        let Some(e) = self.by_hash.remove(hash) else {
            return;
        };
        self.by_age.remove(&e.seq);
        self.bytes = self.bytes.saturating_sub(e.bytes);
        if let Some(siblings) = self.by_parent.get_mut(&e.parent) {
            siblings.retain(|h| h != hash);
            if siblings.is_empty() {
                self.by_parent.remove(&e.parent);
            }
        }
    }
}

impl<B> Default for OrphanPool<B> {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_ORPHANS, DEFAULT_MAX_ORPHAN_BYTES)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::indexing_slicing)]
mod tests {
    use super::*;

    fn h(n: u8) -> BlockHash {
        BlockHash::from_bytes([n; 32])
    }

    #[test]
    fn children_come_back_by_parent_in_arrival_order() {
        let mut p = OrphanPool::new(10, 1000);
        assert!(p.insert(h(2), h(1), 10, "b"));
        assert!(p.insert(h(3), h(1), 10, "c"));
        assert!(p.insert(h(4), h(2), 10, "d"));
        assert!(!p.insert(h(4), h(2), 10, "d again"));
        assert_eq!(p.missing_root(&h(4)), h(1));
        let kids = p.take_children(&h(1));
        assert_eq!(kids, vec![(h(2), "b"), (h(3), "c")]);
        assert_eq!(p.len(), 1);
        assert_eq!(p.bytes(), 10);
        assert_eq!(p.take_children(&h(2)), vec![(h(4), "d")]);
        assert!(p.is_empty());
        assert_eq!(p.bytes(), 0);
    }

    #[test]
    fn bounds_evict_the_oldest() {
        let mut p = OrphanPool::new(2, 100);
        p.insert(h(1), h(0), 10, 1);
        p.insert(h(2), h(0), 10, 2);
        p.insert(h(3), h(9), 10, 3);
        assert!(!p.contains(&h(1)));
        assert!(p.contains(&h(2)) && p.contains(&h(3)));
        // Byte bound: a 95-byte block pushes out everything older.
        p.insert(h(4), h(9), 95, 4);
        assert_eq!(p.len(), 1);
        assert_eq!(p.bytes(), 95);
        assert!(!p.insert(h(5), h(9), 101, 5), "larger than the whole pool");
        assert_eq!(p.take_children(&h(0)), vec![]);
        assert_eq!(p.take_children(&h(9)), vec![(h(4), 4)]);
    }
}
