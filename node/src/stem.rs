//! The Dandelion++ stem: a node's own update reaches gossip through a random walk of
//! peers first, so the peer that first gossips it (what a spy sees) is not its signer.
//!
//! Where it sits: the worker hands its signed update to [`Stem::send_own`]; the router
//! hands a peer's `Request::Stem` to [`Stem::relay`] and asks [`Stem::seen_on_gossip`]
//! for every gossiped update. Each hop is one request-response on the sync protocol
//! (`wire::Request::Stem`, answered `Taken` once the receiver validated it).
//!
//! Rules (DESIGN.md §4, "Stem"): the signer always passes its update to one random peer.
//! A relay validates it exactly as a gossiped update (into its mempool; one whose base
//! block has not arrived yet is parked, taken, and passed on once the block is in; one
//! whose base is a recent block off the relay's best chain is checked by the
//! per-message rules and passed on without entering the pool; one already mined or
//! based too far back is taken and dropped), answers `Taken`, and then, with
//! probability `fluff`, publishes it on the updates topic; otherwise it passes it to a
//! random peer other than the one it came from. A peer that refuses the hop or does not
//! answer within 5 s is replaced by another, up to three; after that (or with no peer)
//! the node publishes. Every node on the stem keeps an embargo timer: if the update has
//! not come back on gossip when it fires, that node publishes it itself, so a peer that
//! swallows stems cannot keep an update off gossip. A stem that loops back to a node it
//! passed is refused there (`Busy`), signer and relay alike, and the sender tries another
//! peer. A peer whose record ([`record`]) says more than a quarter of the stems it took
//! died there (neither gossiped nor mined by the embargo) is passed over when a hop is
//! chosen. Neither fallback publishes an update the node no longer wants
//! (mined, or gone stale): that would only show who still held it.
//! The signer and the relays hold the update before gossip does; when its gossip copy
//! arrives they forward it like any relay (the router answers `Accept`), so not
//! forwarding does not single out the signer.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use libp2p::PeerId;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use swarm_chain::validate::check_msg;
use swarm_chain::{Encode, UpdateMsg};
use tracing::debug;

use crate::NodeError;
use crate::chain_service::ChainHandle;
use crate::mempool::{Admission, MempoolHandle, Origin};
use crate::network::{NetworkClient, TopicKind, message_id};
use crate::observe::Observer;
use crate::wire::{ErrorCode, Request, Response};

mod record;
use record::RelayRecord;

/// Default chance that a relay publishes instead of passing the update on. A spy names
/// the signer when it is the first relay (1 / peers of the time, whatever the fluff) and
/// when it first sees the update on gossip (the fluffing node is then not the signer), so
/// the fewer spies the gossip copy reaches first, the closer it is to chance: on 8-node
/// devnets 0.25 left a single peer at 0.226 (chance 0.143), 0.1 at 0.197, 0.05 at
/// 0.187-0.188 with 70 % of its sightings on the stem. Loops are refused, so a stem
/// visits each node at most once and ends within a round trip per node; the price is
/// inclusion (52-54 % of signed updates reach the chain against 63 % at 0.25).
pub const DEFAULT_FLUFF: f64 = 0.05;

/// Default embargo before a stem node publishes an update it has not seen on gossip; the
/// timer is drawn uniformly from one to two times this.
pub const DEFAULT_EMBARGO: Duration = Duration::from_secs(2);

/// How long one hop may take before the sender tries another peer.
/// Generous: a hop that times out makes the sender try another peer, a second first-hand
/// witness of the update, while a slow answer on a loaded laptop costs only latency.
const HOP_TIMEOUT: Duration = Duration::from_secs(5);

/// How often a relay looks whether a parked stem update was admitted.
const EARLY_POLL: Duration = Duration::from_millis(50);

/// Peers tried for one hop before publishing instead.
const HOP_TRIES: usize = 3;

