//! The mempool: signed updates waiting to be mined, owned by one tokio task and reached
//! through a cloneable [`MempoolHandle`] (values over channels, no shared locks).
//!
//! Data flow: gossip (router, [`MempoolHandle::insert_from`]) or the local worker
//! ([`MempoolHandle::insert`]): cheap checks first in the task (duplicate, already mined,
//! base allowed for a child of the tip, one update per pseudonym per base), then chain's
//! own per-message rules (`validate::check_msg`: chain id, length, finite, norm, stats,
//! signature) on a blocking thread, then insertion (the cheap checks again: the pool may
//! have moved meanwhile).
//! The miner reads [`MempoolHandle::candidates`] and watches [`PoolStatus`]; compact-block
//! reconstruction reads [`MempoolHandle::get_many`].
//!
//! Bounded in count and bytes; keyed by MsgId; indexed by base. The tip watch evicts
//! messages whose base left the staleness window; [`ChainEvent`]s remove what the chain
//! now carries (remembered until its base leaves the window, so a late gossip copy is not
//! mined twice) and re-admit what a reorg returned.
//!
//! Fair under flooding. Every message remembers its [`Origin`]: the local worker (or a
//! reorg), or the peer that relayed it. A valid update costs a peer nothing to make (a
//! fresh key, small values), so one peer can offer thousands a second; a pool that kept
//! the first comers would then hold only that peer's updates and refuse the local
//! worker's own. When the pool is full, a local message evicts the newest message of the
//! peer holding the most, and a peer's message evicts one of a peer holding more than it
//! does; and [`MempoolHandle::candidates`] hands the miner the local messages first, then
//! one per relaying peer in turn, the heaviest (under share weights) or those on the tip
//! (without) ahead of the rest (what the block will carry: the template keeps at most
//! `max_updates`).

use std::collections::{HashMap, HashSet};
use std::sync::Arc;

use libp2p::PeerId;
use swarm_chain::genesis::Genesis;
use swarm_chain::hash::{BlockHash, MsgId};
use swarm_chain::header::SealedHeader;
use swarm_chain::share::{check_shares, weight};
use swarm_chain::update::{Pseudonym, UpdateMsg};
use swarm_chain::validate::check_msg;
use swarm_chain::{ChainError, Encode};
use tokio::sync::{mpsc, oneshot, watch};
use tracing::debug;

use crate::NodeError;
use crate::chain_service::{ChainEvent, ChainHandle, Tip};
use crate::early_updates::EarlyUpdates;
use crate::mined_ids::MinedIds;
use crate::supervisor::Essential;

const REQUEST_QUEUE: usize = 256;

/// Size bounds of the pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MempoolConfig {
    /// Most messages held.
    pub max_count: usize,
    /// Most encoded bytes held.
    pub max_bytes: usize,
}

impl MempoolConfig {
    /// Room for four full blocks per base in the staleness window, at most 256 MiB.
    #[must_use]
    pub fn for_genesis(genesis: &Genesis) -> Self {
        let l = genesis.limits();
        let per_base = usize::try_from(l.max_updates).unwrap_or(usize::MAX);
        let bases = usize::try_from(l.staleness_blocks)
            .unwrap_or(0)
            .saturating_add(1);
        let max_count = per_base.saturating_mul(bases).saturating_mul(4).max(64);
        let msg = usize::try_from(l.max_msg_bytes).unwrap_or(usize::MAX);
        Self {
            max_count,
            max_bytes: max_count.saturating_mul(msg).min(256 << 20),
        }
    }
}

/// Who handed the pool an update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Origin {
    /// The local worker, or a reorg returning a message the best chain carried.
    Local,
    /// The peer that relayed it on the updates topic (not necessarily its author).
    Peer(PeerId),
}

/// What happened to an offered update.
#[derive(Debug)]
pub enum Admission {
    /// Stored (and, from gossip, worth forwarding).
    Added,
    /// Already held.
    Duplicate,
    /// Already in the best chain.
    AlreadyMined,
    /// Its base is not the tip or one of the ancestors a child of the tip may build on
    /// (too old, on another branch, or not known yet).
    NotForTip,
    /// Not for the tip either, but parked ([`crate::early_updates`]): offered again,
    /// through every check, if its base becomes one a child of the tip may build on.
    Early,
    /// Another update of the same pseudonym on the same base is held.
    PseudonymTaken,
    /// The pool is full of updates at least as useful.
    Full,
    /// It breaks a per-message rule: the sender is misbehaving.
    Invalid(ChainError),
}

impl Admission {
    /// Whether the update broke a rule (gossip verdict Reject).
    #[must_use]
    pub const fn is_invalid(&self) -> bool {
        matches!(self, Self::Invalid(_))
    }

    /// Whether it was stored (gossip verdict Accept).
    #[must_use]
    pub const fn is_added(&self) -> bool {
        matches!(self, Self::Added)
    }
}

/// A summary the miner and RPC watch; `version` changes on every insertion or removal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolStatus {
    /// The tip the pool is aligned with.
    pub tip: BlockHash,
    /// Messages a child of `tip` may carry.
    pub for_tip: usize,
    /// The weight (§3.11; the count without a share rule) of the heaviest block a child of
    /// `tip` could carry now: its `max_updates` heaviest candidates. The miner restarts a
    /// search whose template weighs less, so updates that arrive after a block's slots
    /// were filled by lighter ones (e.g. pseudonyms of one share each) still enter it.
    pub best_weight: u64,
    /// Messages held.
    pub count: usize,
    /// Encoded bytes held.
    pub bytes: usize,
    /// Change counter.
    pub version: u64,
}

