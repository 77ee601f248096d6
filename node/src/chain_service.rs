//! The chain service: the one owner of [`swarm_chain::blocktree::Chain`] (store, fork choice,
//! block validation), on a dedicated std thread because all of its work is CPU- and
//! disk-bound and must never sit on tokio's async threads.
//!
//! Data flow: router / sync / miner / RPC -> [`ChainHandle`] (bounded mpsc + oneshot
//! replies) -> chain thread -> `Chain::accept_block` -> the new best tip is published on a
//! `watch` channel ([`Tip`]: header, model state and the bases an update for the next block
//! may have) that the worker, the miner and the mempool watch; what the mempool must learn
//! from a tip change (messages now in the chain, messages a reorg returned) goes out as
//! [`ChainEvent`]s on a bounded channel.
//!
//! Requests are served one at a time, so a `Shutdown` (sent by [`ChainService::shutdown`])
//! is processed only after the current store transaction has committed.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{SystemTime, UNIX_EPOCH};

use swarm_chain::block::{Block, Checked, Unchecked};
use swarm_chain::blocktree::{Accepted, Chain, TipInfo};
use swarm_chain::genesis::Genesis;
use swarm_chain::hash::{BlockHash, MsgId};
use swarm_chain::header::SealedHeader;
use swarm_chain::snapshot::Snapshot;
use swarm_chain::state::ModelState;
use swarm_chain::summary::BodySummary;
use swarm_chain::template::{Template, build_template};
use swarm_chain::update::UpdateMsg;
use swarm_chain::validate::{allowed_bases, median_time_past, share_window};
use swarm_chain::{ChainError, Encode};
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{debug, info, warn};

use crate::NodeError;
use crate::supervisor::Essential;

/// Requests waiting for the chain thread; senders wait (backpressure) when it is full.
const REQUEST_QUEUE: usize = 64;
/// Tip-change events waiting for the mempool; when full, the event is dropped (the
/// mempool then only misses a chance to drop included messages early or to re-admit
/// returned ones; the miner's template filter and block validation stay correct).
const EVENT_QUEUE: usize = 64;

/// Where a submitted block came from (for logs and metrics only; every block gets the
/// same validation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockOrigin {
    /// Mined by this node.
    Mined,
    /// Relayed on the blocks topic.
    Gossip,
    /// Fetched by the sync protocol.
    Sync,
}

/// The best tip with what the node's tasks need to start the next round from it.
#[derive(Debug, Clone)]
pub struct Tip {
    /// Hash, height, work, model root.
    pub info: TipInfo,
    /// The tip's header.
    pub header: SealedHeader,
    /// The model state after the tip (the global params for the next round).
    pub state: Arc<ModelState>,
    /// Bases an update in a child of the tip may have (the tip and its
    /// `staleness_blocks` nearest ancestors).
    pub allowed_bases: Arc<HashSet<BlockHash>>,
    /// The headers of those bases and of the oldest one's parent: what an update's
    /// shares are checked against (rule 6d) before it enters the mempool.
    pub window: Arc<HashMap<BlockHash, SealedHeader>>,
    /// Median time past of the tip (a child's timestamp must exceed it).
    pub median_time_past: u64,
    /// The ids of the tip block's updates (empty for the tip a node starts on), so the
    /// worker can see whether its update made the block without reading it back.
    pub msg_ids: Arc<[MsgId]>,
    /// The prune anchor (`Chain::anchor`): the lowest height whose state is at hand.
    pub anchor: u64,
}

/// What the mempool must learn when the best chain moves.
#[derive(Debug, Clone)]
pub enum ChainEvent {
    /// Blocks joined the best chain: their messages must not be mined again.
    Connected {
        /// The messages of the connected blocks with their bases (the base says how long
        /// the message could still be mined by mistake: until it leaves the staleness
        /// window).
        ids: Vec<(MsgId, BlockHash)>,
        /// Whether this node's miner made the block that moved the tip (a stem node
        /// learns nothing about its relays from a block it mined itself).
        mined_here: bool,
    },
    /// A reorg disconnected blocks: their messages that the new branch lacks.
    Returned {
        /// The messages, in block order.
        msgs: Vec<UpdateMsg>,
    },
}

/// Summary of what the chain did with a submitted block.
pub type SubmitResult = Result<Accepted, ChainError>;