/// Stem updates remembered until their gossip copy arrives; older entries are forgotten
/// (their gossip copy is then treated as any duplicate).
const PENDING_TTL: Duration = Duration::from_secs(60);

/// Bound on the updates remembered (a few blocks' worth at any swarm size this runs at).
const MAX_PENDING: usize = 4096;

/// The stem's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StemConfig {
    /// Whether this node's own updates take the stem (relaying others' is always on).
    pub own: bool,
    /// Chance that a relay publishes, in (0, 1].
    pub fluff: f64,
    /// The embargo's base.
    pub embargo: Duration,
}

impl Default for StemConfig {
    fn default() -> Self {
        Self {
            own: true,
            fluff: DEFAULT_FLUFF,
            embargo: DEFAULT_EMBARGO,
        }
    }
}

/// Where a stem node keeps an update it passes on, which says how it learns that the
/// update is no longer wanted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Held {
    /// In its mempool (its own, or admitted from the stem).
    Pool,
    /// Nowhere: passed on for a recent base off its best chain.
    No,
}

/// Updates this node passed along a stem and has not seen on gossip since, by gossip id
/// (what the router knows a gossip copy by).
#[derive(Debug, Default)]
struct Pending(HashMap<[u8; 32], Entry>);

/// One pending update.
#[derive(Debug, Clone, Copy)]
struct Entry {
    /// When this node passed it on.
    at: Instant,
    /// Whether this node signed it.
    own: bool,
    /// The peer that took it from this node, until the update shows it did not swallow it.
    relay: Option<PeerId>,
}

impl Pending {
    fn insert(&mut self, id: [u8; 32], now: Instant, own: bool) {
        self.0
            .retain(|_, e| now.saturating_duration_since(e.at) < PENDING_TTL);
        if self.0.len() < MAX_PENDING {
            let own = own || self.0.get(&id).is_some_and(|e| e.own);
            self.0.insert(
                id,
                Entry {
                    at: now,
                    own,
                    relay: None,
                },
            );
        }
    }

    fn take(&mut self, id: &[u8; 32]) -> Option<Entry> {
        self.0.remove(id)
    }

    /// `Some(own)` while `id` is pending.
    fn get(&self, id: &[u8; 32]) -> Option<bool> {
        self.0.get(id).map(|e| e.own)
    }

    /// Notes the peer that took `id`.
    fn taken_by(&mut self, id: &[u8; 32], peer: PeerId) {
        if let Some(e) = self.0.get_mut(id) {
            e.relay = Some(peer);
        }
    }

    /// The peer that took `id`, which the update has now cleared; it stays pending.
    fn clear_relay(&mut self, id: &[u8; 32]) -> Option<PeerId> {
        self.0.get_mut(id).and_then(|e| e.relay.take())
    }
}

/// The stem service; cheap to clone.
#[derive(Debug, Clone)]
pub struct Stem {
    net: NetworkClient,
    mempool: MempoolHandle,
    chain: ChainHandle,
    config: StemConfig,
    observer: Option<Arc<Observer>>,
    pending: Arc<Mutex<Pending>>,
    record: Arc<Mutex<RelayRecord>>,
    rng: Arc<Mutex<ChaCha20Rng>>,
}

impl Stem {
    /// A stem over `net`, validating into `mempool`.
    ///
    /// # Errors
    /// `fluff` outside (0, 1], or the OS has no randomness.
    pub fn new(
        net: NetworkClient,
        mempool: MempoolHandle,
        chain: ChainHandle,
        config: StemConfig,
        observer: Option<Arc<Observer>>,
    ) -> Result<Self, NodeError> {
        if !(config.fluff > 0.0 && config.fluff <= 1.0) {
            return Err(NodeError::Arg {
                flag: "--stem-fluff",
                got: config.fluff.to_string(),
                expected: "a probability in (0, 1]",
            });
        }
        let seed = crate::worker::random_seed()?;
        Ok(Self {
            net,
            mempool,
            chain,
            config,
            observer,
            pending: Arc::default(),
            record: Arc::default(),
            rng: Arc::new(Mutex::new(ChaCha20Rng::seed_from_u64(seed))),
        })
    }

