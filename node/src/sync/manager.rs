//! The sync state machine: [`Input`]s in, [`Action`]s out, no I/O, no clock.
//!
//! Headers first, as Bitcoin: the peer with the most work ahead of us is asked for headers
//! after our block locator (2000 a response, the next request continuing from the last
//! header received); the header hashes queue up and are fetched as full blocks in batches,
//! several requests in flight over every peer that has them, and handed to the chain
//! service in chain order, one batch at a time. A failed or timed-out request (the task
//! measures the timeout per request) is retried on another peer; a peer that fails
//! repeatedly is no longer asked. A peer on another genesis is disconnected.
//!
//! Every buffer is bounded: queued headers (`max_queued_headers`, header fetching pauses
//! while the queue is full), batches (`max_batches`, in flight or complete and waiting to
//! be submitted in order).

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};

use libp2p::PeerId;
use swarm_chain::{Block, BlockHash, SealedHeader};
use swarm_consensus::Target;

use crate::wire::{MAX_HEADERS, MAX_LOCATOR, Request, Response, Status};

/// Identifies one outbound request of the manager.
pub type ReqId = u64;

/// Tunables (not consensus).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncConfig {
    /// Block hashes per `GetBlocks` request.
    pub blocks_per_request: usize,
    /// Batches in flight or waiting for submission.
    pub max_batches: usize,
    /// `GetBlocks` requests in flight to one peer.
    pub max_in_flight_per_peer: usize,
    /// Header hashes queued for block download before header fetching pauses.
    pub max_queued_headers: usize,
    /// Failed requests after which a peer is no longer asked.
    pub max_failures: u32,
}

impl Default for SyncConfig {
    fn default() -> Self {
        Self {
            blocks_per_request: 16,
            max_batches: 8,
            max_in_flight_per_peer: 2,
            max_queued_headers: 2 * MAX_HEADERS as usize,
            max_failures: 3,
        }
    }
}

/// What the manager is told.
#[derive(Debug)]
pub enum Input {
    /// A peer connected: exchange status with it.
    PeerConnected(PeerId),
    /// A peer went away: its requests are retried elsewhere.
    PeerDisconnected(PeerId),
    /// A peer told us its status (in its own `Status` request).
    PeerStatus {
        /// Who.
        peer: PeerId,
        /// Its status.
        status: Status,
    },
    /// The answer to request `id`.
    Response {
        /// Who answered.
        peer: PeerId,
        /// Which request.
        id: ReqId,
        /// The decoded answer.
        response: Response,
    },
    /// Request `id` failed: timeout, transport error, or an answer that did not decode.
    Failed {
        /// The peer asked.
        peer: PeerId,
        /// Which request.
        id: ReqId,
    },
    /// The chain's best tip moved (or this is the starting point).
    LocalTip {
        /// Our status now.
        status: Status,
        /// Our block locator now.
        locator: Vec<BlockHash>,
    },
    /// The chain service finished a [`Action::Submit`].
    Submitted {
        /// Whether every block was accepted (stored, on any branch, or already known).
        ok: bool,
    },
    /// Time to ask every peer for its status again.
    Refresh,
    /// A gossiped block's parent is unknown: fetch its ancestors from the relayer.
    Orphan {
        /// The relayer.
        peer: PeerId,
        /// The missing block.
        missing_parent: BlockHash,
    },
}

/// What the manager wants done.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Send `request` to `peer`; report the answer as [`Input::Response`] or
    /// [`Input::Failed`] with the same `id`.
    Send {
        /// To whom.
        peer: PeerId,
        /// Correlates the answer.
        id: ReqId,
        /// What to send.
        request: Request,
    },
    /// Disconnect `peer` (and block it, when `block`).
    Disconnect {
        /// Who.
        peer: PeerId,
        /// Also put it on the block list (it is on another chain, not merely silent).
        block: bool,
        /// Why (for the log).
        reason: &'static str,
    },
    /// Hand these blocks, in order, to the chain service; then report
    /// [`Input::Submitted`].
    Submit {
        /// Who served them (blamed if they are invalid).
        peer: Option<PeerId>,
        /// Blocks in chain order.
        blocks: Vec<Block>,
    },
}