enum Request {
    Precheck(
        MsgId,
        BlockHash,
        Pseudonym,
        oneshot::Sender<Result<(Window, u64), Admission>>,
    ),
    Insert(Box<UpdateMsg>, Origin, oneshot::Sender<Admission>),
    Park(Box<UpdateMsg>, Origin, oneshot::Sender<Admission>),
    Get(Vec<MsgId>, oneshot::Sender<Vec<Option<UpdateMsg>>>),
    IdsFor(BlockHash, oneshot::Sender<Vec<MsgId>>),
    Candidates(BlockHash, oneshot::Sender<Vec<UpdateMsg>>),
    WasMined(MsgId, oneshot::Sender<Option<bool>>),
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("mempool request")
    }
}

/// The tip's allowed bases and the oldest one's parent, by hash (rule 6d's headers).
type Window = Arc<HashMap<BlockHash, SealedHeader>>;

/// Cloneable async access to the mempool task.
#[derive(Debug, Clone)]
pub struct MempoolHandle {
    tx: mpsc::Sender<Request>,
    status: watch::Receiver<PoolStatus>,
    genesis: Arc<Genesis>,
}

struct Entry {
    msg: UpdateMsg,
    bytes: usize,
    seq: u64,
    origin: Origin,
}

struct Pool {
    cfg: MempoolConfig,
    /// Genesis `max_updates`: how many candidates a block can use.
    max_updates: u32,
    entries: HashMap<MsgId, Entry>,
    by_base: HashMap<BlockHash, HashSet<MsgId>>,
    pseudonyms: HashSet<(BlockHash, Pseudonym)>,
    /// Messages held per origin.
    per_origin: HashMap<Origin, usize>,
    /// Messages in the best chain whose base is still inside the window.
    mined: HashMap<MsgId, BlockHash>,
    /// Messages in the best chain lately, window or not.
    mined_lately: MinedIds,
    tip: BlockHash,
    /// The height of a block on the tip: an update's share weight is counted for it.
    next_height: u64,
    allowed: Arc<HashSet<BlockHash>>,
    window: Window,
    /// Updates whose base is not allowed yet.
    early: EarlyUpdates,
    genesis: Arc<Genesis>,
    bytes: usize,
    seq: u64,
    version: u64,
}

/// Starts the mempool task. It follows `tip` and `events` from the chain service and
/// ends when every handle is dropped.
#[must_use]
pub fn spawn(
    genesis: Arc<Genesis>,
    cfg: MempoolConfig,
    tip: watch::Receiver<Tip>,
    events: mpsc::Receiver<ChainEvent>,
    essential: Essential,
) -> MempoolHandle {
    let (tx, rx) = mpsc::channel(REQUEST_QUEUE);
    let current = tip.borrow().clone();
    let pool = Pool {
        cfg,
        max_updates: genesis.limits().max_updates,
        entries: HashMap::new(),
        by_base: HashMap::new(),
        pseudonyms: HashSet::new(),
        per_origin: HashMap::new(),
        mined: HashMap::new(),
        mined_lately: MinedIds::default(),
        tip: current.info.hash,
        next_height: current.info.height.saturating_add(1),
        allowed: current.allowed_bases,
        window: current.window,
        early: EarlyUpdates::default(),
        genesis: Arc::clone(&genesis),
        bytes: 0,
        seq: 0,
        version: 0,
    };
    let (status_tx, status_rx) = watch::channel(pool.status(None));
    // Weak: the task re-offers parked updates through a handle of its own, which must not
    // keep it alive once every outside handle is gone.
    let readmit = Readmit {
        tx: tx.downgrade(),
        status: status_rx.clone(),
        genesis: Arc::clone(&genesis),
    };
    tokio::spawn(run(pool, rx, tip, events, status_tx, readmit, essential));
    MempoolHandle {
        tx,
        status: status_rx,
        genesis,
    }
}

/// What the task needs to offer parked updates again (a handle without a strong sender).
struct Readmit {
    tx: mpsc::WeakSender<Request>,
    status: watch::Receiver<PoolStatus>,
    genesis: Arc<Genesis>,
}

impl Readmit {
    /// Offers `ready` again through the full admission path, off the pool's task (the
    /// checks run on a blocking thread and end in a request to this task).
    fn offer(&self, ready: Vec<(UpdateMsg, Origin)>) {
        if ready.is_empty() {
            return;
        }
        let Some(tx) = self.tx.upgrade() else { return };
        let handle = MempoolHandle {
            tx,
            status: self.status.clone(),
            genesis: Arc::clone(&self.genesis),
        };
        tokio::spawn(async move {
            for (msg, origin) in ready {
                let id = msg.id();
                match handle.insert_from(msg, origin).await {
                    Ok(a) => debug!(%id, admission = ?a, "parked update offered again"),
                    Err(_) => return,
                }
            }
        });
    }
}

async fn run(
    mut pool: Pool,
    mut rx: mpsc::Receiver<Request>,
    mut tip: watch::Receiver<Tip>,
    mut events: mpsc::Receiver<ChainEvent>,
    status: watch::Sender<PoolStatus>,
    readmit: Readmit,
    _essential: Essential,
) {
    let mut tip_open = true;
    let mut events_open = true;
    loop {
        tokio::select! {
            req = rx.recv() => match req {
                Some(req) => {
                    // Follow a pending tip change first: a worker that just read the new
                    // tip from the same watch must find its base allowed here.
                    if tip_open && tip.has_changed().unwrap_or(false) {
                        let t = tip.borrow_and_update().clone();
                        readmit.offer(pool.retip(&t));
                    }
                    pool.serve(req);
                }
                None => break,
            },
            changed = tip.changed(), if tip_open => {
                if changed.is_ok() {
                    let t = tip.borrow_and_update().clone();
                    readmit.offer(pool.retip(&t));
                } else {
                    tip_open = false;
                }
            }
            ev = events.recv(), if events_open => match ev {
                Some(ev) => pool.chain_event(ev),
                None => events_open = false,
            },
        }
        status.send_if_modified(|s| {
            let new = pool.status(Some(s));
            let changed = *s != new;
            *s = new;
            changed
        });
    }
}

