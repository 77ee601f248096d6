//! Each peer's track record as a stem relay: of the updates this node passed to it, how
//! many came back (on gossip, in a block, or looping back on the stem) before this node's
//! embargo, and how many died there (the embargo found them neither gossiped nor mined). A
//! peer that lost more than a quarter of what it took is passed over when the next hop is
//! chosen.
//!
//! Why: the embargo makes a peer that swallows stems cost latency, but with blocks a
//! second apart and a window of three, an update the embargo publishes 2-4 s after its
//! hop is stale: a swallowed update is a lost one. With 16 swallowing Sybil ids beside two
//! honest nodes, each honest node's stem went to a Sybil most times and the update was
//! never gossiped. Honest relays lose a stem only when it outlives its window on the way;
//! a quarter leaves them room while an attacker that knows the rule can kill at most a
//! quarter of what it is given.
//! Records fade (halved past [`HALVE_AT`] events, forgotten [`RECORD_TTL`] after the last
//! one), so a passed-over peer is tried again later and one bad minute is not a verdict.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use libp2p::PeerId;

/// Swallows before a record can count against a peer: an honest peer's unlucky start
/// (two stems in a row outliving their embargo) is not a verdict.
const MIN_SWALLOWED: u32 = 3;

/// A peer is passed over while `swallowed * SHUN_RATIO > swallowed + returned`.
const SHUN_RATIO: u32 = 4;

/// Both counts halve once their sum reaches this, so the rate follows the recent past.
const HALVE_AT: u32 = 64;

/// A record with no event for this long is forgotten (Dandelion++'s epoch).
const RECORD_TTL: Duration = Duration::from_secs(600);

/// Peers remembered; past it the stalest record makes room.
const MAX_RECORDS: usize = 1024;

#[derive(Debug, Clone, Copy)]
struct Counts {
    returned: u32,
    swallowed: u32,
    last: Instant,
}

/// The records, by peer.
#[derive(Debug, Default)]
pub(super) struct RelayRecord(HashMap<PeerId, Counts>);

impl RelayRecord {
    /// An update passed to `peer` came back (gossip, a block, the stem) before the embargo.
    pub(super) fn returned(&mut self, peer: PeerId, now: Instant) {
        self.event(peer, now, |c| c.returned = c.returned.saturating_add(1));
    }

    /// An update passed to `peer` was neither gossiped nor mined by the embargo.
    pub(super) fn swallowed(&mut self, peer: PeerId, now: Instant) {
        self.event(peer, now, |c| c.swallowed = c.swallowed.saturating_add(1));
    }

    /// Whether the next hop should pass `peer` over.
    pub(super) fn shunned(&self, peer: &PeerId, now: Instant) -> bool {
        self.0.get(peer).is_some_and(|c| {
            now.saturating_duration_since(c.last) < RECORD_TTL
                && c.swallowed >= MIN_SWALLOWED
                && u64::from(c.swallowed) * u64::from(SHUN_RATIO)
                    > u64::from(c.swallowed) + u64::from(c.returned)
        })
    }

    fn event(&mut self, peer: PeerId, now: Instant, bump: impl FnOnce(&mut Counts)) {
        self.0
            .retain(|_, c| now.saturating_duration_since(c.last) < RECORD_TTL);
        if !self.0.contains_key(&peer) && self.0.len() >= MAX_RECORDS {
            let stalest = self.0.iter().min_by_key(|(_, c)| c.last).map(|(p, _)| *p);
            if let Some(p) = stalest {
                self.0.remove(&p);
            }
        }
        let c = self.0.entry(peer).or_insert(Counts {
            returned: 0,
            swallowed: 0,
            last: now,
        });
        bump(c);
        c.last = now;
        if c.returned.saturating_add(c.swallowed) >= HALVE_AT {
            c.returned /= 2;
            c.swallowed /= 2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `n` hops to a fresh record, swallowing one in `every`; whether the peer ends
    /// shunned.
    fn shunned_after(n: u32, every: u32) -> bool {
        let (mut r, peer, t) = (RelayRecord::default(), PeerId::random(), Instant::now());
        for i in 0..n {
            if i % every == 0 {
                r.swallowed(peer, t);
            } else {
                r.returned(peer, t);
            }
        }
        r.shunned(&peer, t)
    }

    #[test]
    fn a_peer_is_passed_over_when_it_swallows_more_than_a_quarter() {
        assert!(shunned_after(200, 1), "swallows everything");
        assert!(shunned_after(200, 2), "swallows half");
        assert!(shunned_after(200, 3), "swallows a third");
        assert!(!shunned_after(200, 5), "swallows a fifth");
        assert!(!shunned_after(200, 20), "an honest relay's few");
    }

    #[test]
    fn a_new_peer_gets_the_benefit_of_the_doubt_and_records_fade() {
        let (mut r, peer, t) = (RelayRecord::default(), PeerId::random(), Instant::now());
        assert!(!r.shunned(&peer, t), "no record");
        r.swallowed(peer, t);
        r.swallowed(peer, t);
        assert!(!r.shunned(&peer, t), "two swallows are not a verdict");
        r.swallowed(peer, t);
        assert!(r.shunned(&peer, t));
        assert!(
            !r.shunned(&peer, t + RECORD_TTL),
            "forgotten after the epoch"
        );
        assert!(!r.shunned(&PeerId::random(), t), "only that peer");
    }

    #[test]
    fn the_records_are_bounded() {
        let (mut r, t) = (RelayRecord::default(), Instant::now());
        let first = PeerId::random();
        r.swallowed(first, t);
        for i in 1..=MAX_RECORDS as u64 {
            r.returned(PeerId::random(), t + Duration::from_millis(i));
        }
        assert_eq!(r.0.len(), MAX_RECORDS);
        assert!(!r.0.contains_key(&first), "the stalest made room");
    }
}
