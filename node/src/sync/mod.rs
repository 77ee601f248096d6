//! Chain sync over request-response: status exchange, headers-first catch-up, serving
//! peers, fetching an orphan's ancestors.
//!
//! Data flow:
//!
//! ```text
//! router --SyncHandle (peer up/down, inbound request, orphan)--> sync task
//!   a fresh pruning node far behind a peer: snapshot::run first (headers, one state,
//!   the window's bodies --> ChainHandle::install_snapshot), then as below
//!   sync task: manager::SyncManager (pure state machine) --Action--> network requests
//!              (one tokio task each, with a per-request timeout) --Input--> manager
//!   Action::Submit --> ChainHandle::submit_block (in chain order) --> Input::Submitted
//!   inbound requests --> serve::answer (chain service / mempool) --> NetworkClient::respond
//! ```
//!
//! The manager decides; this module only moves bytes and values between it, the chain
//! service and the network.

pub mod manager;
pub mod serve;
pub mod snapshot;

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use libp2p::PeerId;
use libp2p::request_response::InboundRequestId;
use swarm_chain::{BlockHash, DecodeLimits};
use tokio::sync::{Semaphore, mpsc};
use tracing::{debug, info, warn};

pub use manager::{Action, Input, ReqId, SyncConfig, SyncManager, SyncStats};

use crate::chain_service::{BlockOrigin, ChainHandle};
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::NetworkClient;
use crate::supervisor::Essential;
use crate::wire::{Request, Response, Status};

/// Control events queued for the sync task (connection events, orphans).
const CONTROL_QUEUE: usize = 256;
/// Inbound requests queued; when full, a request is dropped (the peer times out).
const INBOUND_QUEUE: usize = 64;
/// Answers of our own requests waiting for the manager.
const RESULT_QUEUE: usize = 64;

/// Timing of the sync task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncTiming {
    /// Deadline of one outbound request (not of the whole sync).
    pub request_timeout: Duration,
    /// How often peers are asked for their status again (catches a peer that moved ahead
    /// while no block of it reached us).
    pub status_interval: Duration,
}

impl Default for SyncTiming {
    fn default() -> Self {
        Self {
            request_timeout: Duration::from_secs(10),
            status_interval: Duration::from_secs(15),
        }
    }
}

#[derive(Debug)]
enum Control {
    Connected(PeerId),
    Disconnected(PeerId),
    Orphan(PeerId, BlockHash),
}

#[derive(Debug)]
struct Inbound {
    peer: PeerId,
    id: InboundRequestId,
    data: Vec<u8>,
}

/// Cloneable, non-blocking access to the sync task (what the router calls).
#[derive(Debug, Clone)]
pub struct SyncHandle {
    control: mpsc::Sender<Control>,
    inbound: mpsc::Sender<Inbound>,
}

impl SyncHandle {
    /// A peer connected: the status handshake starts. Both sides send their status
    /// whichever dialled, so `outbound` only goes to the log.
    pub fn peer_connected(&self, peer: PeerId, outbound: bool) {
        debug!(%peer, outbound, "sync: peer connected");
        self.send(Control::Connected(peer));
    }

    /// A peer disconnected.
    pub fn peer_disconnected(&self, peer: PeerId) {
        self.send(Control::Disconnected(peer));
    }

    /// A sync-protocol request arrived.
    pub fn inbound_request(&self, peer: PeerId, id: InboundRequestId, data: Vec<u8>) {
        if self.inbound.try_send(Inbound { peer, id, data }).is_err() {
            debug!(%peer, "sync busy: inbound request dropped");
        }
    }

    /// A gossiped block's parent is unknown: fetch the missing ancestors from `peer`.
    pub fn fetch_ancestors(&self, peer: PeerId, missing_parent: BlockHash) {
        self.send(Control::Orphan(peer, missing_parent));
    }

    fn send(&self, c: Control) {
        if let Err(e) = self.control.try_send(c) {
            warn!(error = %e, "sync control queue full or closed");
        }
    }
}

/// Our status from the chain service's tip.
#[must_use]
pub fn local_status(chain: &ChainHandle) -> Status {
    let tip = chain.tip();
    Status {
        genesis: chain.genesis().header().hash(),
        tip: tip.hash,
        height: tip.height,
        total_work: tip.work,
        anchor: chain.anchor(),
    }
}

/// Starts the sync task with default tunables. It ends when every [`SyncHandle`] is
/// dropped or the chain service stops.
#[must_use]
pub fn spawn(
    chain: ChainHandle,
    mempool: MempoolHandle,
    net: NetworkClient,
    metrics: Arc<Metrics>,
    essential: Essential,
) -> SyncHandle {
    spawn_with(
        SyncConfig::default(),
        SyncTiming::default(),
        Parts {
            chain,
            mempool,
            net,
            metrics,
        },
        essential,
    )
}