/// Counts the task copies into the node's metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SyncStats {
    /// Headers accepted from peers.
    pub headers: u64,
    /// Blocks received from peers.
    pub blocks: u64,
    /// Requests that failed.
    pub failures: u64,
    /// Peers disconnected for another genesis.
    pub wrong_genesis: u64,
}

#[derive(Debug, Default)]
struct PeerState {
    status: Option<Status>,
    failures: u32,
    in_flight: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pending {
    Status,
    Headers,
    Blocks(u64),
}

#[derive(Debug)]
struct Batch {
    /// (hash, height) in chain order.
    want: Vec<(BlockHash, u64)>,
    got: Vec<Block>,
    req: Option<(ReqId, PeerId)>,
    tried: HashSet<PeerId>,
    /// Who served most of it (blamed if the chain rejects it).
    served_by: Option<PeerId>,
}

impl Batch {
    fn complete(&self) -> bool {
        self.got.len() == self.want.len()
    }

    fn remaining(&self) -> &[(BlockHash, u64)] {
        self.want.get(self.got.len()..).unwrap_or(&[])
    }
}

/// The sync state machine (module docs).
#[derive(Debug)]
pub struct SyncManager {
    cfg: SyncConfig,
    genesis: BlockHash,
    local: Status,
    locator: Vec<BlockHash>,
    peers: HashMap<PeerId, PeerState>,
    next_id: ReqId,
    pending: HashMap<ReqId, (PeerId, Pending)>,
    /// The peer headers are fetched from, while a header sync runs.
    header_peer: Option<PeerId>,
    /// Peers whose headers request failed in this sync: the next header peer is another
    /// one if any other claims more work than us.
    header_failed: HashSet<PeerId>,
    headers_in_flight: bool,
    headers_exhausted: bool,
    /// The last header queued (hash, height): the next request continues from it.
    last_header: Option<(BlockHash, u64)>,
    queue: VecDeque<(BlockHash, u64)>,
    batches: BTreeMap<u64, Batch>,
    next_batch: u64,
    /// `Some` while a submission runs (with the peer that served it, if known).
    submitting: Option<Option<PeerId>>,
    stats: SyncStats,
    out: Vec<Action>,
}

impl SyncManager {
    /// A manager for the chain with genesis `genesis`, starting at `local` (from the store:
    /// a restarted node resumes from its tip).
    #[must_use]
    pub fn new(
        cfg: SyncConfig,
        genesis: BlockHash,
        local: Status,
        locator: Vec<BlockHash>,
    ) -> Self {
        Self {
            cfg,
            genesis,
            local,
            locator,
            peers: HashMap::new(),
            next_id: 0,
            pending: HashMap::new(),
            header_peer: None,
            header_failed: HashSet::new(),
            headers_in_flight: false,
            headers_exhausted: false,
            last_header: None,
            queue: VecDeque::new(),
            batches: BTreeMap::new(),
            next_batch: 0,
            submitting: None,
            stats: SyncStats::default(),
            out: Vec::new(),
        }
    }

    /// Our status as the manager knows it (what a `Status` request is answered with).
    #[must_use]
    pub const fn local(&self) -> &Status {
        &self.local
    }

    /// Counters so far.
    #[must_use]
    pub const fn stats(&self) -> SyncStats {
        self.stats
    }

    /// Whether a sync is running (headers or blocks outstanding).
    #[must_use]
    pub fn is_syncing(&self) -> bool {
        self.header_peer.is_some()
            || !self.queue.is_empty()
            || !self.batches.is_empty()
            || self.submitting.is_some()
    }

    /// Peers with a known status.
    #[must_use]
    pub fn peer_statuses(&self) -> Vec<(PeerId, Status)> {
        self.peers
            .iter()
            .filter_map(|(p, s)| s.status.map(|st| (*p, st)))
            .collect()
    }