enum Request {
    Submit {
        block: Block<Unchecked>,
        origin: BlockOrigin,
        reply: oneshot::Sender<SubmitResult>,
    },
    Header(BlockHash, oneshot::Sender<Option<SealedHeader>>),
    HeaderAt(u64, oneshot::Sender<Option<SealedHeader>>),
    Contains(BlockHash, oneshot::Sender<bool>),
    Block(
        BlockHash,
        oneshot::Sender<Result<Option<Block<Checked>>, ChainError>>,
    ),
    BlockBytes(
        BlockHash,
        oneshot::Sender<Result<Option<Vec<u8>>, ChainError>>,
    ),
    BlockAt(
        u64,
        oneshot::Sender<Result<Option<Block<Checked>>, ChainError>>,
    ),
    BlockRange {
        from: u64,
        max: usize,
        reply: oneshot::Sender<Result<Vec<Block<Checked>>, ChainError>>,
    },
    SummaryAt(u64, oneshot::Sender<SummaryReply>),
    InstallSnapshot {
        snap: Box<Snapshot>,
        reply: oneshot::Sender<Result<TipInfo, ChainError>>,
    },
    Locator(oneshot::Sender<Vec<BlockHash>>),
    HeadersAfter {
        locator: Vec<BlockHash>,
        max: usize,
        reply: oneshot::Sender<Vec<SealedHeader>>,
    },
    StateAt(
        BlockHash,
        oneshot::Sender<Result<Option<ModelState>, ChainError>>,
    ),
    Template {
        parent: BlockHash,
        candidates: Vec<UpdateMsg>,
        now_ms: u64,
        reply: oneshot::Sender<Result<Template, ChainError>>,
    },
    InvalidReason(
        BlockHash,
        oneshot::Sender<Result<Option<String>, ChainError>>,
    ),
    OrphanCount(oneshot::Sender<usize>),
    CrashBeforeNextCommit(oneshot::Sender<()>),
    Shutdown,
}

/// Cloneable async access to the chain thread.
#[derive(Debug, Clone)]
pub struct ChainHandle {
    tx: mpsc::Sender<Request>,
    tip: watch::Receiver<Tip>,
    genesis: Arc<Genesis>,
    /// The chain deletes old bodies (it may start from a snapshot; an archival one
    /// replays from genesis).
    prunes: bool,
}

/// The running service: its handle and the thread to join at shutdown.
#[derive(Debug)]
pub struct ChainService {
    handle: ChainHandle,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("chain request")
    }
}

/// Milliseconds since the Unix epoch by the local clock.
#[must_use]
pub fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
}

/// The node's view of the time: the wall clock shifted by a fixed offset. The offset is
/// zero in production; a test sets it to play a node whose clock runs ahead or behind
/// (the future-timestamp rule and the miner's timestamps then follow that clock).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Clock {
    /// Added to the wall clock, in milliseconds (negative: behind).
    pub offset_ms: i64,
}

impl Clock {
    /// Milliseconds since the Unix epoch by this clock.
    #[must_use]
    pub fn now_ms(self) -> u64 {
        self.shift(now_ms())
    }

    /// A wall-clock reading `wall_ms` as this clock reads it.
    #[must_use]
    pub const fn shift(self, wall_ms: u64) -> u64 {
        wall_ms.saturating_add_signed(self.offset_ms)
    }
}

impl ChainService {
    /// Starts the chain thread over an opened chain. `essential` reports the thread's end
    /// (a panic included) to the node's supervisor. Returns the service and the receiver
    /// of [`ChainEvent`]s (for the mempool).
    ///
    /// # Errors
    /// The thread could not be spawned, or the tip state could not be read.
    pub fn spawn(
        chain: Chain,
        essential: Essential,
    ) -> Result<(Self, mpsc::Receiver<ChainEvent>), NodeError> {
        Self::spawn_with_clock(chain, Clock::default(), essential)
    }