/// What the sync task talks to.
#[derive(Debug, Clone)]
pub struct Parts {
    /// The chain service.
    pub chain: ChainHandle,
    /// The mempool (answers `GetUpdates`).
    pub mempool: MempoolHandle,
    /// The network.
    pub net: NetworkClient,
    /// Counters.
    pub metrics: Arc<Metrics>,
}

/// Starts the sync task with explicit tunables.
#[must_use]
pub fn spawn_with(
    cfg: SyncConfig,
    timing: SyncTiming,
    parts: Parts,
    essential: Essential,
) -> SyncHandle {
    let (control_tx, control_rx) = mpsc::channel(CONTROL_QUEUE);
    let (inbound_tx, inbound_rx) = mpsc::channel(INBOUND_QUEUE);
    tokio::spawn(async move {
        let _essential = essential;
        run(cfg, timing, parts, control_rx, inbound_rx).await;
    });
    SyncHandle {
        control: control_tx,
        inbound: inbound_tx,
    }
}

/// Sync answers (headers, blocks, updates) being built at once. Each may hold a page of
/// a few MiB and libp2p lets one peer open ~100 streams, so without a cap a burst of
/// `GetBlocks` could pin hundreds of MiB; past the cap the node answers `Busy` and the
/// asker moves to another peer (as its sync manager does on any error).
pub const MAX_CONCURRENT_ANSWERS: usize = 8;

async fn run(
    cfg: SyncConfig,
    timing: SyncTiming,
    parts: Parts,
    mut control: mpsc::Receiver<Control>,
    mut inbound: mpsc::Receiver<Inbound>,
) {
    let Parts {
        chain,
        mempool,
        net,
        metrics,
    } = parts;
    let limits = chain.genesis().decode_limits();
    let Ok(locator) = chain.locator().await else {
        return;
    };
    let status = local_status(&chain);
    let mut mgr = SyncManager::new(cfg, status.genesis, status, locator);
    let mut tip_rx = chain.watch_tip();
    let (result_tx, mut results) = mpsc::channel::<Input>(RESULT_QUEUE);
    let mut refresh = tokio::time::interval(timing.status_interval);
    refresh.tick().await;
    let mut last_stats = SyncStats::default();
    let answers = Arc::new(Semaphore::new(MAX_CONCURRENT_ANSWERS));
    let mut snapshot_tried: HashSet<PeerId> = HashSet::new();
    loop {
        let input = tokio::select! {
            c = control.recv() => match c {
                Some(Control::Connected(p)) => Input::PeerConnected(p),
                Some(Control::Disconnected(p)) => Input::PeerDisconnected(p),
                Some(Control::Orphan(peer, missing_parent)) => Input::Orphan { peer, missing_parent },
                None => break,
            },
            Some(req) = inbound.recv() => {
                match handle_inbound(&chain, &mempool, &net, &limits, mgr.local(), &answers, req).await {
                    Some(i) => i,
                    None => continue,
                }
            }
            Some(r) = results.recv() => r,
            changed = tip_rx.changed() => {
                if changed.is_err() {
                    break;
                }
                match local_tip(&chain).await {
                    Some(i) => i,
                    None => break,
                }
            }
            _ = refresh.tick() => Input::Refresh,
        };
        let mut queue = vec![input];
        if let Some((peer, status)) = status_of(queue.first())
            && snapshot::wanted(&chain, mgr.local(), &status)
            && snapshot_tried.insert(peer)
        {
            info!(%peer, height = status.height, anchor = status.anchor, "sync: from a snapshot");
            let timeout = timing.request_timeout;
            match snapshot::run(&chain, &net, &limits, peer, status, timeout).await {
                Ok(tip) => info!(height = tip.height, tip = %tip.hash, "sync: snapshot installed"),
                Err(e) => warn!(%peer, error = %e, "sync: snapshot refused, replaying blocks"),
            }
            // The manager learns the (new) local tip before the peer's status.
            if let Some(tip) = local_tip(&chain).await {
                queue.push(tip);
            }
        }
        while let Some(input) = queue.pop() {
            for action in mgr.handle(input) {
                if let Some(next) = execute(
                    action,
                    &chain,
                    &net,
                    &limits,
                    &result_tx,
                    timing.request_timeout,
                    &metrics,
                )
                .await
                {
                    queue.push(next);
                }
            }
        }
        let s = mgr.stats();
        metrics.sync_headers.add(s.headers - last_stats.headers);
        metrics.sync_blocks.add(s.blocks - last_stats.blocks);
        metrics
            .sync_request_failures
            .add(s.failures - last_stats.failures);
        metrics
            .peers_wrong_genesis
            .add(s.wrong_genesis - last_stats.wrong_genesis);
        last_stats = s;
    }
    debug!("sync task stopped");
}