    /// Feeds one input; returns what to do.
    pub fn handle(&mut self, input: Input) -> Vec<Action> {
        match input {
            Input::PeerConnected(peer) => {
                self.peers.entry(peer).or_default();
                let id = self.track(peer, Pending::Status);
                self.out.push(Action::Send {
                    peer,
                    id,
                    request: Request::Status(self.local),
                });
            }
            Input::PeerDisconnected(peer) => self.forget(peer),
            Input::Refresh => {
                let peers: Vec<PeerId> = self.peers.keys().copied().collect();
                for peer in peers {
                    let id = self.track(peer, Pending::Status);
                    self.out.push(Action::Send {
                        peer,
                        id,
                        request: Request::Status(self.local),
                    });
                }
            }
            Input::PeerStatus { peer, status } => self.on_status(peer, status),
            Input::Response { peer, id, response } => self.on_response(peer, id, response),
            Input::Failed { id, .. } => {
                // Unknown ids are requests already given up (their peer disconnected).
                if let Some((p, kind)) = self.pending.remove(&id) {
                    self.on_failure(p, kind);
                }
            }
            Input::LocalTip { status, locator } => {
                self.local = status;
                self.locator = locator;
            }
            Input::Submitted { ok } => {
                let peer = self.submitting.take().flatten();
                if !ok {
                    // The served blocks did not validate: drop what came from this sync
                    // and stop asking the peer that served them.
                    if let Some(p) = peer {
                        self.punish(p);
                    }
                    self.reset_downloads();
                }
            }
            Input::Orphan { peer, .. } => {
                if self.header_peer.is_none() && self.usable(&peer) {
                    self.start_headers(peer);
                }
            }
        }
        self.pump();
        std::mem::take(&mut self.out)
    }

    fn track(&mut self, peer: PeerId, kind: Pending) -> ReqId {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        self.pending.insert(id, (peer, kind));
        id
    }

    fn usable(&self, peer: &PeerId) -> bool {
        self.peers
            .get(peer)
            .is_some_and(|p| p.failures < self.cfg.max_failures)
    }

    fn punish(&mut self, peer: PeerId) {
        if let Some(p) = self.peers.get_mut(&peer) {
            p.failures = self.cfg.max_failures;
        }
    }

    fn on_status(&mut self, peer: PeerId, status: Status) {
        if status.genesis != self.genesis {
            self.stats.wrong_genesis += 1;
            self.forget(peer);
            self.out.push(Action::Disconnect {
                peer,
                block: true,
                reason: "another genesis",
            });
            return;
        }
        self.peers.entry(peer).or_default().status = Some(status);
    }

    /// Removes a peer; its outstanding requests become retryable.
    fn forget(&mut self, peer: PeerId) {
        self.peers.remove(&peer);
        let ids: Vec<ReqId> = self
            .pending
            .iter()
            .filter(|(_, (p, _))| *p == peer)
            .map(|(id, _)| *id)
            .collect();
        for id in ids {
            if let Some((p, kind)) = self.pending.remove(&id) {
                self.release(p, kind);
            }
        }
    }

    /// Frees what a finished or failed request held.
    fn release(&mut self, peer: PeerId, kind: Pending) {
        match kind {
            Pending::Status => {}
            Pending::Headers => {
                self.headers_in_flight = false;
                if self.header_peer == Some(peer) {
                    self.header_peer = None;
                }
            }
            Pending::Blocks(seq) => {
                if let Some(p) = self.peers.get_mut(&peer) {
                    p.in_flight = p.in_flight.saturating_sub(1);
                }
                if let Some(b) = self.batches.get_mut(&seq) {
                    b.req = None;
                }
            }
        }
    }

    /// Counts a failure against `peer` (after enough, it is no longer asked).
    fn fault(&mut self, peer: PeerId) {
        self.stats.failures += 1;
        if let Some(p) = self.peers.get_mut(&peer) {
            p.failures = p.failures.saturating_add(1);
        }
    }

    fn on_failure(&mut self, peer: PeerId, kind: Pending) {
        self.fault(peer);
        if kind == Pending::Headers {
            self.header_failed.insert(peer);
        }
        let known = self.peers.get(&peer).is_some_and(|p| p.status.is_some());
        if kind == Pending::Status && !known {
            // No status ever: the peer does not speak this chain's sync protocol (a node of
            // another genesis names another protocol, so its requests fail, not mismatch).
            self.forget(peer);
            self.out.push(Action::Disconnect {
                peer,
                block: false,
                reason: "no status (another chain?)",
            });
            return;
        }
        if let Pending::Blocks(seq) = kind
            && let Some(b) = self.batches.get_mut(&seq)
        {
            b.tried.insert(peer);
        }
        self.release(peer, kind);
    }

