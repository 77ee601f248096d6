//! Outstanding compact-block fetches per relaying peer. A relayer that announces blocks
//! and never answers `GetUpdates` holds each fetch until the request timeout (20 s); the
//! cap keeps it to [`MAX_FETCHES_PER_PEER`] of them at a time, so it cannot occupy the
//! block slots other relayers need. An honest relayer rarely has more than one block
//! being rebuilt from it at once; a block refused a slot is ignored (not penalised) and
//! arrives again from another relayer or through sync.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

use libp2p::PeerId;

/// Fetches one relayer may have outstanding at once.
pub const MAX_FETCHES_PER_PEER: usize = 2;

/// The per-peer counters (cheap to clone: one shared map).
#[derive(Debug, Clone, Default)]
pub struct FetchSlots {
    outstanding: Arc<Mutex<HashMap<PeerId, usize>>>,
}

/// One fetch in flight; frees its slot when dropped.
#[derive(Debug)]
pub struct FetchSlot {
    slots: FetchSlots,
    peer: PeerId,
}

impl FetchSlots {
    /// A slot for a fetch from `peer`, unless it already has [`MAX_FETCHES_PER_PEER`].
    #[must_use]
    pub fn try_take(&self, peer: PeerId) -> Option<FetchSlot> {
        let mut map = self
            .outstanding
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let n = map.entry(peer).or_insert(0);
        if *n >= MAX_FETCHES_PER_PEER {
            return None;
        }
        *n += 1;
        Some(FetchSlot {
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

impl Drop for FetchSlot {
    fn drop(&mut self) {
        let mut map = self
            .slots
            .outstanding
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if let Some(n) = map.get_mut(&self.peer) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                map.remove(&self.peer);
            }
        }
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
    }
}