    /// Sends this node's own update (already in its mempool) on its way: along a stem,
    /// or straight to gossip when the stem is off for own updates.
    pub async fn send_own(&self, msg: UpdateMsg) {
        if let Some(o) = &self.observer {
            o.own(msg.id());
        }
        if self.config.own {
            self.pass_on(msg, None, Held::Pool).await;
        } else {
            self.publish_bytes(msg.encode()).await;
        }
    }

    /// True when `id` (a gossip id) is an update this node passed along a stem: its
    /// gossip copy is then forwarded (`Accept`) rather than ignored as a duplicate
    /// (module docs).
    pub fn seen_on_gossip(&self, id: &[u8; 32]) -> bool {
        let Some(entry) = self.lock_pending().take(id) else {
            return false;
        };
        if let Some(peer) = entry.relay {
            self.lock_record().returned(peer, Instant::now());
        }
        true
    }

    /// Answers a peer's `Request::Stem`: validates the update as a gossiped one, and if
    /// it is new, answers `Taken` and passes it on in the background.
    pub async fn relay(&self, peer: PeerId, msg: UpdateMsg) -> Response {
        let id = msg.id();
        if let Some(o) = &self.observer {
            o.stem(id, peer);
        }
        let admission = self
            .mempool
            .insert_gossiped(msg.clone(), Origin::Peer(peer), &self.chain)
            .await;
        match admission {
            Ok(Admission::Added) => {
                let this = self.clone();
                tokio::spawn(async move { this.pass_on(msg, Some(peer), Held::Pool).await });
                Response::Taken
            }
            // Back on a stem that already passed here (a loop; with few peers, one in
            // two or three stems comes back to a node it passed). Every node on the stem,
            // signer or relay, refuses it alike, so the sender passes it to another peer
            // and the stem goes on: a signer that took it and stopped the walk left the
            // update to the embargoes, seconds after blocks a second apart had gone past
            // its base; one that answered otherwise than its relays would name itself.
            // The loop also shows that the peer this node gave it to passed it on. One
            // already on gossip needs nothing.
            Ok(Admission::Duplicate) => {
                let key = message_id(&msg.encode());
                let mut pending = self.lock_pending();
                if pending.get(&key).is_none() {
                    return Response::Taken;
                }
                let relay = pending.clear_relay(&key);
                drop(pending);
                if let Some(relay) = relay {
                    self.lock_record().returned(relay, Instant::now());
                }
                Response::Error(ErrorCode::Busy)
            }
            // Its base is off our best chain (a competing branch, or a block our tip just
            // left): our miner cannot use it, but the branch that holds the base may win.
            // Refusing would make the signer try another peer, a second first-hand
            // witness; a recent base and the per-message rules are enough to pass it on.
            Ok(Admission::NotForTip) if self.passable(&msg).await => {
                let this = self.clone();
                tokio::spawn(async move { this.pass_on(msg, Some(peer), Held::No).await });
                Response::Taken
            }
            // Already in our best chain, or based too far below our tip for any chain we
            // know to carry it: nobody needs it any more, and a refusal would only make
            // the signer show it to another peer. Taken, and dropped; the signer's
            // embargo publishes it if it still wants it (its own pool says so).
            Ok(Admission::AlreadyMined | Admission::NotForTip) => {
                debug!(%peer, admission = ?admission, "stem update taken and dropped");
                Response::Taken
            }
            // Its base block has not reached us yet (the stem outran the block): the pool
            // parked it and admits it when the base arrives; pass it on then.
            Ok(Admission::Early) => {
                let this = self.clone();
                tokio::spawn(async move { this.pass_on_when_admitted(msg, peer).await });
                Response::Taken
            }
            Ok(Admission::Invalid(e)) => {
                debug!(%peer, error = %e, "invalid stem update");
                Response::Error(ErrorCode::Malformed)
            }
            other => {
                debug!(%peer, admission = ?other, "stem update not taken");
                Response::Error(ErrorCode::Unavailable)
            }
        }
    }

