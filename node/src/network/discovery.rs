//! When the event loop walks the Kademlia DHT for more peers. A node that knows only its
//! bootstrap peers (a star: every node bootstrapped from one address) learns the others
//! from the DHT: identify tells each side the other's listen addresses and that it speaks
//! this chain's kad protocol, kad keeps them in its routing table, and a lookup of a
//! random key returns peers close to it, which the loop dials while it has fewer than
//! `target_peers` connections.

use std::time::{Duration, Instant};

/// Between walks while the node has fewer peers than it wants.
const HUNGRY_EVERY: Duration = Duration::from_secs(1);
/// Between walks once it has enough: the routing table stays fresh.
const FED_EVERY: Duration = Duration::from_secs(30);

/// The walk schedule.
#[derive(Debug)]
pub(crate) struct Discovery {
    target_peers: usize,
    next_walk: Instant,
}

impl Discovery {
    pub(crate) fn new(target_peers: usize, now: Instant) -> Self {
        Self {
            target_peers,
            next_walk: now,
        }
    }

    /// Whether a walk is due now with `connected` peers; if so, schedules the next one.
    /// Never with a target of 0: such a node only keeps the connections it is given.
    pub(crate) fn walk_due(&mut self, now: Instant, connected: usize) -> bool {
        if self.target_peers == 0 || now < self.next_walk {
            return false;
        }
        let every = if self.wants_peers(connected) {
            HUNGRY_EVERY
        } else {
            FED_EVERY
        };
        self.next_walk = now + every;
        true
    }

    /// Whether a node with `connected` peers should dial one it has just learned of.
    pub(crate) fn wants_peers(&self, connected: usize) -> bool {
        connected < self.target_peers
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walks_often_while_hungry_and_rarely_once_fed() {
        let t0 = Instant::now();
        let mut d = Discovery::new(3, t0);
        assert!(d.walk_due(t0, 1));
        assert!(!d.walk_due(t0 + Duration::from_millis(500), 1));
        assert!(d.walk_due(t0 + HUNGRY_EVERY, 3));
        // Fed: the next walk is FED_EVERY later.
        let t1 = t0 + HUNGRY_EVERY;
        assert!(!d.walk_due(t1 + HUNGRY_EVERY, 3));
        assert!(d.walk_due(t1 + FED_EVERY, 2));
        assert!(d.wants_peers(2));
        assert!(!d.wants_peers(3));
        let mut off = Discovery::new(0, t0);
        assert!(!off.walk_due(t0 + FED_EVERY, 0));
        assert!(!off.wants_peers(0));
    }
}