    /// As [`Self::spawn`], validating and building templates by `clock`.
    ///
    /// # Errors
    /// As [`Self::spawn`].
    pub fn spawn_with_clock(
        chain: Chain,
        clock: Clock,
        essential: Essential,
    ) -> Result<(Self, mpsc::Receiver<ChainEvent>), NodeError> {
        let genesis = Arc::new(chain.genesis().clone());
        let prunes = chain.prunes();
        let tip = snapshot(&chain, Arc::from([]));
        let mined = recently_mined(&chain, &tip.allowed_bases);
        let (tip_tx, tip_rx) = watch::channel(tip);
        let (tx, rx) = mpsc::channel(REQUEST_QUEUE);
        let (ev_tx, ev_rx) = mpsc::channel(EVENT_QUEUE);
        send_event(
            &ev_tx,
            ChainEvent::Connected {
                ids: mined,
                mined_here: false,
            },
        );
        let thread = std::thread::Builder::new()
            .name("chain".to_owned())
            .spawn(move || {
                let _essential = essential;
                serve(chain, clock, rx, &tip_tx, &ev_tx);
            })
            .map_err(|source| NodeError::Io {
                context: "spawning the chain thread".to_owned(),
                source,
            })?;
        Ok((
            Self {
                handle: ChainHandle {
                    tx,
                    tip: tip_rx,
                    genesis,
                    prunes,
                },
                thread: Some(thread),
            },
            ev_rx,
        ))
    }

    /// A handle for a task.
    #[must_use]
    pub fn handle(&self) -> ChainHandle {
        self.handle.clone()
    }

    /// Stops the chain thread after the request in progress (its store transaction
    /// included) and waits for it. Requests sent later fail with `ServiceStopped`.
    pub async fn shutdown(mut self) {
        let _ = self.handle.tx.send(Request::Shutdown).await;
        if let Some(thread) = self.thread.take() {
            let _ = tokio::task::spawn_blocking(move || thread.join()).await;
        }
    }
}

/// A best-chain block's header and what its body reported.
type SummaryReply = Result<Option<(SealedHeader, BodySummary)>, ChainError>;

/// The updates (with their bases) in the best chain's last blocks whose base a new update
/// may still name. Announced to the mempool at start as if just connected: the mempool
/// learns mined ids only from blocks connected while it runs, so after a restart a replay
/// of an update from the last blocks would otherwise pass as new and be relayed.
fn recently_mined(chain: &Chain, allowed: &HashSet<BlockHash>) -> Vec<(MsgId, BlockHash)> {
    let tip = chain.tip().height;
    // A message is mined at least one block above its base, and the window spans
    // `staleness_blocks` ancestors of the tip.
    let depth = u64::from(chain.genesis().limits().staleness_blocks).saturating_add(2);
    let mut ids = Vec::new();
    for height in tip.saturating_sub(depth).saturating_add(1).max(1)..=tip {
        match chain.block_at(height) {
            Ok(Some(b)) => ids.extend(
                b.msgs()
                    .iter()
                    .filter(|m| allowed.contains(&m.base()))
                    .map(|m| (m.id(), m.base())),
            ),
            Ok(None) => warn!(height, "best-chain block missing from the store"),
            Err(e) => warn!(height, error = %e, "reading a best-chain block"),
        }
    }
    ids
}

fn snapshot(chain: &Chain, msg_ids: Arc<[MsgId]>) -> Tip {
    let info = chain.tip();
    let header = chain
        .header(&info.hash)
        .unwrap_or_else(|| *chain.genesis().header());
    let staleness = chain.genesis().limits().staleness_blocks;
    Tip {
        info,
        header,
        state: Arc::new(chain.tip_state().clone()),
        allowed_bases: Arc::new(allowed_bases(chain, &header, staleness)),
        window: Arc::new(share_window(chain, &header, staleness)),
        median_time_past: median_time_past(chain, &header),
        msg_ids,
        anchor: chain.anchor(),
    }
}

