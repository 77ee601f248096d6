//! The miner: turns the mempool's updates for the best tip into a block.
//!
//! Data flow: tip watch + mempool status watch -> (enough updates, or the gather window
//! has passed with at least one) -> `ChainHandle::template` (chain's `build_template`:
//! the per-message checks, aggregate + apply, the parent's target and a timestamp of
//! `max(now, median_time_past + 1)`) -> nonce search on the hash thread -> the block to
//! the chain service -> announced as a compact block (header + MsgIds) on the blocks
//! topic.
//!
//! "Enough" is a local policy, not a consensus rule: as many updates as the median of the
//! last [`RECENT_BLOCKS`] best-chain blocks held (within genesis `min_updates..max_updates`),
//! since every worker sends one update per tip. It counts contributions the chain has seen,
//! not connected peers: peer ids are free, so counting them would let one client with many
//! ids make every honest miner wait out its gather window, and a swarm that grows shows in
//! its blocks within a few of them (a search restarts whenever the pool could fill a
//! heavier block than its template, so blocks take what arrives). The gather window (half the last round's
//! training time, 0.5-10 s) bounds the wait for workers that are slow or stopped. The hash thread blocks on its job queue when there
//! is nothing to mine (no spinning, so 8 nodes share 2 cores), and a search is cancelled
//! the moment the tip changes or the pool's heaviest candidates outweigh the template:
//! under a share rule a block's slots go to the most work, not to whichever updates came
//! first (a Sybil that fills the slots with one-share pseudonyms the moment a tip arrives
//! would otherwise push the honest updates, sent a round later, into the next block, where
//! their shares on the base's parent no longer count).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use swarm_chain::block::Block;
use swarm_chain::blocktree::Accepted;
use swarm_chain::hash::BlockHash;
use swarm_chain::header::{HEADER_LEN, SealedHeader};
use swarm_chain::share::{share_only_header, share_target, weight};
use swarm_chain::template::Template;
use swarm_chain::{Encode, UpdateMsg};
use swarm_consensus::pow::{NONCE_OFFSET, SearchOutcome, with_nonce};
use swarm_consensus::target::Target;
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{debug, info, warn};

use crate::NodeError;
use crate::chain_service::{BlockOrigin, ChainHandle, Tip, now_ms};
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::{NetworkClient, TopicKind};
use crate::shares::ShareBook;
use crate::supervisor::Essential;

/// What the miner needs from the rest of the node.
#[derive(Debug, Clone)]
pub struct MinerLinks {
    /// Templates and block submission.
    pub chain: ChainHandle,
    /// Candidates.
    pub mempool: MempoolHandle,
    /// Announcing blocks (none in `--solo`).
    pub net: Option<NetworkClient>,
    /// Hash rate, blocks mined, mining time.
    pub metrics: Arc<Metrics>,
    /// Becomes true at shutdown.
    pub stop: watch::Receiver<bool>,
    /// Where the hash thread puts the shares it finds (genesis `limits.shares` only).
    pub shares: Option<Arc<ShareBook>>,
    /// Tests only: the updates to build each block from instead of the mempool's.
    pub source: Option<BlockSource>,
}

/// A test's stand-in for the mempool: given the tip, the updates a block on it should
/// hold (`None`: no block on this tip; the miner waits for the next).
#[derive(Clone)]
pub struct BlockSource(pub Arc<BlockSourceFn>);

/// What a [`BlockSource`] calls.
pub type BlockSourceFn = dyn Fn(&Tip) -> Option<Vec<UpdateMsg>> + Send + Sync;

impl std::fmt::Debug for BlockSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BlockSource")
    }
}

/// How a search ended: the outcome, nonces tried, time taken, and the `miner` the
/// winning header was hashed with.
type Reply = (SearchOutcome, u64, Duration, [u8; 32]);

struct Job {
    template: [u8; HEADER_LEN],
    target: Target,
    start: u64,
    cancel: Arc<AtomicBool>,
    /// The share target of the template's parent and the book to fill.
    shares: Option<(Target, Arc<ShareBook>)>,
    /// Counts the shares found.
    metrics: Arc<Metrics>,
    reply: oneshot::Sender<Reply>,
}

/// Nonces per batch of a share-collecting search: the book's key is read again between
/// batches (the worker moves to a fresh key when it sends an update), ~0.05-0.1 s each.
const SHARE_BATCH: u64 = 1 << 18;

/// Where `miner` sits in the encoded header (right before the nonce).
const MINER_OFFSET: usize = NONCE_OFFSET - 32;

