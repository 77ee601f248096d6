//! Scores what gossipsub drops without a word: a frame over the whole-frame limit
//! (`max_transmit_size`) or one that is not a gossipsub RPC fails in gossipsub's codec,
//! before any message exists to score, and gossipsub only closes the inbound stream. The
//! sender then opens a new one (gossipsub allows 5 per connection) and may reconnect and
//! start over, free of any penalty.
//!
//! An honest peer keeps one outbound gossip stream per connection for the connection's
//! life, so each further inbound gossip stream it opens means the node closed the last one
//! on bad data. This wrapper counts them per peer and sets the peer's gossipsub
//! application score to `-2 n^2` for `n` such streams (weighted x10 by gossipsub, so
//! -20, -80, -180): the fourth stream, within the 5 gossipsub takes on one connection,
//! takes the peer below the disconnect floor, and the event loop's score check bans it.
//! An honest peer that had to re-open its stream once is charged 20, far from the floor
//! of -100; the charge lasts while the peer stays connected.

use std::collections::HashMap;
use std::task::{Context, Poll};

use libp2p::{
    Multiaddr, PeerId,
    core::{Endpoint, transport::PortUse},
    gossipsub,
    swarm::{
        ConnectionClosed, ConnectionDenied, ConnectionHandler, ConnectionHandlerEvent,
        ConnectionId, FromSwarm, NetworkBehaviour, SubstreamProtocol, THandler, THandlerInEvent,
        THandlerOutEvent, ToSwarm, handler::ConnectionEvent,
    },
};

type Inner = gossipsub::Behaviour;
type InnerHandler = <Inner as NetworkBehaviour>::ConnectionHandler;

/// gossipsub plus the count of re-opened inbound streams (module docs). Dereferences to
/// the gossipsub behaviour.
pub(crate) struct Guarded {
    inner: Inner,
    reopened: HashMap<PeerId, u32>,
}

impl Guarded {
    pub(crate) fn new(inner: Inner) -> Self {
        Self {
            inner,
            reopened: HashMap::new(),
        }
    }

    fn penalise(&mut self, peer: PeerId) {
        let n = self.reopened.entry(peer).or_insert(0);
        *n = n.saturating_add(1);
        let score = -2.0 * f64::from(*n).powi(2);
        tracing::debug!(%peer, reopened = *n, "gossip stream re-opened after bad data");
        self.inner.set_application_score(&peer, score);
    }
}

impl std::ops::Deref for Guarded {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.inner
    }
}

impl std::ops::DerefMut for Guarded {
    fn deref_mut(&mut self) -> &mut Inner {
        &mut self.inner
    }
}

/// The gossipsub handler of one connection, reporting every inbound stream after the
/// first.
pub(crate) struct Counting {
    inner: InnerHandler,
    inbound: u32,
    reports: u32,
}

impl ConnectionHandler for Counting {
    type FromBehaviour = <InnerHandler as ConnectionHandler>::FromBehaviour;
    type ToBehaviour = Either<<InnerHandler as ConnectionHandler>::ToBehaviour>;
    type InboundProtocol = <InnerHandler as ConnectionHandler>::InboundProtocol;
    type OutboundProtocol = <InnerHandler as ConnectionHandler>::OutboundProtocol;
    type InboundOpenInfo = <InnerHandler as ConnectionHandler>::InboundOpenInfo;
    type OutboundOpenInfo = <InnerHandler as ConnectionHandler>::OutboundOpenInfo;

    fn listen_protocol(&self) -> SubstreamProtocol<Self::InboundProtocol, Self::InboundOpenInfo> {
        self.inner.listen_protocol()
    }

    fn connection_keep_alive(&self) -> bool {
        self.inner.connection_keep_alive()
    }

    fn poll(
        &mut self,
        cx: &mut Context<'_>,
    ) -> Poll<
        ConnectionHandlerEvent<Self::OutboundProtocol, Self::OutboundOpenInfo, Self::ToBehaviour>,
    > {
        if self.reports > 0 {
            self.reports -= 1;
            return Poll::Ready(ConnectionHandlerEvent::NotifyBehaviour(Either::Reopened));
        }
        self.inner.poll(cx).map(|e| e.map_custom(Either::Gossip))
    }