fn serve(
    mut chain: Chain,
    clock: Clock,
    mut rx: mpsc::Receiver<Request>,
    tip_tx: &watch::Sender<Tip>,
    ev_tx: &mpsc::Sender<ChainEvent>,
) {
    // Set by the crash hook: the next failed block write ends the thread, as the crash it
    // simulates would end the process.
    let mut crash_armed = false;
    while let Some(req) = rx.blocking_recv() {
        match req {
            Request::Submit {
                block,
                origin,
                reply,
            } => {
                let result = submit(&mut chain, block, origin, clock, tip_tx, ev_tx);
                let crashed = crash_armed && matches!(result, Err(ChainError::StoreIo(_)));
                let _ = reply.send(result);
                if crashed {
                    warn!("simulated crash in a block write: the chain thread stops");
                    break;
                }
            }
            Request::Header(h, r) => {
                let _ = r.send(chain.header(&h));
            }
            Request::HeaderAt(h, r) => {
                let _ = r.send(chain.header_at(h));
            }
            Request::Contains(h, r) => {
                let _ = r.send(chain.contains(&h));
            }
            Request::Block(h, r) => {
                let _ = r.send(chain.block(&h));
            }
            Request::BlockBytes(h, r) => {
                let _ = r.send(chain.block_bytes(&h));
            }
            Request::BlockAt(h, r) => {
                let _ = r.send(chain.block_at(h));
            }
            Request::BlockRange { from, max, reply } => {
                let _ = reply.send(chain.block_range(from, max));
            }
            Request::InstallSnapshot { snap, reply } => {
                match chain.into_snapshot(*snap, clock.now_ms()).map_err(|b| *b) {
                    Ok(c) => {
                        chain = c;
                        let tip = snapshot(&chain, Arc::from([]));
                        let ids = recently_mined(&chain, &tip.allowed_bases);
                        send_event(
                            ev_tx,
                            ChainEvent::Connected {
                                ids,
                                mined_here: false,
                            },
                        );
                        tip_tx.send_replace(tip);
                        info!(height = chain.tip().height, "chain started from a snapshot");
                        let _ = reply.send(Ok(chain.tip()));
                    }
                    Err((Some(c), e)) => {
                        chain = c;
                        let _ = reply.send(Err(e));
                    }
                    Err((None, e)) => {
                        warn!(error = %e, "the store did not reopen after a refused snapshot");
                        let _ = reply.send(Err(e));
                        break;
                    }
                }
            }
            Request::SummaryAt(h, r) => {
                let found = chain
                    .header_at(h)
                    .map(|hd| chain.summary(&hd.hash()).map(|s| s.map(|s| (hd, s))))
                    .transpose()
                    .map(Option::flatten);
                let _ = r.send(found);
            }
            Request::Locator(r) => {
                let _ = r.send(chain.locator());
            }
            Request::HeadersAfter {
                locator,
                max,
                reply,
            } => {
                let _ = reply.send(chain.headers_after(&locator, max));
            }
            Request::StateAt(h, r) => {
                let _ = r.send(chain.state_at(&h));
            }
            Request::Template {
                parent,
                candidates,
                now_ms,
                reply,
            } => {
                let now = clock.shift(now_ms);
                let _ = reply.send(template(&chain, parent, candidates, now));
            }
            Request::InvalidReason(h, r) => {
                let _ = r.send(chain.invalid_reason(&h));
            }
            Request::OrphanCount(r) => {
                let _ = r.send(chain.orphan_count());
            }
            Request::CrashBeforeNextCommit(r) => {
                chain.simulate_crash_before_next_commit();
                crash_armed = true;
                let _ = r.send(());
            }
            Request::Shutdown => break,
        }
    }
    debug!("chain thread stopped");
}

fn template(
    chain: &Chain,
    parent: BlockHash,
    candidates: Vec<UpdateMsg>,
    now_ms: u64,
) -> Result<Template, ChainError> {
    let header = chain
        .header(&parent)
        .ok_or(ChainError::UnknownParent { parent })?;
    let state = if parent == chain.tip().hash {
        chain.tip_state().clone()
    } else {
        chain
            .state_at(&parent)?
            .ok_or(ChainError::MissingState { block: parent })?
    };
    build_template(chain.genesis(), chain, &header, &state, candidates, now_ms)
}

fn submit(
    chain: &mut Chain,
    block: Block<Unchecked>,
    origin: BlockOrigin,
    clock: Clock,
    tip_tx: &watch::Sender<Tip>,
    ev_tx: &mpsc::Sender<ChainEvent>,
) -> SubmitResult {
    let hash = block.hash();
    let own_ids: Vec<(MsgId, BlockHash)> =
        block.msgs().iter().map(|m| (m.id(), m.base())).collect();
    let height = block.header().height;
    let bytes = block.encoded_len();
    let accepted = chain.accept_block(block, clock.now_ms())?;
    if let Accepted::NewTip {
        tip,
        connected,
        reorg,
    } = &accepted
    {
        let mut ids = Vec::new();
        let mut tip_ids: Vec<MsgId> = Vec::new();
        for h in connected {
            let from = ids.len();
            if *h == hash {
                ids.extend_from_slice(&own_ids);
            } else {
                match chain.block(h) {
                    Ok(Some(b)) => ids.extend(b.msgs().iter().map(|m| (m.id(), m.base()))),
                    Ok(None) => warn!(block = %h, "connected block missing from the store"),
                    Err(e) => warn!(block = %h, error = %e, "reading a connected block"),
                }
            }
            if *h == tip.hash {
                tip_ids = ids
                    .get(from..)
                    .unwrap_or_default()
                    .iter()
                    .map(|(id, _)| *id)
                    .collect();
            }
        }
        if let Some(r) = reorg {
            info!(fork_point = %r.fork_point, disconnected = r.disconnected.len(),
                returned = r.returned_msgs.len(), "reorg");
            if !r.returned_msgs.is_empty() {
                send_event(
                    ev_tx,
                    ChainEvent::Returned {
                        msgs: r.returned_msgs.clone(),
                    },
                );
            }
        }
        send_event(
            ev_tx,
            ChainEvent::Connected {
                ids,
                mined_here: origin == BlockOrigin::Mined,
            },
        );
        debug!(?origin, height = tip.height, %hash, bytes, "new tip");
        tip_tx.send_replace(snapshot(chain, Arc::from(tip_ids)));
    } else {
        debug!(?origin, height, %hash, ?accepted, "block not on the best chain");
    }
    Ok(accepted)
}