impl Pool {
    /// The summary. `prev`, the one last sent, lends its `best_weight` when `version` is
    /// unchanged (nothing added, removed or retipped since), so a request that changes
    /// nothing does not weigh the pool again.
    fn status(&self, prev: Option<&PoolStatus>) -> PoolStatus {
        let best_weight = match prev {
            Some(p) if p.version == self.version => p.best_weight,
            _ => self.best_weight(),
        };
        PoolStatus {
            tip: self.tip,
            for_tip: self
                .allowed
                .iter()
                .filter_map(|b| self.by_base.get(b))
                .map(HashSet::len)
                .sum(),
            best_weight,
            count: self.entries.len(),
            bytes: self.bytes,
            version: self.version,
        }
    }

    /// See [`PoolStatus::best_weight`].
    fn best_weight(&self) -> u64 {
        let max = usize::try_from(self.max_updates).unwrap_or(usize::MAX);
        let mut weights: Vec<u64> = self
            .allowed
            .iter()
            .filter_map(|b| self.by_base.get(b))
            .flatten()
            .filter_map(|id| self.entries.get(id))
            .map(|e| weight(&self.genesis, &e.msg, self.next_height))
            .collect();
        if weights.len() > max {
            weights.select_nth_unstable_by(max, |a, b| b.cmp(a));
            weights.truncate(max);
        }
        weights.iter().fold(0u64, |sum, &w| sum.saturating_add(w))
    }

    fn serve(&mut self, req: Request) {
        match req {
            Request::Precheck(id, base, pseudonym, reply) => {
                let verdict = match self.precheck(id, base, &pseudonym) {
                    Some(refused) => Err(refused),
                    None => Ok((Arc::clone(&self.window), self.next_height)),
                };
                let _ = reply.send(verdict);
            }
            Request::Insert(msg, origin, reply) => {
                let _ = reply.send(self.insert(*msg, origin));
            }
            Request::Park(msg, origin, reply) => {
                let _ = reply.send(self.park(*msg, origin));
            }
            Request::Get(ids, reply) => {
                // Parked updates too: a compact block naming one is rebuilt without a
                // fetch (the block's validation checks every message).
                let out = ids
                    .iter()
                    .map(|id| {
                        self.entries
                            .get(id)
                            .map(|e| e.msg.clone())
                            .or_else(|| self.early.get(id).cloned())
                    })
                    .collect();
                let _ = reply.send(out);
            }
            Request::IdsFor(base, reply) => {
                let ids = self
                    .by_base
                    .get(&base)
                    .map(|s| s.iter().copied().collect())
                    .unwrap_or_default();
                let _ = reply.send(ids);
            }
            Request::Candidates(parent, reply) => {
                let _ = reply.send(self.candidates(parent));
            }
            Request::WasMined(id, reply) => {
                let _ = reply.send(self.mined_lately.get(&id));
            }
        }
    }

    fn precheck(&self, id: MsgId, base: BlockHash, pseudonym: &Pseudonym) -> Option<Admission> {
        if self.entries.contains_key(&id) {
            Some(Admission::Duplicate)
        } else if self.mined.contains_key(&id) {
            Some(Admission::AlreadyMined)
        } else if !self.allowed.contains(&base) {
            Some(Admission::NotForTip)
        } else if self.pseudonyms.contains(&(base, *pseudonym)) {
            Some(Admission::PseudonymTaken)
        } else {
            None
        }
    }

    /// Parks a message found not for the tip whose base the chain does not hold, unless
    /// the tip now allows its base (then it is refused as before: offered again, it goes
    /// through).
    fn park(&mut self, msg: UpdateMsg, origin: Origin) -> Admission {
        if self.allowed.contains(&msg.base()) || self.mined.contains_key(&msg.id()) {
            return Admission::NotForTip;
        }
        let staleness = self.genesis.limits().staleness_blocks;
        let expires = self
            .next_height
            .saturating_add(u64::from(staleness))
            .saturating_add(2);
        if self.early.park(msg, origin, expires) {
            Admission::Early
        } else {
            Admission::NotForTip
        }
    }

    /// Inserts a message that passed `check_msg`.
    fn insert(&mut self, msg: UpdateMsg, origin: Origin) -> Admission {
        let (id, base) = (msg.id(), msg.base());
        if let Some(a) = self.precheck(id, base, msg.pseudonym()) {
            return a;
        }
        let bytes = msg.encoded_len();
        while self.entries.len() >= self.cfg.max_count
            || self.bytes.saturating_add(bytes) > self.cfg.max_bytes
        {
            if !self.evict_one_below(base) && !self.evict_for(origin) {
                return Admission::Full;
            }
        }
        self.seq = self.seq.wrapping_add(1);
        self.version = self.version.wrapping_add(1);
        self.pseudonyms.insert((base, *msg.pseudonym()));
        self.by_base.entry(base).or_default().insert(id);
        self.bytes = self.bytes.saturating_add(bytes);
        *self.per_origin.entry(origin).or_insert(0) += 1;
        self.entries.insert(
            id,
            Entry {
                msg,
                bytes,
                seq: self.seq,
                origin,
            },
        );
        Admission::Added
    }

