//! The cloneable handle the node's tasks use to drive the network: each method sends a
//! [`Command`] to the event loop over a bounded channel and awaits the oneshot reply.

use libp2p::{Multiaddr, PeerId, request_response::InboundRequestId};
use tokio::sync::{mpsc, oneshot};

use super::{event::Validation, topics::TopicKind};
use crate::NodeError;

/// A connected peer as the event loop sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerInfo {
    /// The peer.
    pub peer: PeerId,
    /// Remote addresses of its open connections.
    pub addresses: Vec<Multiaddr>,
    /// Whether we dialled its first connection.
    pub outbound: bool,
    /// Its gossipsub score (negative after Rejects), when it has one.
    pub score: Option<f64>,
}

type Reply<T> = oneshot::Sender<T>;

/// Requests to the event loop. Plain values only.
#[derive(Debug)]
pub(crate) enum Command {
    Publish {
        topic: TopicKind,
        data: Vec<u8>,
        reply: Reply<Result<[u8; 32], NodeError>>,
    },
    ReportValidation {
        id: [u8; 32],
        source: PeerId,
        result: Validation,
        reply: Reply<bool>,
    },
    Request {
        peer: PeerId,
        data: Vec<u8>,
        reply: Reply<Result<Vec<u8>, NodeError>>,
    },
    Respond {
        id: InboundRequestId,
        data: Vec<u8>,
        reply: Reply<Result<(), NodeError>>,
    },
    Dial {
        addr: Multiaddr,
        reply: Reply<Result<(), NodeError>>,
    },
    Disconnect {
        peer: PeerId,
        reply: Reply<bool>,
    },
    Block {
        peer: PeerId,
        reply: Reply<bool>,
    },
    Unblock {
        peer: PeerId,
        reply: Reply<bool>,
    },
    Peers {
        reply: Reply<Vec<PeerInfo>>,
    },
    MeshPeers {
        topic: TopicKind,
        reply: Reply<Vec<PeerId>>,
    },
    ListenAddrs {
        reply: Reply<Vec<Multiaddr>>,
    },
}

/// Handle to the network event loop. Cheap to clone; the loop stops when every handle is
/// dropped.
#[derive(Debug, Clone)]
pub struct NetworkClient {
    local: PeerId,
    commands: mpsc::Sender<Command>,
}

impl NetworkClient {
    pub(crate) fn new(local: PeerId, commands: mpsc::Sender<Command>) -> Self {
        Self { local, commands }
    }

    /// This node's libp2p peer id.
    pub fn local_peer_id(&self) -> PeerId {
        self.local
    }

    async fn call<T>(&self, make: impl FnOnce(Reply<T>) -> Command) -> Result<T, NodeError> {
        let (tx, rx) = oneshot::channel();
        self.commands
            .send(make(tx))
            .await
            .map_err(|_| NodeError::NetworkStopped)?;
        rx.await.map_err(|_| NodeError::NetworkStopped)
    }

    /// Publishes `data` on `topic` (anonymously); returns its MsgId (sha256 of `data`).
    /// Fails if no peer subscribes to the topic or the same bytes were published recently.
    pub async fn publish(&self, topic: TopicKind, data: Vec<u8>) -> Result<[u8; 32], NodeError> {
        self.call(|reply| Command::Publish { topic, data, reply })
            .await?
    }

    /// Reports the verdict on a received gossip message: only `Accept` forwards it.
    /// Returns false if the message had already left the cache (validated too late).
    pub async fn report_validation(
        &self,
        id: [u8; 32],
        source: PeerId,
        result: Validation,
    ) -> Result<bool, NodeError> {
        self.call(|reply| Command::ReportValidation {
            id,
            source,
            result,
            reply,
        })
        .await
    }

    /// Sends a sync request and awaits the response (bounded by the request timeout and
    /// the response size limit).
    pub async fn request(&self, peer: PeerId, data: Vec<u8>) -> Result<Vec<u8>, NodeError> {
        self.call(|reply| Command::Request { peer, data, reply })
            .await?
    }

    /// Answers an inbound request.
    pub async fn respond(&self, id: InboundRequestId, data: Vec<u8>) -> Result<(), NodeError> {
        self.call(|reply| Command::Respond { id, data, reply })
            .await?
    }

    /// Dials an address (returns once the dial has started, not when it connects).
    pub async fn dial(&self, addr: Multiaddr) -> Result<(), NodeError> {
        self.call(|reply| Command::Dial { addr, reply }).await?
    }

    /// Closes every connection to `peer`; returns whether it was connected. A bootstrap
    /// peer is redialled later; use [`Self::block`] to keep a peer out.
    pub async fn disconnect(&self, peer: PeerId) -> Result<bool, NodeError> {
        self.call(|reply| Command::Disconnect { peer, reply }).await
    }

    /// Blocks `peer`: closes its connections and refuses new ones until unblocked.
    /// Returns whether it was newly blocked.
    pub async fn block(&self, peer: PeerId) -> Result<bool, NodeError> {
        self.call(|reply| Command::Block { peer, reply }).await
    }

    /// Lifts a block; returns whether the peer was blocked.
    pub async fn unblock(&self, peer: PeerId) -> Result<bool, NodeError> {
        self.call(|reply| Command::Unblock { peer, reply }).await
    }

    /// Currently connected peers.
    pub async fn peers(&self) -> Result<Vec<PeerInfo>, NodeError> {
        self.call(|reply| Command::Peers { reply }).await
    }

    /// Peers in our gossipsub mesh for `topic` (those we forward to).
    pub async fn mesh_peers(&self, topic: TopicKind) -> Result<Vec<PeerId>, NodeError> {
        self.call(|reply| Command::MeshPeers { topic, reply }).await
    }

    /// Addresses we listen on so far.
    pub async fn listen_addrs(&self) -> Result<Vec<Multiaddr>, NodeError> {
        self.call(|reply| Command::ListenAddrs { reply }).await
    }
}