fn send_event(tx: &mpsc::Sender<ChainEvent>, ev: ChainEvent) {
    if let Err(e) = tx.try_send(ev) {
        debug!(error = %e, "mempool event dropped");
    }
}

impl ChainHandle {
    async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<T>) -> Request,
    ) -> Result<T, NodeError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(make(tx))
            .await
            .map_err(|_| NodeError::ServiceStopped("chain"))?;
        rx.await.map_err(|_| NodeError::ServiceStopped("chain"))
    }

    /// The genesis of this chain (limits, config, chain id).
    #[must_use]
    pub fn genesis(&self) -> &Arc<Genesis> {
        &self.genesis
    }

    /// Validates and stores a block and runs fork choice. The outer error means the chain
    /// service has stopped; the inner one is the rule the block broke (its
    /// `disposition()` says how to treat the sender).
    ///
    /// # Errors
    /// `ServiceStopped` when the chain thread is gone.
    pub async fn submit_block(
        &self,
        block: Block<Unchecked>,
        origin: BlockOrigin,
    ) -> Result<SubmitResult, NodeError> {
        self.ask(|reply| Request::Submit {
            block,
            origin,
            reply,
        })
        .await
    }

    /// The current best tip (no round trip: read from the watch channel).
    #[must_use]
    pub fn tip(&self) -> TipInfo {
        self.tip.borrow().info
    }

    /// The prune anchor at the current tip.
    #[must_use]
    pub fn anchor(&self) -> u64 {
        self.tip.borrow().anchor
    }

    /// Whether the chain deletes old bodies (and so may start from a snapshot).
    #[must_use]
    pub const fn prunes(&self) -> bool {
        self.prunes
    }

    /// Replaces a chain that holds only genesis by one started from `snap` (checked as
    /// `swarm_chain::snapshot` says); returns the new tip.
    ///
    /// # Errors
    /// `ServiceStopped`, or the chain error that refused the snapshot (nothing changed).
    pub async fn install_snapshot(&self, snap: Snapshot) -> Result<TipInfo, NodeError> {
        let snap = Box::new(snap);
        Ok(self
            .ask(|reply| Request::InstallSnapshot { snap, reply })
            .await??)
    }

    /// The current best tip with its state.
    #[must_use]
    pub fn tip_full(&self) -> Tip {
        self.tip.borrow().clone()
    }

    /// The global params after the best tip.
    #[must_use]
    pub fn tip_params(&self) -> Arc<ModelState> {
        Arc::clone(&self.tip.borrow().state)
    }

    /// A receiver that sees every tip change (the worker, miner and mempool watch it).
    #[must_use]
    pub fn watch_tip(&self) -> watch::Receiver<Tip> {
        self.tip.clone()
    }

    /// Header of a valid block on any branch.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn header(&self, hash: BlockHash) -> Result<Option<SealedHeader>, NodeError> {
        self.ask(|r| Request::Header(hash, r)).await
    }

    /// Header of the best-chain block at `height`.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn header_at(&self, height: u64) -> Result<Option<SealedHeader>, NodeError> {
        self.ask(|r| Request::HeaderAt(height, r)).await
    }

    /// Whether `hash` is a stored valid block.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn contains(&self, hash: BlockHash) -> Result<bool, NodeError> {
        self.ask(|r| Request::Contains(hash, r)).await
    }

    /// A stored block.
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn block(&self, hash: BlockHash) -> Result<Option<Block<Checked>>, NodeError> {
        Ok(self.ask(|r| Request::Block(hash, r)).await??)
    }

    /// A stored block's canonical encoding (what sync sends).
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn block_bytes(&self, hash: BlockHash) -> Result<Option<Vec<u8>>, NodeError> {
        Ok(self.ask(|r| Request::BlockBytes(hash, r)).await??)
    }

    /// The best-chain block at `height`.
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn block_at(&self, height: u64) -> Result<Option<Block<Checked>>, NodeError> {
        Ok(self.ask(|r| Request::BlockAt(height, r)).await??)
    }

    /// The header and body summary of the best-chain block at `height` (kept for pruned
    /// blocks too).
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn summary_at(
        &self,
        height: u64,
    ) -> Result<Option<(SealedHeader, BodySummary)>, NodeError> {
        Ok(self.ask(|r| Request::SummaryAt(height, r)).await??)
    }

    /// Best-chain blocks at heights `from..from + max` (clipped to the tip).
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn block_range(
        &self,
        from: u64,
        max: usize,
    ) -> Result<Vec<Block<Checked>>, NodeError> {
        Ok(self
            .ask(|reply| Request::BlockRange { from, max, reply })
            .await??)
    }

    /// A block locator for the best chain.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn locator(&self) -> Result<Vec<BlockHash>, NodeError> {
        self.ask(Request::Locator).await
    }

    /// Best-chain headers after the locator's first entry on our best chain, at most `max`.
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn headers_after(
        &self,
        locator: Vec<BlockHash>,
        max: usize,
    ) -> Result<Vec<SealedHeader>, NodeError> {
        self.ask(|reply| Request::HeadersAfter {
            locator,
            max,
            reply,
        })
        .await
    }

    /// The model state after any valid block.
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn state_at(&self, hash: BlockHash) -> Result<Option<ModelState>, NodeError> {
        Ok(self.ask(|r| Request::StateAt(hash, r)).await??)
    }

    /// How many blocks wait in the orphan pool for their parent (bounded by the chain's
    /// options; RPC and the flood tests watch it).
    ///
    /// # Errors
    /// `ServiceStopped`.
    pub async fn orphan_count(&self) -> Result<usize, NodeError> {
        self.ask(Request::OrphanCount).await
    }

    /// Test hook (the chain's `simulate_crash_before_next_commit`): the next block write
    /// runs its transaction and drops it uncommitted, as a crash between the writes and the
    /// commit would, and the chain thread then stops (so the node stops with an error, as
    /// after a real crash). Restart the node on its data dir afterwards.
    ///
    /// # Errors
    /// `ServiceStopped`.
    #[doc(hidden)]
    pub async fn simulate_crash_before_next_commit(&self) -> Result<(), NodeError> {
        self.ask(Request::CrashBeforeNextCommit).await
    }

    /// Why `hash` was marked invalid, if it was.
    ///
    /// # Errors
    /// `ServiceStopped` or a store error.
    pub async fn invalid_reason(&self, hash: BlockHash) -> Result<Option<String>, NodeError> {
        Ok(self.ask(|r| Request::InvalidReason(hash, r)).await??)
    }

    /// Builds a block template on `parent` from `candidates` (chain's `build_template`:
    /// the same per-message checks and state transition as validation). `now_ms` is the
    /// caller's wall-clock reading ([`now_ms`]); the service shifts it by the node's
    /// [`Clock`], so the header's timestamp follows the clock the node validates by.
    ///
    /// # Errors
    /// `ServiceStopped`; the inner error is `TooFewUpdates`, `UnknownParent` or a state
    /// error.
    pub async fn template(
        &self,
        parent: BlockHash,
        candidates: Vec<UpdateMsg>,
        now_ms: u64,
    ) -> Result<Result<Template, ChainError>, NodeError> {
        self.ask(|reply| Request::Template {
            parent,
            candidates,
            now_ms,
            reply,
        })
        .await
    }
}

#[cfg(test)]
mod tests {
    use super::Clock;

    #[test]
    fn clock_offset_shifts_both_ways_and_saturates() {
        assert_eq!(Clock::default().shift(42), 42);
        assert_eq!(Clock { offset_ms: 120_000 }.shift(1_000), 121_000);
        assert_eq!(Clock { offset_ms: -5_000 }.shift(1_000), 0);
        assert_eq!(Clock { offset_ms: 1 }.shift(u64::MAX), u64::MAX);
    }
}