    /// Makes room for a message of `origin` in a pool full of useful messages: evicts the
    /// newest message of the peer holding the most, if that peer holds more than `origin`
    /// would after the insertion (a local message always wins over a peer's). Returns
    /// false when no peer holds more than its share.
    fn evict_for(&mut self, origin: Origin) -> bool {
        let mine = match origin {
            Origin::Local => 0,
            Origin::Peer(_) => self.per_origin.get(&origin).copied().unwrap_or(0),
        };
        let heaviest = self
            .per_origin
            .iter()
            .filter(|(o, _)| matches!(o, Origin::Peer(_)) && **o != origin)
            .max_by_key(|(_, n)| **n)
            .map(|(o, n)| (*o, *n));
        let Some((victim_origin, held)) = heaviest else {
            return false;
        };
        if held <= mine.saturating_add(1) {
            return false;
        }
        let victim = self
            .entries
            .iter()
            .filter(|(_, e)| e.origin == victim_origin)
            .max_by_key(|(_, e)| e.seq)
            .map(|(id, _)| *id);
        match victim {
            Some(id) => {
                self.remove(&id);
                true
            }
            None => false,
        }
    }

    /// Evicts the oldest message not based on the tip (or on `base` when `base` is not
    /// the tip, the oldest of an older base). Returns false when nothing is less useful
    /// than a message on `base`.
    fn evict_one_below(&mut self, base: BlockHash) -> bool {
        let victim = self
            .entries
            .iter()
            .filter(|(_, e)| e.msg.base() != self.tip && (base == self.tip || e.msg.base() != base))
            .min_by_key(|(_, e)| e.seq)
            .map(|(id, _)| *id);
        match victim {
            Some(id) => {
                self.remove(&id);
                true
            }
            None => false,
        }
    }

    fn remove(&mut self, id: &MsgId) -> Option<UpdateMsg> {
        let e = self.entries.remove(id)?;
        let base = e.msg.base();
        if let Some(set) = self.by_base.get_mut(&base) {
            set.remove(id);
            if set.is_empty() {
                self.by_base.remove(&base);
            }
        }
        self.pseudonyms.remove(&(base, *e.msg.pseudonym()));
        if let Some(n) = self.per_origin.get_mut(&e.origin) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.per_origin.remove(&e.origin);
            }
        }
        self.bytes = self.bytes.saturating_sub(e.bytes);
        self.version = self.version.wrapping_add(1);
        Some(e.msg)
    }

    fn candidates(&self, parent: BlockHash) -> Vec<UpdateMsg> {
        // Not aligned with the tip: everything; the template filter (chain's
        // allowed_bases) decides.
        if parent != self.tip {
            return self.entries.values().map(|e| e.msg.clone()).collect();
        }
        // Aligned: what a child of the tip may carry, local first, then one per relaying
        // peer in turn (oldest first within each), then ordered for the block below.
        let mut groups: HashMap<Origin, Vec<&Entry>> = HashMap::new();
        for e in self
            .entries
            .values()
            .filter(|e| self.allowed.contains(&e.msg.base()))
        {
            groups.entry(e.origin).or_default().push(e);
        }
        let mut local = groups.remove(&Origin::Local).unwrap_or_default();
        local.sort_by_key(|e| e.seq);
        let mut peers: Vec<Vec<&Entry>> = groups.into_values().collect();
        for g in &mut peers {
            g.sort_by_key(|e| std::cmp::Reverse(e.seq));
        }
        // Peers whose oldest message is oldest go first.
        peers.sort_by_key(|g| g.last().map_or(u64::MAX, |e| e.seq));
        let max = usize::try_from(self.max_updates).unwrap_or(usize::MAX);
        let mut out: Vec<UpdateMsg> = local.iter().map(|e| e.msg.clone()).collect();
        while peers.iter().any(|g| !g.is_empty()) {
            for g in &mut peers {
                if let Some(e) = g.pop() {
                    out.push(e.msg.clone());
                }
            }
        }
        // Every candidate competes, the order above breaking ties (stable sorts). Weighted
        // by shares: the heaviest first, so an update split over pseudonyms only loses (and
        // a stale one, whose older shares no longer count, is lighter). Unweighted: those
        // on the tip first, so a block full of late updates does not push the fresh ones
        // into the next block, late in turn.
        if self.genesis.limits().shares.is_some() {
            out.sort_by_key(|m| std::cmp::Reverse(weight(&self.genesis, m, self.next_height)));
        } else {
            out.sort_by_key(|m| m.base() != self.tip);
        }
        out.truncate(max);
        out
    }

    /// Follows the new tip; returns the parked updates whose base it now allows.
    fn retip(&mut self, t: &Tip) -> Vec<(UpdateMsg, Origin)> {
        self.tip = t.info.hash;
        self.next_height = t.info.height.saturating_add(1);
        self.allowed = Arc::clone(&t.allowed_bases);
        self.window = Arc::clone(&t.window);
        // Gone: what no block on the new tip may take (its base, or under a share rule
        // every share, is too old for it).
        let stale: Vec<MsgId> = self
            .entries
            .iter()
            .filter(|(_, e)| {
                !self.allowed.contains(&e.msg.base())
                    || weight(&self.genesis, &e.msg, self.next_height) == 0
            })
            .map(|(id, _)| *id)
            .collect();
        for id in &stale {
            self.remove(id);
        }
        let allowed = Arc::clone(&self.allowed);
        self.mined.retain(|_, base| allowed.contains(base));
        self.version = self.version.wrapping_add(1);
        debug!(tip = %self.tip, evicted = stale.len(), held = self.entries.len(), early = self.early.len(), "mempool follows new tip");
        self.early.take_ready(&self.allowed, self.next_height)
    }

    fn chain_event(&mut self, ev: ChainEvent) {
        match ev {
            ChainEvent::Connected { ids, mined_here } => {
                for (id, base) in ids {
                    self.remove(&id);
                    self.mined.insert(id, base);
                    self.mined_lately.insert(id, mined_here);
                }
            }
            ChainEvent::Returned { msgs } => {
                for m in msgs {
                    // These passed check_msg inside a valid block; only the pool rules
                    // (base window, pseudonym, bounds) apply again.
                    self.mined.remove(&m.id());
                    self.mined_lately.remove(&m.id());
                    let _ = self.insert(m, Origin::Local);
                }
            }
        }
    }
}