/// One job on the hash thread: a plain search, or one in batches that records every
/// share into the book under its current key.
fn run_job(job: &Job) -> Reply {
    let t = Instant::now();
    let Some((share_target, book)) = &job.shares else {
        let out = swarm_consensus::pow::search(
            &job.template,
            job.start..u64::MAX,
            &job.target,
            &job.cancel,
        );
        let tried = match out {
            SearchOutcome::Found { nonce, .. } => nonce.wrapping_sub(job.start).saturating_add(1),
            SearchOutcome::Exhausted { tried } | SearchOutcome::Cancelled { tried } => tried,
        };
        let miner = job
            .template
            .get(MINER_OFFSET..NONCE_OFFSET)
            .and_then(|m| m.try_into().ok());
        return (out, tried, t.elapsed(), miner.unwrap_or([0; 32]));
    };
    let mut template = job.template;
    let mut next = job.start;
    let mut tried = 0u64;
    loop {
        let miner = book.miner();
        if let Some(slot) = template.get_mut(MINER_OFFSET..NONCE_OFFSET) {
            slot.copy_from_slice(&miner);
        }
        let end = next.saturating_add(SHARE_BATCH);
        let out = swarm_consensus::pow::search_with_shares(
            &template,
            next..end,
            &job.target,
            share_target,
            &job.cancel,
            &mut |nonce, _| {
                if let Ok(share) = SealedHeader::from_bytes(&with_nonce(&template, nonce))
                    && book.record(share)
                {
                    job.metrics.shares_found.inc();
                }
            },
        );
        match out {
            SearchOutcome::Found { nonce, .. } => {
                let n = nonce.wrapping_sub(next).saturating_add(1);
                return (out, tried.saturating_add(n), t.elapsed(), miner);
            }
            SearchOutcome::Cancelled { tried: n } => {
                let out = SearchOutcome::Cancelled {
                    tried: tried.saturating_add(n),
                };
                return (out, tried.saturating_add(n), t.elapsed(), miner);
            }
            SearchOutcome::Exhausted { tried: n } => {
                tried = tried.saturating_add(n);
                if end == u64::MAX {
                    let out = SearchOutcome::Exhausted { tried };
                    return (out, tried, t.elapsed(), miner);
                }
                next = end;
            }
        }
    }
}

/// The hash thread: one search at a time, idle (blocked on the queue) between jobs.
fn spawn_hasher(essential: Essential) -> Result<mpsc::UnboundedSender<Job>, NodeError> {
    let (tx, mut rx) = mpsc::unbounded_channel::<Job>();
    std::thread::Builder::new()
        .name("hash".to_owned())
        .spawn(move || {
            let _essential = essential;
            while let Some(job) = rx.blocking_recv() {
                let reply = run_job(&job);
                let _ = job.reply.send(reply);
            }
        })
        .map_err(|source| NodeError::Io {
            context: "spawning the hash thread".to_owned(),
            source,
        })?;
    Ok(tx)
}

/// Blocks whose update counts decide how many updates the miner waits for.
pub const RECENT_BLOCKS: usize = 16;

/// The upper median of the update counts of `tip` and its ancestors, at most
/// [`RECENT_BLOCKS`] of them (genesis excluded); 1 on a chain without blocks.
async fn recent_contributions(chain: &ChainHandle, tip: &SealedHeader) -> Result<usize, NodeError> {
    let mut counts = Vec::with_capacity(RECENT_BLOCKS);
    let mut header = Some(*tip);
    while let Some(h) = header.take() {
        if h.height == 0 || counts.len() >= RECENT_BLOCKS {
            break;
        }
        counts.push(usize::try_from(h.update_count).unwrap_or(usize::MAX));
        header = chain.header(h.parent).await?;
    }
    counts.sort_unstable();
    Ok(counts.get(counts.len() / 2).copied().unwrap_or(1))
}

/// The gather window: half the last training time, within 0.5-10 s (2 s before the first
/// round is measured).
fn gather_window(metrics: &Metrics) -> Duration {
    let train = metrics.round_train_seconds.get();
    if train > 0.0 {
        Duration::from_secs_f64((train * 0.5).clamp(0.5, 10.0))
    } else {
        Duration::from_secs(2)
    }
}

