//! What the network tells the application: plain values only (bytes, peer ids, addresses),
//! no chain types, so the chain service and mempool decide what the bytes mean.

use libp2p::{Multiaddr, PeerId, request_response::InboundRequestId};

use super::topics::TopicKind;

/// A gossip message awaiting the application's verdict. Until it is reported (see
/// [`NetworkClient::report_validation`](super::NetworkClient::report_validation)) it is
/// not forwarded; it stays in gossipsub's cache for about 12 heartbeats.
#[derive(Debug, Clone)]
pub struct GossipMessage {
    /// Which topic it arrived on.
    pub topic: TopicKind,
    /// sha256 of `data` (the MsgId).
    pub id: [u8; 32],
    /// The peer that relayed it to us (not necessarily its author, which is anonymous).
    pub source: PeerId,
    /// The payload.
    pub data: Vec<u8>,
}

/// The application's verdict on a gossip message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Validation {
    /// Valid: forward it to the mesh.
    Accept,
    /// Invalid: drop it and penalise the relaying peer.
    Reject,
    /// Not forwarded, not penalised: stale, duplicate, or not yet checkable.
    Ignore,
}

/// Events emitted by the network event loop.
#[derive(Debug)]
pub enum NetworkEvent {
    /// The node listens on `address` (emitted once per address as it becomes available).
    Listening {
        /// The address.
        address: Multiaddr,
    },
    /// First connection to a peer. The status handshake starts here: the application
    /// sends its status request and disconnects (or blocks) a peer on another genesis.
    PeerConnected {
        /// The peer.
        peer: PeerId,
        /// The remote address of the connection.
        address: Multiaddr,
        /// Whether we dialled it.
        outbound: bool,
    },
    /// Last connection to a peer closed.
    PeerDisconnected {
        /// The peer.
        peer: PeerId,
    },
    /// A gossip message (never one we published ourselves).
    Gossip(GossipMessage),
    /// A sync request. Answer with
    /// [`NetworkClient::respond`](super::NetworkClient::respond) within the request
    /// timeout; an unanswered request fails on the peer's side.
    InboundRequest {
        /// Who asked.
        peer: PeerId,
        /// Handle to answer with.
        id: InboundRequestId,
        /// The request bytes.
        data: Vec<u8>,
    },
    /// A peer's gossip score fell below the configured floor after Rejects; it has been
    /// disconnected and blocked for the ban duration.
    PeerBanned {
        /// The peer.
        peer: PeerId,
        /// Its score at the time.
        score: f64,
    },
}
