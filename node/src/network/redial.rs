//! Keeps bootstrap peers connected: dials each at start and, whenever its connection is
//! lost or a dial fails, schedules the next attempt with exponential backoff. The backoff
//! resets only after a connection has stayed up for a while, so a peer that accepts and
//! immediately drops us (blocked, wrong chain) is retried ever more slowly.

use std::time::{Duration, Instant};

use libp2p::{
    Multiaddr, PeerId,
    multiaddr::Protocol,
    swarm::{ConnectionId, dial_opts::DialOpts},
};

/// A connection that lasted this long counts as healthy and resets the backoff.
const STABLE_AFTER: Duration = Duration::from_secs(30);

#[derive(Debug)]
enum State {
    /// Next attempt at this instant.
    Due(Instant),
    /// A dial is in flight.
    Dialing(ConnectionId),
    /// Connected since this instant.
    Connected(PeerId, Instant),
}

#[derive(Debug)]
struct Target {
    addr: Multiaddr,
    peer: Option<PeerId>,
    state: State,
    backoff: Duration,
}

/// The bootstrap set and its dial schedule.
#[derive(Debug)]
pub(crate) struct Redialer {
    targets: Vec<Target>,
    initial: Duration,
    max: Duration,
}

impl Redialer {
    pub(crate) fn new(addrs: &[Multiaddr], initial: Duration, max: Duration, now: Instant) -> Self {
        let targets = addrs
            .iter()
            .map(|addr| Target {
                addr: addr.clone(),
                peer: peer_of(addr),
                state: State::Due(now),
                backoff: initial,
            })
            .collect();
        Self {
            targets,
            initial,
            max: max.max(initial),
        }
    }

    /// Dial options for every target whose attempt is due; `connected` says whether a
    /// known peer is already connected (through its own dial, say), which counts as up.
    pub(crate) fn due(
        &mut self,
        now: Instant,
        connected: impl Fn(&PeerId) -> bool,
    ) -> Vec<DialOpts> {
        let mut dials = Vec::new();
        for t in &mut self.targets {
            let State::Due(at) = t.state else { continue };
            if at > now {
                continue;
            }
            if let Some(peer) = t.peer.filter(|p| connected(p)) {
                t.state = State::Connected(peer, now);
                continue;
            }
            let opts = match t.peer {
                Some(peer) => DialOpts::peer_id(peer)
                    .addresses(vec![t.addr.clone()])
                    .build(),
                None => DialOpts::unknown_peer_id().address(t.addr.clone()).build(),
            };
            t.state = State::Dialing(opts.connection_id());
            dials.push(opts);
        }
        dials
    }

    /// A connection was established (by us or by the peer).
    pub(crate) fn established(&mut self, id: ConnectionId, peer: PeerId, now: Instant) {
        for t in &mut self.targets {
            let ours = matches!(t.state, State::Dialing(c) if c == id);
            let known_and_waiting = t.peer == Some(peer) && matches!(t.state, State::Due(_));
            if ours || known_and_waiting {
                t.peer = Some(peer);
                t.state = State::Connected(peer, now);
            }
        }
    }

    /// An outbound dial failed (or could not start).
    pub(crate) fn dial_failed(&mut self, id: ConnectionId, now: Instant) {
        let max = self.max;
        for t in &mut self.targets {
            if matches!(t.state, State::Dialing(c) if c == id) {
                t.state = State::Due(now + t.backoff);
                t.backoff = (t.backoff * 2).min(max);
            }
        }
    }

    /// The last connection to `peer` closed.
    pub(crate) fn disconnected(&mut self, peer: PeerId, now: Instant) {
        let (initial, max) = (self.initial, self.max);
        for t in &mut self.targets {
            if let State::Connected(p, since) = t.state
                && p == peer
            {
                if now.saturating_duration_since(since) >= STABLE_AFTER {
                    t.backoff = initial;
                }
                t.state = State::Due(now + t.backoff);
                t.backoff = (t.backoff * 2).min(max);
            }
        }
    }
}

/// The peer id a `/p2p/...` suffix names, if any.
fn peer_of(addr: &Multiaddr) -> Option<PeerId> {
    addr.iter().find_map(|p| match p {
        Protocol::P2p(peer) => Some(peer),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr() -> Multiaddr {
        "/ip4/127.0.0.1/tcp/1".parse().unwrap()
    }

    #[test]
    fn backoff_doubles_up_to_the_cap_and_resets_after_a_stable_connection() {
        let t0 = Instant::now();
        let (ms, cap) = (Duration::from_millis(100), Duration::from_millis(350));
        let mut r = Redialer::new(&[addr()], ms, cap, t0);
        let mut now = t0;
        let mut gaps = Vec::new();
        for _ in 0..4 {
            let dials = r.due(now, |_| false);
            assert_eq!(dials.len(), 1);
            assert!(
                r.due(now, |_| false).is_empty(),
                "no second dial while one is in flight"
            );
            r.dial_failed(dials[0].connection_id(), now);
            let State::Due(at) = r.targets[0].state else {
                panic!("not scheduled")
            };
            gaps.push(at - now);
            now = at;
        }
        assert_eq!(gaps, [ms, ms * 2, cap, cap]);

        let dial = r.due(now, |_| false).remove(0);
        let peer = PeerId::random();
        r.established(dial.connection_id(), peer, now);
        let later = now + STABLE_AFTER;
        r.disconnected(peer, later);
        let State::Due(at) = r.targets[0].state else {
            panic!("not scheduled")
        };
        assert_eq!(at - later, ms, "a stable connection resets the backoff");
    }
}
