//! The router: dispatches what the network reports to the service that handles it, and
//! reports every gossip verdict back (Accept: valid, forwarded; Reject: invalid, the
//! relayer is penalised; Ignore: stale, duplicate, or not checkable yet).
//!
//! Data flow: `network::EventLoop` -> `NetworkEvent` -> here ->
//! - updates topic: chain codec (genesis limits) -> `MempoolHandle::insert_from` with the
//!   relaying peer as origin (the pool's fairness; the signature check runs on a blocking
//!   thread) -> verdict;
//! - blocks topic: `compact::process_gossip` (rebuild from the mempool, fetch missing
//!   updates, submit to the chain service) -> verdict; an orphan's missing parent goes to
//!   sync;
//! - stem requests (`wire::Request::Stem`) -> `stem::Stem::relay`, in the updates' slots;
//!   a gossiped update this node passed along a stem is forwarded (`stem` module docs);
//! - peer connected / other sync requests -> `sync::SyncHandle`.
//!
//! Each gossip message is handled in its own task. Updates and blocks have separate slots
//! ([`MAX_IN_FLIGHT`] and [`MAX_BLOCKS_IN_FLIGHT`]): a compact block may wait on a
//! `GetUpdates` to its relayer for the whole request timeout, and a relayer announcing
//! blocks it never serves must not hold the slots that update verdicts need (it would stall
//! every update past gossipsub's validation window). Blocks waiting for a slot queue up to
//! [`BLOCK_QUEUE`]; past that they are ignored (sync recovers an honest one).

use std::sync::Arc;

use swarm_chain::Decode;
use swarm_chain::update::UpdateMsg;
use tokio::sync::{Semaphore, mpsc, watch};
use tracing::debug;

use crate::chain_service::ChainHandle;
use crate::compact::{self, CompactCtx};
use crate::mempool::{Admission, MempoolHandle, Origin};
use crate::metrics::Metrics;
use crate::network::{
    GossipMessage, InboundRequestId, NetworkClient, NetworkEvent, PeerId, TopicKind, Validation,
};
use crate::observe::Observer;
use crate::stem::Stem;
use crate::supervisor::Essential;
use crate::sync::SyncHandle;
use crate::wire::{ErrorCode, Request, Response};

/// Updates processed concurrently; more wait (the network's event queue then fills, and
/// it answers Ignore for what it cannot queue).
pub const MAX_IN_FLIGHT: usize = 32;

/// Compact blocks processed concurrently (each may wait on a fetch).
pub const MAX_BLOCKS_IN_FLIGHT: usize = 8;

/// Compact blocks waiting for a slot; past this they are ignored.
pub const BLOCK_QUEUE: usize = 64;

/// Everything the router hands work to.
#[derive(Debug, Clone)]
pub struct Router {
    /// Chain service, mempool, network and metrics for compact blocks.
    pub ctx: CompactCtx,
    /// The sync manager.
    pub sync: SyncHandle,
    /// The Dandelion stem.
    pub stem: Stem,
    /// The observation log (`--observe-log`), if kept.
    pub observer: Option<Arc<Observer>>,
}

/// The verdict on a gossiped update.
#[must_use]
pub fn update_verdict(a: &Admission) -> Validation {
    match a {
        Admission::Added => Validation::Accept,
        Admission::Invalid(_) => Validation::Reject,
        Admission::Duplicate
        | Admission::AlreadyMined
        | Admission::NotForTip
        | Admission::Early
        | Admission::PseudonymTaken
        | Admission::Full => Validation::Ignore,
    }
}

/// Decodes and offers one gossiped update relayed by `source`; returns the verdict. One
/// not for the tip whose base the chain does not hold yet is parked (it may be early:
/// over a long link an update often arrives before its base block).
pub async fn handle_update(
    mempool: &MempoolHandle,
    chain: &ChainHandle,
    metrics: &Metrics,
    data: &[u8],
    source: libp2p::PeerId,
) -> Validation {
    let limits = mempool_limits(mempool);
    let msg = match UpdateMsg::decode(data, &limits) {
        Ok(m) => m,
        Err(e) => {
            debug!(error = %e, "undecodable update");
            metrics.updates_rejected.inc();
            return Validation::Reject;
        }
    };
    let v = match mempool
        .insert_gossiped(msg, Origin::Peer(source), chain)
        .await
    {
        Ok(a) => {
            if let Admission::Invalid(e) = &a {
                debug!(error = %e, "invalid update");
            }
            update_verdict(&a)
        }
        Err(_) => Validation::Ignore,
    };
    match v {
        Validation::Accept => metrics.updates_accepted.inc(),
        Validation::Reject => metrics.updates_rejected.inc(),
        Validation::Ignore => metrics.updates_ignored.inc(),
    }
    v
}

fn mempool_limits(m: &MempoolHandle) -> swarm_chain::DecodeLimits {
    m.genesis().decode_limits()
}