    fn poll_close(&mut self, cx: &mut Context<'_>) -> Poll<Option<Self::ToBehaviour>> {
        self.inner.poll_close(cx).map(|e| e.map(Either::Gossip))
    }

    fn on_behaviour_event(&mut self, event: Self::FromBehaviour) {
        self.inner.on_behaviour_event(event);
    }

    fn on_connection_event(
        &mut self,
        event: ConnectionEvent<
            '_,
            Self::InboundProtocol,
            Self::OutboundProtocol,
            Self::InboundOpenInfo,
            Self::OutboundOpenInfo,
        >,
    ) {
        if matches!(event, ConnectionEvent::FullyNegotiatedInbound(_)) {
            self.inbound = self.inbound.saturating_add(1);
            if self.inbound > 1 {
                self.reports = self.reports.saturating_add(1);
            }
        }
        self.inner.on_connection_event(event);
    }
}

/// What a [`Counting`] handler tells the behaviour.
#[derive(Debug)]
pub(crate) enum Either<E> {
    /// gossipsub's own event.
    Gossip(E),
    /// The peer opened another inbound gossip stream.
    Reopened,
}

impl NetworkBehaviour for Guarded {
    type ConnectionHandler = Counting;
    type ToSwarm = <Inner as NetworkBehaviour>::ToSwarm;

    fn handle_pending_inbound_connection(
        &mut self,
        connection_id: ConnectionId,
        local_addr: &Multiaddr,
        remote_addr: &Multiaddr,
    ) -> Result<(), ConnectionDenied> {
        self.inner
            .handle_pending_inbound_connection(connection_id, local_addr, remote_addr)
    }

    fn handle_established_inbound_connection(
        &mut self,
        connection_id: ConnectionId,
        peer: PeerId,
        local_addr: &Multiaddr,
        remote_addr: &Multiaddr,
    ) -> Result<THandler<Self>, ConnectionDenied> {
        let inner = self.inner.handle_established_inbound_connection(
            connection_id,
            peer,
            local_addr,
            remote_addr,
        )?;
        Ok(counting(inner))
    }

    fn handle_pending_outbound_connection(
        &mut self,
        connection_id: ConnectionId,
        maybe_peer: Option<PeerId>,
        addresses: &[Multiaddr],
        effective_role: Endpoint,
    ) -> Result<Vec<Multiaddr>, ConnectionDenied> {
        self.inner.handle_pending_outbound_connection(
            connection_id,
            maybe_peer,
            addresses,
            effective_role,
        )
    }

    fn handle_established_outbound_connection(
        &mut self,
        connection_id: ConnectionId,
        peer: PeerId,
        addr: &Multiaddr,
        role_override: Endpoint,
        port_use: PortUse,
    ) -> Result<THandler<Self>, ConnectionDenied> {
        let inner = self.inner.handle_established_outbound_connection(
            connection_id,
            peer,
            addr,
            role_override,
            port_use,
        )?;
        Ok(counting(inner))
    }

    fn on_swarm_event(&mut self, event: FromSwarm<'_>) {
        if let FromSwarm::ConnectionClosed(ConnectionClosed {
            peer_id,
            remaining_established: 0,
            ..
        }) = event
        {
            self.reopened.remove(&peer_id);
        }
        self.inner.on_swarm_event(event);
    }

    fn on_connection_handler_event(
        &mut self,
        peer: PeerId,
        connection: ConnectionId,
        event: THandlerOutEvent<Self>,
    ) {
        match event {
            Either::Gossip(e) => self.inner.on_connection_handler_event(peer, connection, e),
            Either::Reopened => self.penalise(peer),
        }
    }

    fn poll(
        &mut self,
        cx: &mut Context<'_>,
    ) -> Poll<ToSwarm<Self::ToSwarm, THandlerInEvent<Self>>> {
        self.inner.poll(cx)
    }
}

const fn counting(inner: InnerHandler) -> Counting {
    Counting {
        inner,
        inbound: 0,
        reports: 0,
    }
}
