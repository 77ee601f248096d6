//! Updates that arrive before their base block: held aside by the mempool until the base
//! is one a child of the tip may build on, then offered again through every check.
//!
//! Over a long link (hundreds of ms each way) a peer's update on its new tip often
//! arrives before that tip's block has been rebuilt here; dropped, it has to be fetched
//! again when the next block names it, and the fetches then crowd out the blocks
//! (measured over 300 ms links: most updates ignored, block propagation in seconds). The
//! router parks only an update whose base the chain does not hold (one based on a block
//! it holds is late, not early: a replay, or another branch's). The
//! lot is bounded in count, per relaying peer (a flood from one peer fills only its own
//! share) and in time (parked updates expire after the staleness window plus two
//! blocks); nothing in it is checked, relayed or offered to a block template until it
//! passes the pool's full admission. A compact block may be rebuilt from it (the block's
//! own validation checks every message).

use std::collections::{HashMap, HashSet, VecDeque};

use swarm_chain::{BlockHash, MsgId, UpdateMsg};

use crate::mempool::Origin;

/// Most updates parked at once.
pub const MAX_EARLY: usize = 64;
/// Most updates parked from one relaying peer (or the local worker) at once.
pub const MAX_EARLY_PER_ORIGIN: usize = 8;

struct Parked {
    msg: UpdateMsg,
    origin: Origin,
    /// The tip height after which it is dropped unadmitted.
    expires_after: u64,
}

/// The lot, oldest first.
#[derive(Default)]
pub struct EarlyUpdates {
    parked: VecDeque<Parked>,
    per_origin: HashMap<Origin, usize>,
}

impl std::fmt::Debug for EarlyUpdates {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "EarlyUpdates({} parked)", self.parked.len())
    }
}

impl EarlyUpdates {
    /// Parks `msg` from `origin` at tip height `height`, to expire after `expires_after`.
    /// Returns false (nothing parked) for a message already parked or an origin at its
    /// share; when the lot is full the oldest message of the origin holding the most
    /// leaves.
    pub fn park(&mut self, msg: UpdateMsg, origin: Origin, expires_after: u64) -> bool {
        let id = msg.id();
        if self.parked.iter().any(|p| p.msg.id() == id) {
            return false;
        }
        if self.per_origin.get(&origin).copied().unwrap_or(0) >= MAX_EARLY_PER_ORIGIN {
            return false;
        }
        if self.parked.len() >= MAX_EARLY {
            let heaviest = self
                .per_origin
                .iter()
                .max_by_key(|(_, n)| **n)
                .map(|(o, _)| *o);
            if let Some(victim) = heaviest
                && let Some(at) = self.parked.iter().position(|p| p.origin == victim)
            {
                self.remove_at(at);
            }
        }
        *self.per_origin.entry(origin).or_insert(0) += 1;
        self.parked.push_back(Parked {
            msg,
            origin,
            expires_after,
        });
        true
    }

    /// Removes and returns the parked messages whose base is in `allowed`, oldest first,
    /// and drops those that expired before tip height `height`.
    pub fn take_ready(
        &mut self,
        allowed: &HashSet<BlockHash>,
        height: u64,
    ) -> Vec<(UpdateMsg, Origin)> {
        let mut ready = Vec::new();
        let mut i = 0;
        while i < self.parked.len() {
            let Some(p) = self.parked.get(i) else { break };
            if allowed.contains(&p.msg.base()) {
                if let Some(p) = self.remove_at(i) {
                    ready.push((p.msg, p.origin));
                }
            } else if height > p.expires_after {
                self.remove_at(i);
            } else {
                i += 1;
            }
        }
        ready
    }

    /// The parked message with this id.
    #[must_use]
    pub fn get(&self, id: &MsgId) -> Option<&UpdateMsg> {
        self.parked.iter().map(|p| &p.msg).find(|m| m.id() == *id)
    }

    /// Messages parked.
    #[must_use]
    pub fn len(&self) -> usize {
        self.parked.len()
    }

    /// Whether nothing is parked.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.parked.is_empty()
    }

    fn remove_at(&mut self, at: usize) -> Option<Parked> {
        let p = self.parked.remove(at)?;
        if let Some(n) = self.per_origin.get_mut(&p.origin) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.per_origin.remove(&p.origin);
            }
        }
        Some(p)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use libp2p::PeerId;
    use swarm_chain::update::{UpdateParts, UpdateStats};

    use super::*;

    fn msg(base: BlockHash, samples: u64) -> UpdateMsg {
        let key = crate::worker::fresh_key().unwrap();
        UpdateMsg::sign(
            UpdateParts {
                chain_id: swarm_chain::ChainId::from_bytes([1; 32]),
                base,
                pseudonym: [0; 32],
                update: vec![0.0; 4],
                samples,
                stats: UpdateStats {
                    episodes: 1,
                    mean_return: 0.0,
                    success_rate: 0.0,
                },
                shares: Vec::new(),
            },
            &key,
        )
    }

    #[test]
    fn parks_until_the_base_is_allowed_or_the_window_passes() {
        let (b1, b2) = (
            BlockHash::from_bytes([1; 32]),
            BlockHash::from_bytes([2; 32]),
        );
        let peer = Origin::Peer(PeerId::random());
        let mut lot = EarlyUpdates::default();
        let (m1, m2) = (msg(b1, 1), msg(b2, 2));
        assert!(lot.park(m1.clone(), peer, 10));
        assert!(!lot.park(m1.clone(), peer, 10), "parked once");
        assert!(lot.park(m2.clone(), peer, 12));
        assert_eq!(lot.get(&m2.id()), Some(&m2));
        // b1 becomes a base: m1 comes out; m2 waits.
        let ready = lot.take_ready(&[b1].into_iter().collect(), 5);
        assert_eq!(ready.len(), 1);
        assert_eq!(ready[0].0.id(), m1.id());
        assert_eq!(lot.len(), 1);
        // Past its expiry, m2 goes without being offered.
        assert!(lot.take_ready(&HashSet::new(), 13).is_empty());
        assert!(lot.is_empty());
    }

    #[test]
    fn one_origin_fills_only_its_share_and_a_full_lot_evicts_the_heaviest() {
        let base = BlockHash::from_bytes([3; 32]);
        let flood = Origin::Peer(PeerId::random());
        let mut lot = EarlyUpdates::default();
        for s in 0..20 {
            lot.park(msg(base, s), flood, 100);
        }
        assert_eq!(lot.len(), MAX_EARLY_PER_ORIGIN);
        // Many origins fill the lot; one more evicts from the one holding the most.
        let mut s = 100;
        while lot.len() < MAX_EARLY {
            assert!(lot.park(msg(base, s), Origin::Peer(PeerId::random()), 100));
            s += 1;
        }
        let honest = Origin::Peer(PeerId::random());
        let m = msg(base, 999);
        assert!(lot.park(m.clone(), honest, 100));
        assert_eq!(lot.len(), MAX_EARLY);
        assert_eq!(
            lot.per_origin.get(&flood),
            Some(&(MAX_EARLY_PER_ORIGIN - 1))
        );
        assert!(lot.get(&m.id()).is_some());
    }
}