/// Runs the miner until shutdown. Spawns the hash thread (guarded by `hash_essential`).
///
/// # Errors
/// The hash thread cannot be spawned, or a service it needs has stopped.
pub async fn run(
    links: MinerLinks,
    essential: Essential,
    hash_essential: Essential,
) -> Result<(), NodeError> {
    let _essential = essential;
    let hasher = spawn_hasher(hash_essential)?;
    let limits = links.chain.genesis().limits().clone();
    let mut tip_rx = links.chain.watch_tip();
    let mut pool_rx = links.mempool.watch_status();
    let mut stop = links.stop.clone();
    let mut first_seen: Option<(BlockHash, Instant, usize)> = None;
    let max = usize::try_from(limits.max_updates).unwrap_or(usize::MAX);
    let min = usize::try_from(limits.min_updates).unwrap_or(usize::MAX);
    loop {
        if *stop.borrow() {
            return Ok(());
        }
        let tip = tip_rx.borrow_and_update().clone();
        let pool = *pool_rx.borrow_and_update();
        let tip_hash = tip.info.hash;
        // Either a template to mine, or how long to wait (`None`: until something changes).
        let step: Result<Template, Option<Duration>> = 'step: {
            if let Some(source) = &links.source {
                let Some(msgs) = (source.0)(&tip) else {
                    break 'step Err(None);
                };
                break 'step match links.chain.template(tip_hash, msgs, now_ms()).await? {
                    Ok(t) => Ok(t),
                    Err(_) => Err(None),
                };
            }
            if pool.tip != tip_hash || pool.for_tip < min.max(1) {
                break 'step Err(None);
            }
            let (first, recent) = match first_seen {
                Some((h, t, n)) if h == tip_hash => (t, n),
                _ => {
                    let t = Instant::now();
                    let n = recent_contributions(&links.chain, &tip.header).await?;
                    first_seen = Some((tip_hash, t, n));
                    (t, n)
                }
            };
            if pool.for_tip < max {
                let want = recent.clamp(min.max(1), max);
                let window = gather_window(&links.metrics);
                let waited = first.elapsed();
                if pool.for_tip < want && waited < window {
                    break 'step Err(Some(window.saturating_sub(waited)));
                }
            }
            let candidates = links.mempool.candidates(tip_hash).await?;
            match links.chain.template(tip_hash, candidates, now_ms()).await? {
                Ok(t) => Ok(t),
                Err(e) => {
                    debug!(error = %e, "no template");
                    Err(None)
                }
            }
        };
        let template = match step {
            Ok(t) => t,
            Err(timeout) => {
                let waiting = (&mut tip_rx, &mut pool_rx, &mut stop);
                idle(&links, &hasher, &tip.header, waiting, timeout).await?;
                continue;
            }
        };
        let held = template.msgs.len();
        match mine(
            &links,
            &hasher,
            &tip.header,
            template,
            &mut tip_rx,
            &mut pool_rx,
            &mut stop,
        )
        .await?
        {
            MineEnd::Stop => return Ok(()),
            MineEnd::Found | MineEnd::Restart => {}
        }
        debug!(held, "mining round ended");
    }
}

enum MineEnd {
    Found,
    Restart,
    Stop,
}

/// The share target of `parent` and the book, when genesis weighs updates by shares
/// and this node keeps a book.
fn share_job(links: &MinerLinks, parent: &SealedHeader) -> Option<(Target, Arc<ShareBook>)> {
    let book = links.shares.as_ref()?;
    let rule = links.chain.genesis().limits().shares?;
    let target = share_target(links.chain.genesis(), &rule, parent);
    Some((target, Arc::clone(book)))
}

/// Waits as [`wait_change`]. Under a share rule the hash thread meanwhile hashes a header
/// on the tip that can only ever be a share (no body, a block target of 1), so a miner
/// waiting for updates still weighs its worker's next one.
async fn idle(
    links: &MinerLinks,
    hasher: &mpsc::UnboundedSender<Job>,
    tip: &SealedHeader,
    (tip_rx, pool_rx, stop): (
        &mut watch::Receiver<crate::chain_service::Tip>,
        &mut watch::Receiver<crate::mempool::PoolStatus>,
        &mut watch::Receiver<bool>,
    ),
    timeout: Option<Duration>,
) -> Result<(), NodeError> {
    let Some(shares) = share_job(links, tip) else {
        wait_change(tip_rx, pool_rx, stop, timeout).await;
        return Ok(());
    };
    let header = share_only_header(tip, shares.1.miner(), now_ms());
    let search = submit(links, hasher, header.to_bytes(), Target::MIN, Some(shares))?;
    wait_change(tip_rx, pool_rx, stop, timeout).await;
    search.cancel(links).await;
    Ok(())
}

/// A search running on the hash thread.
struct Search {
    cancel: Arc<AtomicBool>,
    reply: oneshot::Receiver<Reply>,
}

impl Search {
    /// Stops the search and records the hashing it did.
    async fn cancel(self, links: &MinerLinks) {
        self.cancel.store(true, Ordering::Relaxed);
        if let Ok((_, tried, took, _)) = self.reply.await {
            record_rate(&links.metrics, tried, took);
        }
    }
}

/// Hands `template` to the hash thread, from a random nonce.
fn submit(
    links: &MinerLinks,
    hasher: &mpsc::UnboundedSender<Job>,
    template: [u8; HEADER_LEN],
    target: Target,
    shares: Option<(Target, Arc<ShareBook>)>,
) -> Result<Search, NodeError> {
    let cancel = Arc::new(AtomicBool::new(false));
    let (reply_tx, reply) = oneshot::channel();
    hasher
        .send(Job {
            template,
            target,
            start: crate::worker::random_seed()? >> 1,
            cancel: Arc::clone(&cancel),
            shares,
            metrics: Arc::clone(&links.metrics),
            reply: reply_tx,
        })
        .map_err(|_| NodeError::ServiceStopped("hash thread"))?;
    Ok(Search { cancel, reply })
}

