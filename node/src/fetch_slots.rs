//! Outstanding compact-block fetches per relaying peer. A relayer that announces blocks
//! and never answers `GetUpdates` holds each fetch until the request timeout (20 s); the
//! cap keeps it to [`MAX_FETCHES_PER_PEER`] of them at a time, and
//! [`MAX_WAITING_PER_PEER`] more rebuilds waiting for one, so it cannot occupy the block
//! slots other relayers need. Over a short link an honest relayer rarely has more than
//! one block being rebuilt from it at once; over a long one (300 ms each way) fetches take
//! a round trip or more and its blocks keep coming, so a rebuild waits a little for a
//! slot (and for the updates to arrive by gossip meanwhile) before it gives up; a block
//! refused is ignored (not penalised) and arrives through sync.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

use libp2p::PeerId;

/// Fetches one relayer may have outstanding at once.
pub const MAX_FETCHES_PER_PEER: usize = 2;
/// Rebuilds that may wait for one relayer's slot at once (over a long link a relayer's
/// fetches take a round trip each while its blocks keep coming).
pub const MAX_WAITING_PER_PEER: usize = 2;

/// The per-peer counters (cheap to clone: shared maps).
#[derive(Debug, Clone, Default)]
pub struct FetchSlots {
    outstanding: Arc<Mutex<HashMap<PeerId, usize>>>,
    waiting: Arc<Mutex<HashMap<PeerId, usize>>>,
}

/// One fetch in flight; frees its slot when dropped.
#[derive(Debug)]
pub struct FetchSlot {
    slots: FetchSlots,
    peer: PeerId,
}

/// One rebuild waiting for a slot; leaves the queue when dropped.
#[derive(Debug)]
pub struct Waiting {
    slots: FetchSlots,
    peer: PeerId,
}

impl FetchSlots {
    /// A slot for a fetch from `peer`, unless it already has [`MAX_FETCHES_PER_PEER`].
    #[must_use]
    pub fn try_take(&self, peer: PeerId) -> Option<FetchSlot> {
        acquire(&self.outstanding, peer, MAX_FETCHES_PER_PEER).then(|| FetchSlot {
            slots: self.clone(),
            peer,
        })
    }

    /// A place among `peer`'s waiters, unless it already has [`MAX_WAITING_PER_PEER`].
    #[must_use]
    pub fn try_wait(&self, peer: PeerId) -> Option<Waiting> {
        acquire(&self.waiting, peer, MAX_WAITING_PER_PEER).then(|| Waiting {
            slots: self.clone(),
            peer,
        })
    }

    /// Fetches outstanding from `peer`.
    #[must_use]
    pub fn outstanding(&self, peer: &PeerId) -> usize {
        self.outstanding
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(peer)
            .copied()
            .unwrap_or(0)
    }
}

/// Counts one more for `peer` unless it already has `max`.
fn acquire(map: &Mutex<HashMap<PeerId, usize>>, peer: PeerId, max: usize) -> bool {
    let mut map = map.lock().unwrap_or_else(PoisonError::into_inner);
    let n = map.entry(peer).or_insert(0);
    if *n >= max {
        return false;
    }
    *n += 1;
    true
}

fn release(map: &Mutex<HashMap<PeerId, usize>>, peer: &PeerId) {
    let mut map = map.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(n) = map.get_mut(peer) {
        *n = n.saturating_sub(1);
        if *n == 0 {
            map.remove(peer);
        }
    }
}

impl Drop for FetchSlot {
    fn drop(&mut self) {
        release(&self.slots.outstanding, &self.peer);
    }
}

impl Drop for Waiting {
    fn drop(&mut self) {
        release(&self.slots.waiting, &self.peer);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caps_each_peer_and_frees_on_drop() {
        let slots = FetchSlots::default();
        let (a, b) = (PeerId::random(), PeerId::random());
        let s1 = slots.try_take(a).expect("first");
        let _s2 = slots.try_take(a).expect("second");
        assert!(
            slots.try_take(a).is_none(),
            "a third from one peer is refused"
        );
        assert!(
            slots.try_take(b).is_some(),
            "another peer has its own slots"
        );
        drop(s1);
        assert_eq!(slots.outstanding(&a), 1);
        assert!(slots.try_take(a).is_some());
        let w1 = slots.try_wait(a).expect("first waiter");
        let _w2 = slots.try_wait(a).expect("second waiter");
        assert!(slots.try_wait(a).is_none(), "a third waiter is refused");
        drop(w1);
        assert!(slots.try_wait(a).is_some());
    }
}