    /// One hop: the signer (`from` none) always passes the update on; a relay publishes it
    /// with probability `fluff`. A peer that refuses it or does not answer is replaced by
    /// another, up to [`HOP_TRIES`] peers; then the update is published.
    async fn pass_on(&self, msg: UpdateMsg, from: Option<PeerId>, held: Held) {
        let bytes = msg.encode();
        let key = message_id(&bytes);
        self.lock_pending()
            .insert(key, Instant::now(), from.is_none());
        if from.is_some() && self.draw() < self.config.fluff {
            self.fluff(key, bytes).await;
            return;
        }
        let mut choices: Vec<PeerId> = match self.net.peers().await {
            Ok(peers) => {
                let now = Instant::now();
                let record = self.lock_record();
                let all = peers.len();
                let choices: Vec<PeerId> = peers
                    .into_iter()
                    .map(|p| p.peer)
                    .filter(|p| Some(*p) != from && !record.shunned(p, now))
                    .collect();
                debug!(peers = all, choices = choices.len(), "stem hop");
                choices
            }
            Err(_) => Vec::new(),
        };
        let request = Request::Stem(Box::new(msg.clone())).encode();
        let limits = self.mempool.genesis().decode_limits();
        for _ in 0..HOP_TRIES {
            let Some(next) = self.take_random(&mut choices) else {
                break;
            };
            let answer =
                tokio::time::timeout(HOP_TIMEOUT, self.net.request(next, request.clone())).await;
            match answer.map(|r| r.and_then(|b| Response::decode(&b, &limits))) {
                Ok(Ok(Response::Taken)) => {
                    self.lock_pending().taken_by(&key, next);
                    self.embargo(key, msg, bytes, held);
                    return;
                }
                other => {
                    debug!(peer = %next, answer = ?other.map(|r| r.map(|r| crate::compact::response_kind(&r))), "stem hop refused");
                }
            }
        }
        // No peer took it: publish, unless it was mined (or went stale) meanwhile, when
        // publishing would only show who still held it.
        if self.still_wanted(&msg, held).await {
            self.fluff(key, bytes).await;
        } else {
            self.lock_pending().take(&key);
        }
    }

    /// Whether an update is still worth publishing: one this node admitted is while its
    /// pool holds it (mined or stale ones leave the pool); one it only passed on while
    /// [`Self::passable`] holds.
    async fn still_wanted(&self, msg: &UpdateMsg, held: Held) -> bool {
        match held {
            Held::Pool => matches!(self.mempool.get(msg.id()).await, Ok(Some(_))),
            Held::No => self.passable(msg).await,
        }
    }

    /// Whether an update the pool refused as not for its tip may still travel the stem:
    /// its base is a stored block at most `staleness_blocks + 1` below our tip (on any
    /// branch) and it passes the per-message rules (signature included). Bounds what a
    /// relay passes on to what gossip could carry to it anyway.
    async fn passable(&self, msg: &UpdateMsg) -> bool {
        let Ok(Some(base)) = self.chain.header(msg.base()).await else {
            return false;
        };
        let genesis = std::sync::Arc::clone(self.mempool.genesis());
        let window = u64::from(genesis.limits().staleness_blocks).saturating_add(1);
        if base.height.saturating_add(window) < self.chain.tip().height {
            return false;
        }
        let msg = msg.clone();
        tokio::task::spawn_blocking(move || check_msg(&genesis, &msg, 0).is_ok())
            .await
            .unwrap_or(false)
    }

