//! A cap on inbound connections per remote IP address. libp2p's `connection_limits` counts
//! per peer id and in total, but a peer id costs nothing: one host with fresh keys could
//! otherwise take every inbound slot. Counted from the moment a connection is offered
//! (before the noise handshake, so refusing costs no crypto) until it closes or fails.
//! Loopback is an address like any other; the default leaves room for a local devnet.

use std::{
    collections::HashMap,
    convert::Infallible,
    net::IpAddr,
    task::{Context, Poll},
};

use libp2p::{
    Multiaddr, PeerId,
    core::{Endpoint, transport::PortUse},
    multiaddr::Protocol,
    swarm::{
        ConnectionClosed, ConnectionDenied, ConnectionId, FromSwarm, ListenFailure,
        NetworkBehaviour, THandler, THandlerInEvent, THandlerOutEvent, ToSwarm, dummy,
    },
};

/// Why an inbound connection was refused.
#[derive(Debug, thiserror::Error)]
#[error("{ip} already holds {limit} inbound connections")]
pub(crate) struct PerIpLimit {
    ip: IpAddr,
    limit: u32,
}

/// The behaviour (module docs).
#[derive(Debug)]
pub(crate) struct Behaviour {
    max_per_ip: u32,
    inbound: HashMap<ConnectionId, IpAddr>,
    per_ip: HashMap<IpAddr, u32>,
}

impl Behaviour {
    pub(crate) fn new(max_per_ip: u32) -> Self {
        Self {
            max_per_ip,
            inbound: HashMap::new(),
            per_ip: HashMap::new(),
        }
    }

    fn release(&mut self, id: ConnectionId) {
        let Some(ip) = self.inbound.remove(&id) else {
            return;
        };
        if let Some(n) = self.per_ip.get_mut(&ip) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.per_ip.remove(&ip);
            }
        }
    }
}

/// The IP address a multiaddr starts with, if any.
fn ip_of(addr: &Multiaddr) -> Option<IpAddr> {
    match addr.iter().next()? {
        Protocol::Ip4(v4) => Some(IpAddr::V4(v4)),
        Protocol::Ip6(v6) => Some(IpAddr::V6(v6)),
        _ => None,
    }
}

impl NetworkBehaviour for Behaviour {
    type ConnectionHandler = dummy::ConnectionHandler;
    type ToSwarm = Infallible;

    fn handle_pending_inbound_connection(
        &mut self,
        connection_id: ConnectionId,
        _local_addr: &Multiaddr,
        remote_addr: &Multiaddr,
    ) -> Result<(), ConnectionDenied> {
        let Some(ip) = ip_of(remote_addr) else {
            return Ok(());
        };
        let n = self.per_ip.entry(ip).or_insert(0);
        if *n >= self.max_per_ip {
            return Err(ConnectionDenied::new(PerIpLimit {
                ip,
                limit: self.max_per_ip,
            }));
        }
        *n += 1;
        self.inbound.insert(connection_id, ip);
        Ok(())
    }

    fn handle_established_inbound_connection(
        &mut self,
        _connection_id: ConnectionId,
        _peer: PeerId,
        _local_addr: &Multiaddr,
        _remote_addr: &Multiaddr,
    ) -> Result<THandler<Self>, ConnectionDenied> {
        Ok(dummy::ConnectionHandler)
    }

    fn handle_established_outbound_connection(
        &mut self,
        _connection_id: ConnectionId,
        _peer: PeerId,
        _addr: &Multiaddr,
        _role_override: Endpoint,
        _port_use: PortUse,
    ) -> Result<THandler<Self>, ConnectionDenied> {
        Ok(dummy::ConnectionHandler)
    }

    fn on_swarm_event(&mut self, event: FromSwarm<'_>) {
        match event {
            FromSwarm::ConnectionClosed(ConnectionClosed { connection_id, .. })
            | FromSwarm::ListenFailure(ListenFailure { connection_id, .. }) => {
                self.release(connection_id);
            }
            _ => {}
        }
    }

    fn on_connection_handler_event(
        &mut self,
        _peer: PeerId,
        _connection: ConnectionId,
        event: THandlerOutEvent<Self>,
    ) {
        match event {}
    }

    fn poll(&mut self, _: &mut Context<'_>) -> Poll<ToSwarm<Self::ToSwarm, THandlerInEvent<Self>>> {
        Poll::Pending
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(b: &mut Behaviour, ip: &str) -> (ConnectionId, bool) {
        let id = ConnectionId::new_unchecked(rand_id());
        let local: Multiaddr = "/ip4/127.0.0.1/tcp/1".parse().unwrap();
        let remote: Multiaddr = format!("/ip4/{ip}/tcp/5000").parse().unwrap();
        let ok = b
            .handle_pending_inbound_connection(id, &local, &remote)
            .is_ok();
        (id, ok)
    }

    fn rand_id() -> usize {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static NEXT: AtomicUsize = AtomicUsize::new(1);
        NEXT.fetch_add(1, Ordering::Relaxed)
    }

    #[test]
    fn caps_each_ip_and_frees_a_slot_on_failure() {
        let mut b = Behaviour::new(2);
        let (first, ok1) = offer(&mut b, "10.0.0.1");
        let (_, ok2) = offer(&mut b, "10.0.0.1");
        let (_, ok3) = offer(&mut b, "10.0.0.1");
        assert!(ok1 && ok2 && !ok3, "the third from one IP is refused");
        assert!(offer(&mut b, "10.0.0.2").1, "another IP has its own slots");
        b.release(first);
        assert!(offer(&mut b, "10.0.0.1").1, "a freed slot is reusable");
        assert!(!offer(&mut b, "10.0.0.1").1);
    }
}