impl Router {
    /// Runs until the network's event stream ends or shutdown.
    pub async fn run(
        self,
        mut events: mpsc::Receiver<NetworkEvent>,
        mut stop: watch::Receiver<bool>,
        essential: Essential,
    ) {
        let _essential = essential;
        let permits = Arc::new(Semaphore::new(MAX_IN_FLIGHT));
        let blocks = self.spawn_block_lane();
        loop {
            let event = tokio::select! {
                e = events.recv() => match e {
                    Some(e) => e,
                    None => break,
                },
                () = crate::supervisor::stopped(&mut stop) => break,
            };
            match event {
                NetworkEvent::Gossip(msg) if msg.topic == TopicKind::Blocks => {
                    if let Err(mpsc::error::TrySendError::Full(msg)) = blocks.try_send(msg) {
                        debug!(source = %msg.source, "block queue full; compact block ignored");
                        let net = self.ctx.net.clone();
                        tokio::spawn(async move {
                            let _ = net
                                .report_validation(msg.id, msg.source, Validation::Ignore)
                                .await;
                        });
                    }
                }
                NetworkEvent::Gossip(msg) => {
                    let Ok(permit) = Arc::clone(&permits).acquire_owned().await else {
                        break;
                    };
                    let this = self.clone();
                    tokio::spawn(async move {
                        this.gossip(msg).await;
                        drop(permit);
                    });
                }
                NetworkEvent::PeerConnected { peer, outbound, .. } => {
                    self.sync.peer_connected(peer, outbound);
                }
                NetworkEvent::PeerDisconnected { peer } => self.sync.peer_disconnected(peer),
                NetworkEvent::InboundRequest { peer, id, data } if crate::wire::is_stem(&data) => {
                    let Ok(permit) = Arc::clone(&permits).acquire_owned().await else {
                        break;
                    };
                    let this = self.clone();
                    tokio::spawn(async move {
                        this.stem_request(peer, id, &data).await;
                        drop(permit);
                    });
                }
                NetworkEvent::InboundRequest { peer, id, data } => {
                    self.sync.inbound_request(peer, id, data);
                }
                NetworkEvent::PeerBanned { peer, score } => {
                    tracing::warn!(%peer, score, "peer banned");
                }
                NetworkEvent::Listening { address } => {
                    tracing::info!(%address, "listening");
                }
            }
        }
    }

    /// The blocks' own lane: a queue and [`MAX_BLOCKS_IN_FLIGHT`] slots, apart from the
    /// updates' (module docs). Ends when the router drops the sender.
    fn spawn_block_lane(&self) -> mpsc::Sender<GossipMessage> {
        let (tx, mut rx) = mpsc::channel::<GossipMessage>(BLOCK_QUEUE);
        let permits = Arc::new(Semaphore::new(MAX_BLOCKS_IN_FLIGHT));
        let this = self.clone();
        tokio::spawn(async move {
            while let Some(msg) = rx.recv().await {
                let Ok(permit) = Arc::clone(&permits).acquire_owned().await else {
                    break;
                };
                let this = this.clone();
                tokio::spawn(async move {
                    this.gossip(msg).await;
                    drop(permit);
                });
            }
        });
        tx
    }

    async fn gossip(&self, msg: GossipMessage) {
        let GossipMessage {
            topic,
            id,
            source,
            data,
        } = msg;
        let net: &NetworkClient = &self.ctx.net;
        let verdict = match topic {
            TopicKind::Updates => {
                if let Some(o) = &self.observer {
                    o.gossip(&id, source);
                }
                if self.stem.seen_on_gossip(&id) {
                    self.ctx.metrics.updates_accepted.inc();
                    let _ = net.report_validation(id, source, Validation::Accept).await;
                    return;
                }
                handle_update(
                    &self.ctx.mempool,
                    &self.ctx.chain,
                    &self.ctx.metrics,
                    &data,
                    source,
                )
                .await
            }
            TopicKind::Blocks => {
                let out = compact::process_gossip(&self.ctx, &data, source).await;
                if let Some(parent) = out.missing_parent {
                    self.sync.fetch_ancestors(source, parent);
                }
                out.validation
            }
        };
        let _ = net.report_validation(id, source, verdict).await;
    }

    /// Answers a peer's stem request (decoded under the genesis limits).
    async fn stem_request(&self, peer: PeerId, id: InboundRequestId, data: &[u8]) {
        let limits = mempool_limits(&self.ctx.mempool);
        let response = match Request::decode(data, &limits) {
            Ok(Request::Stem(msg)) => self.stem.relay(peer, *msg).await,
            Ok(_) | Err(_) => {
                debug!(%peer, "malformed stem request");
                self.ctx.metrics.updates_rejected.inc();
                Response::Error(ErrorCode::Malformed)
            }
        };
        if let Err(e) = self.ctx.net.respond(id, response.encode()).await {
            debug!(%peer, error = %e, "stem answer not delivered");
        }
    }
}