    /// Waits (up to the embargo) for a parked update's base to arrive and the pool to admit
    /// it, then passes it on; one never admitted is dropped (the sender's embargo covers it).
    async fn pass_on_when_admitted(&self, msg: UpdateMsg, from: PeerId) {
        let deadline = Instant::now() + self.config.embargo;
        while Instant::now() < deadline {
            tokio::time::sleep(EARLY_POLL).await;
            if matches!(self.mempool.get(msg.id()).await, Ok(Some(_))) {
                self.pass_on(msg, Some(from), Held::Pool).await;
                return;
            }
        }
        debug!(peer = %from, "parked stem update never admitted");
    }

    /// Publishes `bytes` unless their gossip copy arrives within the embargo, or the
    /// update is no longer wanted by then (mined without gossip: a relay's miner took it).
    fn embargo(&self, key: [u8; 32], msg: UpdateMsg, bytes: Vec<u8>, held: Held) {
        let wait = self.config.embargo.mul_f64(1.0 + self.draw());
        let this = self.clone();
        tokio::spawn(async move {
            tokio::time::sleep(wait).await;
            let entry = this.lock_pending().take(&key);
            let Some(entry) = entry else {
                return; // its gossip copy came back
            };
            let wanted = this.still_wanted(&msg, held).await;
            if wanted {
                debug!(relay = ?entry.relay, "stem embargo fired; publishing");
                this.publish_bytes(bytes).await;
            } else {
                debug!(relay = ?entry.relay, "stem embargo fired for an update no longer wanted");
            }
            // The peer it went to passed it on if another node's block took it (a relay's
            // miner, before any gossip); it died there if no block did. A block this
            // node mined says nothing (its own pool held the update). Only an update this
            // node pools is judged: one passed on for another branch has no block here.
            if let (Some(peer), Held::Pool) = (entry.relay, held) {
                let mined = if wanted {
                    None
                } else {
                    this.mempool.was_mined(msg.id()).await.ok().flatten()
                };
                debug!(%peer, ?mined, "stem relay judged");
                let mut record = this.lock_record();
                match mined {
                    Some(false) => record.returned(peer, Instant::now()),
                    None => record.swallowed(peer, Instant::now()),
                    Some(true) => {}
                }
            }
        });
    }

    async fn fluff(&self, key: [u8; 32], bytes: Vec<u8>) {
        self.lock_pending().take(&key);
        self.publish_bytes(bytes).await;
    }

    async fn publish_bytes(&self, bytes: Vec<u8>) {
        if let Err(e) = self.net.publish(TopicKind::Updates, bytes).await {
            // No peers yet, or gossip already has it.
            debug!(error = %e, "update not published");
        }
    }

    fn draw(&self) -> f64 {
        self.rng
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .random::<f64>()
    }

    /// Removes and returns a random element of `choices`.
    fn take_random(&self, choices: &mut Vec<PeerId>) -> Option<PeerId> {
        if choices.is_empty() {
            return None;
        }
        let i = self
            .rng
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .random_range(0..choices.len());
        Some(choices.swap_remove(i))
    }

    fn lock_pending(&self) -> std::sync::MutexGuard<'_, Pending> {
        self.pending.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn lock_record(&self) -> std::sync::MutexGuard<'_, RelayRecord> {
        self.record.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pending_forgets_old_entries_and_is_bounded() {
        let mut p = Pending::default();
        let t0 = Instant::now();
        p.insert([1; 32], t0, true);
        p.insert([2; 32], t0 + PENDING_TTL + Duration::from_secs(1), false);
        assert!(p.take(&[1; 32]).is_none(), "expired");
        assert_eq!(p.get(&[2; 32]), Some(false));
        p.insert([2; 32], t0 + PENDING_TTL + Duration::from_secs(1), true);
        assert_eq!(p.get(&[2; 32]), Some(true), "once own, own");
        assert!(p.take(&[2; 32]).is_some());
        assert!(p.take(&[2; 32]).is_none(), "taken once");
        for i in 0..MAX_PENDING + 10 {
            let mut id = [0u8; 32];
            id[..8].copy_from_slice(&(i as u64).to_le_bytes());
            p.insert(id, t0, false);
        }
        assert_eq!(p.0.len(), MAX_PENDING);
    }
}