/// The peer and status an input carries, if it is a status.
fn status_of(input: Option<&Input>) -> Option<(PeerId, Status)> {
    match input? {
        Input::PeerStatus { peer, status }
        | Input::Response {
            peer,
            response: Response::Status(status),
            ..
        } => Some((*peer, *status)),
        _ => None,
    }
}

async fn local_tip(chain: &ChainHandle) -> Option<Input> {
    let locator = chain.locator().await.ok()?;
    Some(Input::LocalTip {
        status: local_status(chain),
        locator,
    })
}

/// Answers an inbound request. A `Status` is answered here (it also tells the manager the
/// peer's status); everything else is answered on its own task from the chain service.
async fn handle_inbound(
    chain: &ChainHandle,
    mempool: &MempoolHandle,
    net: &NetworkClient,
    limits: &DecodeLimits,
    local: &Status,
    answers: &Arc<Semaphore>,
    req: Inbound,
) -> Option<Input> {
    let Inbound { peer, id, data } = req;
    match Request::decode(&data, limits) {
        Ok(Request::Status(status)) => {
            let _ = net.respond(id, Response::Status(*local).encode()).await;
            Some(Input::PeerStatus { peer, status })
        }
        Ok(request) => {
            let Ok(permit) = Arc::clone(answers).try_acquire_owned() else {
                debug!(%peer, "sync request refused: busy");
                let code = crate::wire::ErrorCode::Busy;
                let _ = net.respond(id, Response::Error(code).encode()).await;
                return None;
            };
            let (chain, mempool, net) = (chain.clone(), mempool.clone(), net.clone());
            tokio::spawn(async move {
                let _permit = permit;
                let resp = serve::answer(&chain, &mempool, request).await;
                if let Err(e) = net.respond(id, resp.encode()).await {
                    debug!(%peer, error = %e, "sync answer not delivered");
                }
            });
            None
        }
        Err(e) => {
            debug!(%peer, error = %e, "malformed sync request");
            let code = crate::wire::ErrorCode::Malformed;
            let _ = net.respond(id, Response::Error(code).encode()).await;
            None
        }
    }
}

/// Carries out one action; a submission's result comes back as the next input.
async fn execute(
    action: Action,
    chain: &ChainHandle,
    net: &NetworkClient,
    limits: &DecodeLimits,
    results: &mpsc::Sender<Input>,
    timeout: Duration,
    metrics: &Metrics,
) -> Option<Input> {
    match action {
        Action::Send { peer, id, request } => {
            let (net, results, limits) = (net.clone(), results.clone(), *limits);
            tokio::spawn(async move {
                let answer =
                    tokio::time::timeout(timeout, net.request(peer, request.encode())).await;
                let input = match answer {
                    Ok(Ok(bytes)) => match Response::decode(&bytes, &limits) {
                        Ok(response) => Input::Response { peer, id, response },
                        Err(e) => {
                            debug!(%peer, error = %e, "malformed sync answer");
                            Input::Failed { peer, id }
                        }
                    },
                    Ok(Err(e)) => {
                        debug!(%peer, error = %e, "sync request failed");
                        Input::Failed { peer, id }
                    }
                    Err(_) => {
                        debug!(%peer, "sync request timed out");
                        Input::Failed { peer, id }
                    }
                };
                let _ = results.send(input).await;
            });
            None
        }
        Action::Disconnect {
            peer,
            block,
            reason,
        } => {
            info!(%peer, reason, "disconnecting peer");
            if block {
                let _ = net.block(peer).await;
            }
            let _ = net.disconnect(peer).await;
            None
        }
        Action::Submit { peer, blocks } => {
            let mut ok = true;
            let n = blocks.len();
            for block in blocks {
                let hash = block.hash();
                let result = chain.submit_block(block, BlockOrigin::Sync).await.ok()?;
                let outcome = crate::compact::outcome_of(metrics, result);
                if outcome.validation == crate::network::Validation::Reject {
                    warn!(peer = ?peer, block = %hash, "sync block rejected");
                    ok = false;
                    break;
                }
            }
            debug!(blocks = n, ok, "sync batch submitted");
            // Tell the manager the new tip before the watch does, so it sees progress.
            if let Some(tip) = local_tip(chain).await {
                let _ = results.try_send(tip);
            }
            Some(Input::Submitted { ok })
        }
    }
}