    fn on_response(&mut self, peer: PeerId, id: ReqId, response: Response) {
        let Some((asked, kind)) = self.pending.remove(&id) else {
            return; // late answer to a request already given up
        };
        if asked != peer {
            self.pending.insert(id, (asked, kind));
            return;
        }
        match (kind, response) {
            (Pending::Status, Response::Status(s)) => self.on_status(peer, s),
            (Pending::Headers, Response::Headers(hs)) => {
                self.release(peer, kind);
                if self.accept_headers(&hs) {
                    self.header_peer = Some(peer);
                } else {
                    self.fault(peer);
                    self.header_peer = None;
                }
            }
            (Pending::Blocks(seq), Response::Blocks(bs)) => {
                self.release(peer, kind);
                let Some(batch) = self.batches.get_mut(&seq) else {
                    return;
                };
                let before = batch.got.len();
                for b in bs {
                    let Some((want, _)) = batch.remaining().first() else {
                        break;
                    };
                    if b.hash() != *want {
                        break;
                    }
                    batch.got.push(b);
                }
                let added = batch.got.len() - before;
                self.stats.blocks += added as u64;
                if added == 0 {
                    batch.tried.insert(peer);
                    self.fault(peer);
                } else {
                    batch.served_by = Some(peer);
                }
            }
            (kind, _) => {
                // Wrong kind of answer (an Error code included): treat as a failure.
                self.on_failure(peer, kind);
            }
        }
    }

    /// Checks and queues a headers page; `false` if it is malformed (does not link, bad
    /// proof of work, too long).
    fn accept_headers(&mut self, hs: &[SealedHeader]) -> bool {
        if hs.len() > MAX_HEADERS as usize {
            return false;
        }
        let mut prev = self.last_header;
        for h in hs {
            if let Some((ph, height)) = prev
                && (h.parent != ph || h.height != height.saturating_add(1))
            {
                return false;
            }
            let pow_ok =
                Target::from_compact(h.target).is_ok_and(|t| t.is_met_by(h.hash().as_bytes()));
            if !pow_ok {
                return false;
            }
            prev = Some((h.hash(), h.height));
        }
        self.stats.headers += hs.len() as u64;
        if hs.len() < MAX_HEADERS as usize {
            self.headers_exhausted = true;
        }
        for h in hs {
            self.queue.push_back((h.hash(), h.height));
        }
        self.last_header = prev;
        true
    }

    fn start_headers(&mut self, peer: PeerId) {
        self.header_peer = Some(peer);
        self.headers_exhausted = false;
    }

    fn reset_downloads(&mut self) {
        self.queue.clear();
        self.batches.clear();
        self.last_header = None;
        self.header_peer = None;
        self.headers_exhausted = false;
        let stale: Vec<ReqId> = self
            .pending
            .iter()
            .filter(|(_, (_, k))| *k != Pending::Status)
            .map(|(id, _)| *id)
            .collect();
        for id in stale {
            if let Some((p, kind)) = self.pending.remove(&id) {
                self.release(p, kind);
            }
        }
        self.headers_in_flight = false;
    }

    /// Issues what can be issued: a header sync target, the next headers request, block
    /// batches, the next in-order submission.
    fn pump(&mut self) {
        // A header sync with a peer that vanished or keeps failing ends.
        if let Some(p) = self.header_peer
            && !self.usable(&p)
        {
            self.header_peer = None;
        }
        // Done with the current header peer?
        if let Some(p) = self.header_peer
            && self.headers_exhausted
            && self.queue.is_empty()
            && self.batches.is_empty()
            && self.submitting.is_none()
        {
            self.header_peer = None;
            self.last_header = None;
            self.header_failed.clear();
            // What it claimed is reached (or was a lie, or stale): wait for a new status.
            if let Some(st) = self.peers.get_mut(&p).and_then(|s| s.status.as_mut()) {
                st.total_work = st.total_work.min(self.local.total_work);
            }
        }
        if self.header_peer.is_none() {
            let best = self
                .peers
                .iter()
                .filter(|(p, _)| self.usable(p))
                .filter_map(|(p, s)| s.status.map(|st| (*p, st.total_work)))
                .filter(|(_, w)| *w > self.local.total_work)
                .max_by_key(|(p, w)| (!self.header_failed.contains(p), *w));
            if let Some((p, _)) = best {
                self.start_headers(p);
            }
        }
        self.request_headers();
        self.request_blocks();
        self.submit_ready();
    }