impl MempoolHandle {
    async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<T>) -> Request,
    ) -> Result<T, NodeError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(make(tx))
            .await
            .map_err(|_| NodeError::ServiceStopped("mempool"))?;
        rx.await.map_err(|_| NodeError::ServiceStopped("mempool"))
    }

    /// Offers the local worker's update ([`Origin::Local`]; see [`Self::insert_from`]).
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn insert(&self, msg: UpdateMsg) -> Result<Admission, NodeError> {
        self.insert_from(msg, Origin::Local).await
    }

    /// Offers an update from `origin`. The signature and the other per-message rules run
    /// on a blocking thread, and only when the cheap pool checks pass.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn insert_from(
        &self,
        msg: UpdateMsg,
        origin: Origin,
    ) -> Result<Admission, NodeError> {
        self.offer(msg, origin, None).await
    }

    /// As [`Self::insert_from`] for a gossiped update; one not for the tip whose base
    /// `chain` does not hold is parked ([`Admission::Early`]): over a long link an update
    /// often arrives before its base block.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn insert_gossiped(
        &self,
        msg: UpdateMsg,
        origin: Origin,
        chain: &ChainHandle,
    ) -> Result<Admission, NodeError> {
        self.offer(msg, origin, Some(chain)).await
    }

    async fn offer(
        &self,
        msg: UpdateMsg,
        origin: Origin,
        park_unknown_base: Option<&ChainHandle>,
    ) -> Result<Admission, NodeError> {
        let (id, base, pseudonym) = (msg.id(), msg.base(), *msg.pseudonym());
        let (window, height) = match self
            .ask(|r| Request::Precheck(id, base, pseudonym, r))
            .await?
        {
            Ok(found) => found,
            Err(Admission::NotForTip)
                if match park_unknown_base {
                    Some(chain) => !chain.contains(base).await.unwrap_or(true),
                    None => false,
                } =>
            {
                return self.park(msg, origin).await;
            }
            Err(refused) => return Ok(refused),
        };
        let genesis = Arc::clone(&self.genesis);
        let (msg, checked) = tokio::task::spawn_blocking(move || {
            // Rule 6d against the base the precheck allowed (the insert re-checks the base),
            // for a block on the tip.
            let r = check_msg(&genesis, &msg, 0).and_then(|()| match window.get(&msg.base()) {
                Some(base) => {
                    check_shares(&genesis, base, |h| window.get(h).copied(), &msg, 0, height)
                }
                None => Ok(()),
            });
            (msg, r)
        })
        .await
        .map_err(|_| NodeError::ServiceStopped("mempool check"))?;
        match checked {
            // Shares too old for a block on the tip: late, not a broken rule (as a base
            // the tip has left behind).
            Err(ChainError::SharesTooOld { .. }) => return Ok(Admission::NotForTip),
            Err(e) => return Ok(Admission::Invalid(e)),
            Ok(()) => {}
        }
        self.ask(|r| Request::Insert(Box::new(msg), origin, r))
            .await
    }

    /// Parks an update found [`Admission::NotForTip`] whose base the chain does not hold
    /// (the caller asked it): [`Admission::Early`], or `NotForTip` if the lot refuses it.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn park(&self, msg: UpdateMsg, origin: Origin) -> Result<Admission, NodeError> {
        self.ask(|r| Request::Park(Box::new(msg), origin, r)).await
    }

    /// Whether a block on the best chain carried this message lately (the last
    /// [`crate::mined_ids::MAX_MINED_IDS`] mined), however old its base: `Some(true)` if
    /// this node mined that block.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn was_mined(&self, id: MsgId) -> Result<Option<bool>, NodeError> {
        self.ask(|r| Request::WasMined(id, r)).await
    }

    /// The held message with this id.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn get(&self, id: MsgId) -> Result<Option<UpdateMsg>, NodeError> {
        Ok(self.get_many(vec![id]).await?.pop().flatten())
    }

    /// The held messages with these ids, in order (`None` where missing): what
    /// compact-block reconstruction asks for.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn get_many(&self, ids: Vec<MsgId>) -> Result<Vec<Option<UpdateMsg>>, NodeError> {
        self.ask(|r| Request::Get(ids, r)).await
    }

    /// Ids of the held messages based on `base`.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn ids_for(&self, base: BlockHash) -> Result<Vec<MsgId>, NodeError> {
        self.ask(|r| Request::IdsFor(base, r)).await
    }

    /// Messages a child of `parent` may carry (all held ones if `parent` is not the
    /// pool's tip; the template filter decides).
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn candidates(&self, parent: BlockHash) -> Result<Vec<UpdateMsg>, NodeError> {
        self.ask(|r| Request::Candidates(parent, r)).await
    }

    /// The genesis whose rules the pool applies.
    #[must_use]
    pub fn genesis(&self) -> &Arc<Genesis> {
        &self.genesis
    }

    /// The current summary.
    #[must_use]
    pub fn status(&self) -> PoolStatus {
        *self.status.borrow()
    }

    /// A receiver that sees every change of the summary (the miner waits on it).
    #[must_use]
    pub fn watch_status(&self) -> watch::Receiver<PoolStatus> {
        self.status.clone()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use swarm_chain::blocktree::TipInfo;
    use swarm_chain::update::{UpdateParts, UpdateStats};
    use swarm_consensus::work::Work;

    use super::*;
    use crate::supervisor::Supervisor;
    use swarm_worker::genesis::{NodeGenesis, build_config, devnet_spec};

    fn genesis() -> Arc<Genesis> {
        let mut spec = devnet_spec(1_700_000_000_000);
        spec.hidden = vec![4];
        // These tests' updates carry no shares and are built as f32.
        spec.shares = None;
        spec.codec = swarm_chain::codec::UpdateCodec::F32;
        let g = NodeGenesis::from_config(build_config(&spec).unwrap()).unwrap();
        Arc::new(g.genesis)
    }

    fn tip_on(g: &Genesis, hash: BlockHash) -> Tip {
        Tip {
            info: TipInfo {
                hash,
                height: 0,
                work: Work::ZERO,
                model_root: g.state().model_root(),
            },
            header: *g.header(),
            state: Arc::new(g.state().clone()),
            allowed_bases: Arc::new([hash].into_iter().collect()),
            window: Arc::new([(hash, *g.header())].into_iter().collect()),
            median_time_past: 0,
            msg_ids: Arc::from([]),
            anchor: 0,
        }
    }

    fn msg(g: &Genesis, base: BlockHash, key: &ed25519_dalek::SigningKey) -> UpdateMsg {
        let n = usize::try_from(g.config().model.param_count).unwrap();
        UpdateMsg::sign_with(
            UpdateParts {
                chain_id: g.chain_id(),
                base,
                pseudonym: [0; 32],
                update: vec![0.01; n],
                samples: 64,
                stats: UpdateStats {
                    episodes: 1,
                    mean_return: 0.0,
                    success_rate: 0.0,
                },
                shares: Vec::new(),
            },
            g.config().codec,
            key,
        )
    }

    #[tokio::test]
    async fn admission_follows_the_block_rules_and_the_tip() {
        let g = genesis();
        let base = g.header().hash();
        let (tip_tx, tip_rx) = watch::channel(tip_on(&g, base));
        let (ev_tx, ev_rx) = mpsc::channel(8);
        let (sup, _exits) = Supervisor::new();
        let cfg = MempoolConfig::for_genesis(&g);
        let pool = spawn(Arc::clone(&g), cfg, tip_rx, ev_rx, sup.guard("mempool"));

        let k1 = crate::worker::fresh_key().unwrap();
        let m1 = msg(&g, base, &k1);
        assert!(pool.insert(m1.clone()).await.unwrap().is_added());
        assert!(matches!(
            pool.insert(m1.clone()).await.unwrap(),
            Admission::Duplicate
        ));
        // Same pseudonym, same base, other content.
        let mut other = msg(&g, base, &k1);
        other = UpdateMsg::sign(
            UpdateParts {
                samples: 65,
                ..other.parts().clone()
            },
            &k1,
        );
        assert!(matches!(
            pool.insert(other).await.unwrap(),
            Admission::PseudonymTaken
        ));
        // A bad signature is invalid (the gossip verdict Reject).
        let k2 = crate::worker::fresh_key().unwrap();
        let forged = UpdateMsg::from_parts(msg(&g, base, &k2).parts().clone(), [7; 64]);
        assert!(pool.insert(forged).await.unwrap().is_invalid());
        // A base a child of the tip may not build on (here: not known yet): parked, not
        // a candidate, but found by id (a compact block naming it rebuilds).
        let early_base = BlockHash::from_bytes([9; 32]);
        let unknown = msg(&g, early_base, &k2);
        assert!(matches!(
            pool.insert(unknown.clone()).await.unwrap(),
            Admission::NotForTip
        ));
        assert!(matches!(
            pool.park(unknown.clone(), Origin::Local).await.unwrap(),
            Admission::Early
        ));
        assert_eq!(pool.get(unknown.id()).await.unwrap(), Some(unknown.clone()));
        assert_eq!(pool.candidates(base).await.unwrap().len(), 1);
        assert_eq!(pool.ids_for(base).await.unwrap(), vec![m1.id()]);

        // Mined: gone, and not re-admitted while its base is in the window.
        ev_tx
            .send(ChainEvent::Connected {
                ids: vec![(m1.id(), base)],
                mined_here: false,
            })
            .await
            .unwrap();
        let m2 = msg(&g, base, &k2);
        assert!(pool.insert(m2.clone()).await.unwrap().is_added());
        assert!(matches!(
            pool.insert(m1.clone()).await.unwrap(),
            Admission::AlreadyMined
        ));
        assert_eq!(pool.get(m1.id()).await.unwrap(), None);
        assert_eq!(pool.get(m2.id()).await.unwrap(), Some(m2.clone()));

        // The tip moves past the window: what was based on the old base leaves.
        let new_tip = BlockHash::from_bytes([5; 32]);
        tip_tx.send_replace(tip_on(&g, new_tip));
        assert_eq!(pool.get(m2.id()).await.unwrap(), None);
        assert!(pool.ids_for(base).await.unwrap().is_empty());
        assert_eq!(
            pool.was_mined(m1.id()).await.unwrap(),
            Some(false),
            "mined by another node, remembered past the window"
        );
        assert_eq!(pool.was_mined(m2.id()).await.unwrap(), None);

        // The parked update's base arrives as the tip: it goes through admission again
        // and becomes a candidate.
        tip_tx.send_replace(tip_on(&g, early_base));
        let mut admitted = false;
        for _ in 0..100 {
            if pool.ids_for(early_base).await.unwrap() == vec![unknown.id()] {
                admitted = true;
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        assert!(admitted, "the parked update was not admitted on its base");
        assert_eq!(pool.candidates(early_base).await.unwrap(), vec![unknown]);
    }

    #[tokio::test]
    async fn a_flooding_peer_cannot_crowd_out_local_or_other_peers_updates() {
        let g = genesis();
        let base = g.header().hash();
        let (_tip_tx, tip_rx) = watch::channel(tip_on(&g, base));
        let (_ev_tx, ev_rx) = mpsc::channel(8);
        let (sup, _exits) = Supervisor::new();
        let cfg = MempoolConfig {
            max_count: 4,
            max_bytes: usize::MAX,
        };
        let pool = spawn(Arc::clone(&g), cfg, tip_rx, ev_rx, sup.guard("mempool"));
        let flooder = Origin::Peer(PeerId::random());
        let honest = Origin::Peer(PeerId::random());
        let fresh = || msg(&g, base, &crate::worker::fresh_key().unwrap());

        let mut flood = Vec::new();
        for _ in 0..4 {
            let m = fresh();
            assert!(
                pool.insert_from(m.clone(), flooder)
                    .await
                    .unwrap()
                    .is_added()
            );
            flood.push(m);
        }
        // Full of one peer's updates: more of them are refused ...
        assert!(matches!(
            pool.insert_from(fresh(), flooder).await.unwrap(),
            Admission::Full
        ));
        // ... but the local worker's and another peer's get in, each evicting the
        // flooder's newest.
        let own = fresh();
        assert!(pool.insert(own.clone()).await.unwrap().is_added());
        let other = fresh();
        assert!(
            pool.insert_from(other.clone(), honest)
                .await
                .unwrap()
                .is_added()
        );
        assert_eq!(pool.ids_for(base).await.unwrap().len(), 4);
        for (i, m) in flood.iter().enumerate() {
            let held = pool.get(m.id()).await.unwrap().is_some();
            assert_eq!(held, i < 2, "flood message {i}");
        }
        // Shares are even now (flooder 2, honest 1 + its new one would be 2): no more
        // evictions for the honest peer.
        assert!(matches!(
            pool.insert_from(fresh(), honest).await.unwrap(),
            Admission::Full
        ));

        // The miner gets the local update first, then one per peer in turn.
        let ids: Vec<MsgId> = pool
            .candidates(base)
            .await
            .unwrap()
            .iter()
            .map(UpdateMsg::id)
            .collect();
        assert_eq!(ids, [own.id(), flood[0].id(), other.id(), flood[1].id()]);
    }

    /// Without share weights the miner gets the updates on the tip before the late ones
    /// (based on the tip's parent), the local one first among equals.
    #[tokio::test]
    async fn unweighted_candidates_put_the_tip_first() {
        let g = genesis();
        let h0 = *g.header();
        let h1 = child(&h0);
        let (_tip_tx, tip_rx) = watch::channel(tip_over(&g, &h1, &[h1, h0]));
        let (_ev_tx, ev_rx) = mpsc::channel(8);
        let (sup, _exits) = Supervisor::new();
        let cfg = MempoolConfig::for_genesis(&g);
        let pool = spawn(Arc::clone(&g), cfg, tip_rx, ev_rx, sup.guard("mempool"));
        let key = || crate::worker::fresh_key().unwrap();
        let peer = Origin::Peer(libp2p::PeerId::random());
        let late = msg(&g, h0.hash(), &key());
        let fresh = msg(&g, h1.hash(), &key());
        let own_late = msg(&g, h0.hash(), &key());
        let own = msg(&g, h1.hash(), &key());
        for m in [&late, &fresh] {
            assert!(pool.insert_from(m.clone(), peer).await.unwrap().is_added());
        }
        for m in [&own_late, &own] {
            assert!(pool.insert(m.clone()).await.unwrap().is_added());
        }
        let ids: Vec<MsgId> = pool
            .candidates(h1.hash())
            .await
            .unwrap()
            .iter()
            .map(UpdateMsg::id)
            .collect();
        assert_eq!(ids, [own.id(), fresh.id(), own_late.id(), late.id()]);
    }

    /// The tip `h` whose window is `window` (its allowed bases, newest first).
    fn tip_over(g: &Genesis, h: &SealedHeader, window: &[SealedHeader]) -> Tip {
        Tip {
            info: TipInfo {
                hash: h.hash(),
                height: h.height,
                work: Work::ZERO,
                model_root: g.state().model_root(),
            },
            header: *h,
            state: Arc::new(g.state().clone()),
            allowed_bases: Arc::new(window.iter().map(SealedHeader::hash).collect()),
            window: Arc::new(window.iter().map(|w| (w.hash(), *w)).collect()),
            median_time_past: 0,
            msg_ids: Arc::from([]),
            anchor: 0,
        }
    }

    /// A header on `parent` standing in for a block (the mempool checks no proof of work).
    fn child(parent: &SealedHeader) -> SealedHeader {
        swarm_chain::share::share_only_header(parent, [1; 32], parent.timestamp_ms + 1).seal()
    }

    /// The devnet genesis (share weights on) with a tiny model and `max_updates`.
    fn weighed_genesis(max_updates: u32) -> Arc<Genesis> {
        let mut spec = devnet_spec(1_700_000_000_000);
        spec.hidden = vec![4];
        spec.max_updates = max_updates;
        let g = NodeGenesis::from_config(build_config(&spec).unwrap()).unwrap();
        Arc::new(g.genesis)
    }

    /// `key`'s update on `base` carrying `n` shares on `on`.
    fn weighed(
        g: &Genesis,
        base: &SealedHeader,
        on: &SealedHeader,
        key: &ed25519_dalek::SigningKey,
        n: usize,
    ) -> UpdateMsg {
        let pseudonym = key.verifying_key().to_bytes();
        let shares = swarm_chain::share::mine(g, on, pseudonym, 0..u64::MAX, n);
        UpdateMsg::sign_with(
            UpdateParts {
                shares,
                ..msg(g, base.hash(), key).parts().clone()
            },
            g.config().codec,
            key,
        )
    }

    /// Under a share rule the mempool weighs an update for a block on its tip: shares
    /// too old for that block make it late (Ignore, not Reject), a new tip evicts what
    /// it no longer weighs, and candidates go heaviest first.
    #[tokio::test]
    async fn under_a_share_rule_weights_count_for_a_block_on_the_tip() {
        let g = weighed_genesis(swarm_worker::genesis::DEVNET_MAX_UPDATES);
        assert!(g.limits().shares.is_some());
        let h0 = *g.header();
        let h1 = child(&h0);
        let h2 = child(&h1);
        let tip = |h: &SealedHeader, window: &[SealedHeader]| tip_over(&g, h, window);
        let (tip_tx, tip_rx) = watch::channel(tip(&h1, &[h1, h0]));
        let (_ev_tx, ev_rx) = mpsc::channel(8);
        let (sup, _exits) = Supervisor::new();
        let cfg = MempoolConfig::for_genesis(&g);
        let pool = spawn(Arc::clone(&g), cfg, tip_rx, ev_rx, sup.guard("mempool"));
        let key = || crate::worker::fresh_key().unwrap();

        // On the tip h1: shares on h1's parent count in a block on h1.
        let on_parent = weighed(&g, &h1, &h0, &key(), 2);
        assert!(pool.insert(on_parent.clone()).await.unwrap().is_added());
        let one = weighed(&g, &h1, &h1, &key(), 1);
        assert!(pool.insert(one.clone()).await.unwrap().is_added());
        let order: Vec<MsgId> = pool
            .candidates(h1.hash())
            .await
            .unwrap()
            .iter()
            .map(UpdateMsg::id)
            .collect();
        assert_eq!(order, [on_parent.id(), one.id()], "heaviest first");

        // The tip moves to h2: a block on it no longer counts shares on h0.
        tip_tx.send_replace(tip(&h2, &[h2, h1, h0]));
        assert_eq!(pool.get(on_parent.id()).await.unwrap(), None, "evicted");
        assert_eq!(pool.get(one.id()).await.unwrap(), Some(one.clone()));
        // Late, not misbehaving: the same kind of update arriving now is not Reject.
        let late = weighed(&g, &h1, &h0, &key(), 2);
        let a = pool.insert(late).await.unwrap();
        assert!(matches!(a, Admission::NotForTip), "{a:?}");
        // Shares on h1 still count for an update based on h1.
        assert!(
            pool.insert(weighed(&g, &h1, &h1, &key(), 2))
                .await
                .unwrap()
                .is_added()
        );
    }

    /// The status carries the weight of the heaviest block the pool could fill: light
    /// updates that took the slots first do not hide a heavier one that arrives later.
    #[tokio::test]
    async fn best_weight_is_the_heaviest_block_the_pool_could_fill() {
        let g = weighed_genesis(2);
        let h0 = *g.header();
        let h1 = child(&h0);
        let (_tip_tx, tip_rx) = watch::channel(tip_over(&g, &h1, &[h1, h0]));
        let (_ev_tx, ev_rx) = mpsc::channel(8);
        let (sup, _exits) = Supervisor::new();
        let cfg = MempoolConfig::for_genesis(&g);
        let pool = spawn(Arc::clone(&g), cfg, tip_rx, ev_rx, sup.guard("mempool"));
        let mut status = pool.watch_status();
        let key = || crate::worker::fresh_key().unwrap();
        let mut expect = async |held: usize, w: u64| {
            let s = tokio::time::timeout(
                std::time::Duration::from_secs(5),
                status.wait_for(|s| s.for_tip == held),
            )
            .await;
            assert!(s.is_ok(), "{:?}, not {held} held", pool.status());
            assert_eq!(pool.status().best_weight, w);
        };
        // Two one-share updates fill both slots: weight 2.
        for _ in 0..2 {
            assert!(
                pool.insert(weighed(&g, &h1, &h1, &key(), 1))
                    .await
                    .unwrap()
                    .is_added()
            );
        }
        expect(2, 2).await;
        // A third light one adds nothing (no slot left)...
        assert!(
            pool.insert(weighed(&g, &h1, &h0, &key(), 1))
                .await
                .unwrap()
                .is_added()
        );
        expect(3, 2).await;
        // ...a two-share one displaces a light one: 2 + 1.
        let heavy = weighed(&g, &h1, &h0, &key(), 2);
        assert!(pool.insert(heavy).await.unwrap().is_added());
        expect(4, 3).await;
    }
}