async fn mine(
    links: &MinerLinks,
    hasher: &mpsc::UnboundedSender<Job>,
    parent: &SealedHeader,
    template: Template,
    tip_rx: &mut watch::Receiver<crate::chain_service::Tip>,
    pool_rx: &mut watch::Receiver<crate::mempool::PoolStatus>,
    stop: &mut watch::Receiver<bool>,
) -> Result<MineEnd, NodeError> {
    let target =
        Target::from_compact(template.header.target).map_err(swarm_chain::ChainError::from)?;
    let mut search = submit(
        links,
        hasher,
        template.header.to_bytes(),
        target,
        share_job(links, parent),
    )?;
    // What the template weighs: a pool that could fill a heavier block (more updates
    // while slots are free, or heavier ones than it holds) restarts the search.
    let height = template.header.height;
    let held_weight = template.msgs.iter().fold(0u64, |sum, m| {
        sum.saturating_add(weight(links.chain.genesis(), m, height))
    });
    let started = Instant::now();
    let end = loop {
        tokio::select! {
            r = &mut search.reply => {
                let (outcome, tried, took, miner) = r.map_err(|_| NodeError::ServiceStopped("hash thread"))?;
                record_rate(&links.metrics, tried, took);
                break found(links, template, outcome, took, miner).await?;
            }
            r = tip_rx.changed() => {
                if r.is_err() { break MineEnd::Stop; }
                break MineEnd::Restart;
            }
            r = pool_rx.changed() => {
                if r.is_err() { break MineEnd::Stop; }
                let s = *pool_rx.borrow();
                if s.best_weight > held_weight { break MineEnd::Restart; }
            }
            () = crate::supervisor::stopped(stop) => break MineEnd::Stop,
        }
    };
    if !matches!(end, MineEnd::Found) {
        search.cancel(links).await;
        debug!(
            elapsed_ms = started.elapsed().as_millis(),
            "search cancelled"
        );
    }
    Ok(end)
}

/// Hash rate of one search, when it ran long enough to measure.
fn record_rate(metrics: &Metrics, tried: u64, took: Duration) {
    metrics.mine_seconds.add(took);
    let secs = took.as_secs_f64();
    if secs > 0.01 {
        #[allow(clippy::cast_precision_loss)]
        metrics.hash_rate.set(tried as f64 / secs);
    }
}

async fn found(
    links: &MinerLinks,
    template: Template,
    outcome: SearchOutcome,
    took: Duration,
    miner: [u8; 32],
) -> Result<MineEnd, NodeError> {
    let SearchOutcome::Found { nonce, .. } = outcome else {
        // The whole nonce space without a hit: rebuild (a new timestamp changes the header).
        return Ok(MineEnd::Restart);
    };
    let mut header = template.header;
    header.miner = miner;
    header.nonce = nonce;
    let block = Block::new(header.seal(), template.msgs);
    let compact = block.to_compact().encode();
    let (height, hash, count) = (header.height, block.hash(), block.msgs().len());
    links.metrics.round_mine_seconds.set(took.as_secs_f64());
    let started = Instant::now();
    let submitted = links.chain.submit_block(block, BlockOrigin::Mined).await?;
    links.metrics.validate_seconds.add(started.elapsed());
    match submitted {
        Ok(Accepted::NewTip { .. }) => {
            links.metrics.blocks_mined.inc();
            links.metrics.blocks_accepted.inc();
            info!(height, %hash, updates = count, mine_ms = took.as_millis(), "mined");
            if let Some(net) = &links.net
                && let Err(e) = net.publish(TopicKind::Blocks, compact).await
            {
                debug!(error = %e, "block not published");
            }
        }
        Ok(other) => debug!(height, ?other, "mined block did not become the tip"),
        Err(e) => warn!(height, error = %e, "own block rejected"),
    }
    Ok(MineEnd::Found)
}

/// Waits until the tip or the pool changes, shutdown, or `timeout`.
async fn wait_change(
    tip_rx: &mut watch::Receiver<crate::chain_service::Tip>,
    pool_rx: &mut watch::Receiver<crate::mempool::PoolStatus>,
    stop: &mut watch::Receiver<bool>,
    timeout: Option<Duration>,
) {
    let sleep = async {
        match timeout {
            Some(t) => tokio::time::sleep(t).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tip_rx.changed() => {}
        _ = pool_rx.changed() => {}
        () = crate::supervisor::stopped(stop) => {}
        () = sleep => {}
    }
}