    fn request_headers(&mut self) {
        let Some(peer) = self.header_peer else {
            return;
        };
        let queued = self.queue.len() + self.batches.values().map(|b| b.want.len()).sum::<usize>();
        if self.headers_in_flight || self.headers_exhausted || queued >= self.cfg.max_queued_headers
        {
            return;
        }
        let mut locator: Vec<BlockHash> = self.last_header.map(|(h, _)| h).into_iter().collect();
        locator.extend(self.locator.iter().copied());
        if locator.len() > MAX_LOCATOR {
            // Keep genesis as the last resort when the merged locator is cut.
            locator.truncate(MAX_LOCATOR - 1);
            locator.push(self.genesis);
        }
        let id = self.track(peer, Pending::Headers);
        self.headers_in_flight = true;
        self.out.push(Action::Send {
            peer,
            id,
            request: Request::GetHeaders {
                locator,
                max: MAX_HEADERS,
            },
        });
    }

    /// Picks a peer for a batch whose highest block is at `height`: usable, not tried for
    /// it, under its in-flight cap, claiming at least that height; fewest in flight first,
    /// the header peer on ties.
    fn pick_peer(&self, height: u64, tried: &HashSet<PeerId>) -> Option<PeerId> {
        self.peers
            .iter()
            .filter(|(p, s)| {
                self.eligible(p, height, tried) && s.in_flight < self.cfg.max_in_flight_per_peer
            })
            .min_by_key(|(p, s)| (s.in_flight, Some(**p) != self.header_peer))
            .map(|(p, _)| *p)
    }

    /// Whether `peer` may be asked for blocks up to `height` (ignoring its in-flight cap).
    fn eligible(&self, peer: &PeerId, height: u64, tried: &HashSet<PeerId>) -> bool {
        self.usable(peer)
            && !tried.contains(peer)
            && (Some(*peer) == self.header_peer
                || self
                    .peers
                    .get(peer)
                    .and_then(|s| s.status)
                    .is_some_and(|st| st.height >= height))
    }

    fn request_blocks(&mut self) {
        // New batches from the queue, up to the batch cap.
        while self.batches.len() < self.cfg.max_batches && !self.queue.is_empty() {
            let n = self.cfg.blocks_per_request.min(self.queue.len());
            let want: Vec<(BlockHash, u64)> = self.queue.drain(..n).collect();
            self.batches.insert(
                self.next_batch,
                Batch {
                    want,
                    got: Vec::new(),
                    req: None,
                    tried: HashSet::new(),
                    served_by: None,
                },
            );
            self.next_batch += 1;
        }
        // Every batch without a request gets one, if a peer can take it.
        let idle: Vec<u64> = self
            .batches
            .iter()
            .filter(|(_, b)| b.req.is_none() && !b.complete())
            .map(|(s, _)| *s)
            .collect();
        let mut dead = false;
        for seq in idle {
            let Some(b) = self.batches.get(&seq) else {
                continue;
            };
            let top = b.want.last().map_or(0, |(_, h)| *h);
            let hashes: Vec<BlockHash> = b.remaining().iter().map(|(h, _)| *h).collect();
            let Some(peer) = self.pick_peer(top, &b.tried) else {
                // Nobody left to ask for this batch: give the sync up (a later status or
                // orphan restarts it from the chain's new locator). Peers at their
                // in-flight cap only make it wait.
                dead |= !self.peers.keys().any(|p| self.eligible(p, top, &b.tried));
                continue;
            };
            let id = self.track(peer, Pending::Blocks(seq));
            if let Some(p) = self.peers.get_mut(&peer) {
                p.in_flight += 1;
            }
            if let Some(b) = self.batches.get_mut(&seq) {
                b.req = Some((id, peer));
            }
            self.out.push(Action::Send {
                peer,
                id,
                request: Request::GetBlocks { hashes },
            });
        }
        if dead {
            self.reset_downloads();
        }
    }

    fn submit_ready(&mut self) {
        if self.submitting.is_some() {
            return;
        }
        let Some(entry) = self.batches.first_entry() else {
            return;
        };
        if !entry.get().complete() {
            return;
        }
        let batch = entry.remove();
        let peer = batch.served_by.or(self.header_peer);
        self.submitting = Some(peer);
        self.out.push(Action::Submit {
            peer,
            blocks: batch.got,
        });
    }
}
