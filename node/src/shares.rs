//! The node's proof-of-work shares (genesis `limits.shares`): what weighs its updates.
//!
//! Data flow: the hash thread tries every header with `miner` = [`ShareBook::miner`] (the
//! pseudonym the worker's next update will sign with) and hands every hash that meets
//! the share target of its parent to [`ShareBook::record`]; the worker, when it sends an
//! update on base `B`, calls [`ShareBook::take`]: the key to sign with and the shares on
//! `B` or `B`'s parent (rule 6d), and a fresh key for the shares that follow. A share
//! mined for a key that was already taken is worth nothing (its pseudonym is spent) and
//! is dropped. The book is the one piece of state the PPO thread and the hash thread
//! share: a mutex held for a push or a swap, never across hashing or training.

use std::sync::{Mutex, MutexGuard, PoisonError};

use ed25519_dalek::SigningKey;
use swarm_chain::header::SealedHeader;
use swarm_chain::update::Pseudonym;

use crate::NodeError;
use crate::worker::fresh_key;

/// Most shares held for one key: far above what one update may carry, so a long wait for
/// the tip loses nothing that could count, while memory stays bounded (168 B each).
const MAX_HELD: usize = 4096;

/// The key the next update signs with and the shares found for it.
#[derive(Debug)]
pub struct ShareBook {
    inner: Mutex<Held>,
}

#[derive(Debug)]
struct Held {
    key: SigningKey,
    miner: Pseudonym,
    found: Vec<SealedHeader>,
}

impl Held {
    fn fresh() -> Result<Self, NodeError> {
        let key = fresh_key()?;
        let miner = key.verifying_key().to_bytes();
        Ok(Self {
            key,
            miner,
            found: Vec::new(),
        })
    }
}

impl ShareBook {
    /// A book with a fresh key and no shares.
    ///
    /// # Errors
    /// `Io` when the OS RNG fails.
    pub fn new() -> Result<Self, NodeError> {
        Ok(Self {
            inner: Mutex::new(Held::fresh()?),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Held> {
        // A panic elsewhere cannot leave a push or a swap half done: the data is usable.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The pseudonym headers are mined for now.
    #[must_use]
    pub fn miner(&self) -> Pseudonym {
        self.lock().miner
    }

    /// Keeps `share` if it was mined for the current key (up to a bound); whether it did.
    pub fn record(&self, share: SealedHeader) -> bool {
        let mut held = self.lock();
        let keep = share.miner == held.miner && held.found.len() < MAX_HELD;
        if keep {
            held.found.push(share);
        }
        keep
    }

    /// How many shares the current key holds.
    #[cfg(test)]
    fn held(&self) -> usize {
        self.lock().found.len()
    }

    /// The key and the shares an update on `base` carries: those whose parent is `base`
    /// or its parent, in ascending hash order, the `max` lowest hashes when there are
    /// more. Only when there is at least one does the book move on to a fresh key (so an
    /// update that would weigh nothing waits for its first share instead).
    ///
    /// # Errors
    /// `Io` when the OS RNG fails (the book keeps its key and shares).
    pub fn take(
        &self,
        base: &SealedHeader,
        max: usize,
    ) -> Result<Option<(SigningKey, Vec<SealedHeader>)>, NodeError> {
        let mut held = self.lock();
        let grandparent = (base.height > 0).then_some(base.parent);
        let mut shares: Vec<SealedHeader> = held
            .found
            .iter()
            .filter(|s| s.parent == base.hash() || Some(s.parent) == grandparent)
            .copied()
            .collect();
        if shares.is_empty() {
            return Ok(None);
        }
        shares.sort_by_key(|s| s.hash().to_bytes());
        shares.dedup_by_key(|s| s.hash());
        shares.truncate(max);
        let next = Held::fresh()?;
        let spent = std::mem::replace(&mut *held, next);
        Ok(Some((spent.key, shares)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_chain::hash::{BlockHash, ModelRoot, MsgsRoot};
    use swarm_chain::header::{HEADER_VERSION, Header};
    use swarm_consensus::CompactTarget;

    fn header(parent: BlockHash, height: u64, miner: Pseudonym, nonce: u64) -> SealedHeader {
        Header {
            version: HEADER_VERSION,
            height,
            parent,
            timestamp_ms: 1,
            target: CompactTarget(0x207f_ffff),
            msgs_root: MsgsRoot::from_bytes([0; 32]),
            model_root: ModelRoot::from_bytes([0; 32]),
            update_count: 0,
            body_bytes: 0,
            miner,
            nonce,
        }
        .seal()
    }

    #[test]
    fn take_hands_over_the_base_and_parent_shares_and_rotates_the_key() {
        let book = ShareBook::new().unwrap();
        let miner = book.miner();
        let grand = BlockHash::from_bytes([1; 32]);
        let base = header(grand, 5, [0; 32], 0);
        let other = BlockHash::from_bytes([9; 32]);
        for n in 0..4 {
            book.record(header(base.hash(), 6, miner, n));
            book.record(header(grand, 5, miner, 100 + n));
            book.record(header(other, 6, miner, 200 + n));
        }
        // Someone else's share, and a repeat, are not counted.
        book.record(header(base.hash(), 6, [7; 32], 1));
        book.record(header(base.hash(), 6, miner, 0));
        assert_eq!(book.held(), 13);
        let (key, shares) = book.take(&base, 6).unwrap().unwrap();
        assert_eq!(key.verifying_key().to_bytes(), miner);
        assert_eq!(shares.len(), 6);
        assert!(
            shares
                .windows(2)
                .all(|w| w[0].hash().to_bytes() < w[1].hash().to_bytes())
        );
        assert!(
            shares
                .iter()
                .all(|s| s.parent == base.hash() || s.parent == grand)
        );
        // A fresh key, no shares: the next update waits for its own.
        assert_ne!(book.miner(), miner);
        assert_eq!(book.held(), 0);
        assert!(book.take(&base, 6).unwrap().is_none());
        book.record(header(base.hash(), 6, miner, 50));
        assert_eq!(book.held(), 0, "a share for a spent key is dropped");
    }
}
