//! The worker: one PPO thread (a std thread, so training never blocks tokio's async
//! threads; rl's `run_round` sets flush-to-zero on it for the round).
//!
//! Data flow (DESIGN.md §2, §5): the best tip's global params (chain watch) -> the local
//! model (`swarm_worker::local_model`: the tip's params plus the worker's progress the
//! chain does not hold yet) -> `Worker::run_round` on the local arm -> at the round's end, when the
//! tip has moved, the local model is rebased on it -> once per tip, the progress since
//! the last update becomes an update: a fresh ed25519 pseudonym from the OS RNG (under a
//! share rule, the key the hash thread mined its shares for, with those shares:
//! [`crate::shares`]) -> `UpdateMsg::sign` on that tip -> own mempool (the same checks as gossip) -> the updates
//! topic. The worker does not wait for the block it fed: it trains the next round while
//! the block is mined, relayed and validated, from the block its pool would make of the
//! updates seen so far ([`foresee`]) rather than from the tip plus its own update (it waits only after
//! `MAX_ROUNDS_AHEAD` rounds without a new tip, or after every update under
//! `--unlinkable`). The round's key is dropped (zeroized)
//! right after signing; no key outlives its round.

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use swarm_chain::hash::{BlockHash, MsgId};
use swarm_chain::update::{UpdateMsg, UpdateParts, UpdateStats};
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::round::Worker;
use tokio::runtime::Handle;
use tokio::sync::watch;
use tracing::{debug, info, warn};

use crate::NodeError;
use crate::chain_service::{ChainHandle, Tip};
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::NetworkClient;
use crate::own_layers::{PrivateLayers, SAVE_EVERY};
use crate::privacy::{Privacy, Release};
use crate::shares::ShareBook;
use crate::supervisor::Essential;
use swarm_worker::layers::OwnModel;
use swarm_worker::local_model::{LocalModel, MAX_ROUNDS_AHEAD};
use swarm_worker::privacy::Privatised;

/// What the worker trains and with which seed.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// The local arm (genesis arm + `--env` overrides).
    pub arm: ArmConfig,
    /// PPO hyperparameters (genesis).
    pub ppo: PpoConfig,
    /// Network shape (genesis).
    pub model: ModelConfig,
    /// Seed of the local envs and action sampling.
    pub seed: u64,
    /// The robot's full model (its private layers, when genesis keeps some local).
    pub own: OwnModel,
    /// Where the private layers are kept (none when every layer is shared).
    pub private_store: Option<PrivateLayers>,
    /// Lockstep rounds for unlinkable updates (`--unlinkable`): each round starts from
    /// the tip's params with fresh Adam moments, and after an update the worker waits
    /// for the next tip instead of training on from its own model. What links a node's
    /// consecutive updates by direction is exactly what it keeps between rounds (its
    /// moments, its progress the chain lacks); this keeps neither.
    pub unlinkable: bool,
}

/// What the worker needs from the rest of the node.
#[derive(Debug, Clone)]
pub struct WorkerLinks {
    /// Tip and params.
    pub chain: ChainHandle,
    /// Where its updates go first.
    pub mempool: MempoolHandle,
    /// Gossip (none in `--solo`).
    pub net: Option<NetworkClient>,
    /// The stem own updates leave by (none in `--solo`).
    pub stem: Option<crate::stem::Stem>,
    /// Counters and the round-time split.
    pub metrics: Arc<Metrics>,
    /// Becomes true at shutdown.
    pub stop: watch::Receiver<bool>,
    /// The key and shares each update signs with (genesis `limits.shares` only;
    /// otherwise a fresh key per update, no shares).
    pub shares: Option<Arc<ShareBook>>,
}

/// The worker's published updates that may still enter a block, so the node can count
/// how many of its rounds the chain took (`own_updates_included`).
#[derive(Debug, Default)]
struct OwnUpdates(Vec<(MsgId, BlockHash)>);

impl OwnUpdates {
    fn push(&mut self, id: MsgId, base: BlockHash) {
        self.0.push((id, base));
    }

    /// Our update on `base`, if one was published.
    fn on(&self, base: BlockHash) -> Option<MsgId> {
        self.0
            .iter()
            .rev()
            .find(|(_, b)| *b == base)
            .map(|(id, _)| *id)
    }

    /// Walks the best chain from `new` back to `old` (at most the staleness window),
    /// removes the updates found in those blocks and the ones whose base the new tip no
    /// longer allows; returns how many were found. The new tip's own ids come with it;
    /// only tips the worker did not see (several blocks at once, a reorg) are read back.
    async fn settle(
        &mut self,
        chain: &ChainHandle,
        old: &Tip,
        new: &Tip,
    ) -> Result<u64, NodeError> {
        let window = chain.genesis().limits().staleness_blocks.saturating_add(1);
        let before = self.0.len();
        self.0.retain(|(id, _)| !new.msg_ids.contains(id));
        let mut hash = new.header.parent;
        for _ in 1..window {
            if hash == old.info.hash || self.0.is_empty() {
                break;
            }
            let Some(block) = chain.block(hash).await? else {
                break;
            };
            self.0
                .retain(|(id, _)| !block.msgs().iter().any(|m| m.id() == *id));
            hash = block.header().parent;
        }
        let found = (before - self.0.len()) as u64;
        self.0.retain(|(_, base)| new.allowed_bases.contains(base));
        Ok(found)
    }
}

/// A fresh signing key from the OS RNG (one per round: DESIGN.md §3).
///
/// # Errors
/// `Io` when the OS RNG fails.
pub fn fresh_key() -> Result<SigningKey, NodeError> {
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed).map_err(|e| NodeError::Io {
        context: "reading the OS random number generator".to_owned(),
        source: std::io::Error::other(e.to_string()),
    })?;
    let key = SigningKey::from_bytes(&seed);
    seed.fill(0);
    Ok(key)
}

/// A random u64 from the OS (the default `--seed`).
///
/// # Errors
/// `Io` when the OS RNG fails.
pub fn random_seed() -> Result<u64, NodeError> {
    let mut b = [0u8; 8];
    getrandom::fill(&mut b).map_err(|e| NodeError::Io {
        context: "reading the OS random number generator".to_owned(),
        source: std::io::Error::other(e.to_string()),
    })?;
    Ok(u64::from_le_bytes(b))
}

/// Starts the PPO thread. It builds its envs first (errors end the thread, which the
/// supervisor reports).
///
/// # Errors
/// The arm or the worker cannot be built, or the thread cannot be spawned.
pub fn spawn(
    cfg: &WorkerConfig,
    links: WorkerLinks,
    privacy: Option<Privacy>,
    rt: Handle,
    essential: Essential,
) -> Result<JoinHandle<()>, NodeError> {
    let envs = (0..cfg.ppo.num_envs)
        .map(|_| ArmEnv::new(cfg.arm.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let mut ppo = cfg.ppo.clone();
    if cfg.unlinkable {
        ppo.persist_optimizer = false;
    }
    let worker = Worker::new(envs, &cfg.model, &ppo, cfg.seed)?;
    let own = Own {
        model: cfg.own.clone(),
        store: cfg.private_store.clone(),
    };
    let rounds_ahead = if cfg.unlinkable { 0 } else { MAX_ROUNDS_AHEAD };
    std::thread::Builder::new()
        .name("ppo".to_owned())
        .spawn(move || {
            let _essential = essential;
            if let Err(e) = run(worker, own, rounds_ahead, &links, privacy, &rt)
                && !*links.stop.borrow()
            {
                warn!(error = %e, "worker stopped");
            }
        })
        .map_err(|source| NodeError::Io {
            context: "spawning the PPO thread".to_owned(),
            source,
        })
}

/// What the PPO thread keeps between rounds.
struct Progress {
    /// Rounds trained.
    round: u64,
    /// The tip the local model is based on.
    tip: Tip,
    /// The tip's params plus the progress the chain does not hold yet.
    local: LocalModel,
    /// Published updates that may still enter a block.
    pending: OwnUpdates,
    /// Connected peers, for the progress line (asked once a tip).
    peers: usize,
    /// The DP mechanism and its ledger (`--dp-clip`).
    privacy: Option<Privacy>,
    /// Whether the spent budget was logged (once).
    budget_logged: bool,
    /// The block this node's pool would make on the tip, once the local model moved onto
    /// it ([`foresee`]): the pool version it was built from, and its update count (what
    /// the swarm clip reads).
    foreseen: Option<(u64, u32)>,
}

/// The robot's full model and where its private layers are kept.
struct Own {
    model: OwnModel,
    store: Option<PrivateLayers>,
}

impl Own {
    fn save(&self) -> Result<(), NodeError> {
        self.store.as_ref().map_or(Ok(()), |s| s.save(&self.model))
    }
}

/// One round's wall-clock split.
struct RoundTimes {
    train: Duration,
    wait: Duration,
    publish: Duration,
}

fn run(
    mut worker: Worker<ArmEnv>,
    mut own: Own,
    rounds_ahead: u32,
    links: &WorkerLinks,
    privacy: Option<Privacy>,
    rt: &Handle,
) -> Result<(), NodeError> {
    let genesis = Arc::clone(links.chain.genesis());
    let chain_id = genesis.chain_id();
    let max_norm = genesis.limits().max_update_norm;
    let max_shares = usize::try_from(genesis.limits().max_shares()).unwrap_or(usize::MAX);
    let mut tip_rx = links.chain.watch_tip();
    let mut stop = links.stop.clone();
    let tip = tip_rx.borrow_and_update().clone();
    let mut p = Progress {
        round: 0,
        local: LocalModel::new(tip.info.hash, tip.state.params()).with_rounds_ahead(rounds_ahead),
        tip,
        pending: OwnUpdates::default(),
        peers: 0,
        privacy,
        budget_logged: false,
        foreseen: None,
    };
    if let Some(dp) = &p.privacy {
        links.metrics.set_privacy(dp.view());
    }
    while !*stop.borrow() {
        // Trained as far past the last update as this worker may (blocks stalled; under
        // `--unlinkable` not at all, so that every round starts from a tip the last
        // update is not on): wait for a new tip.
        let mut wait = Duration::ZERO;
        if p.local.should_wait() {
            let wait_started = Instant::now();
            while p.local.should_wait() {
                if !wait_for_tip(rt, &mut tip_rx, &mut stop) {
                    return own.save();
                }
                follow_tip(&mut p, links, rt, &mut tip_rx)?;
            }
            wait = wait_started.elapsed();
        }
        let validated_before = links.metrics.validate_seconds.get();
        // The template is chain work: it counts with the publishing, not the training.
        let foreseeing = Instant::now();
        foresee(&mut p, links, rt)?;
        let foresaw = foreseeing.elapsed();
        let started = Instant::now();
        let block_updates = p.foreseen.map_or(p.tip.header.update_count, |(_, n)| n);
        if p.foreseen.is_some() {
            links.metrics.rounds_foreseen.inc();
        }
        let out = worker.run_round_in(own.model.with_shared(p.local.params()), block_updates)?;
        let train = started.elapsed();
        p.round = p.round.saturating_add(1);
        p.local.trained(own.model.trained(out.params));
        if p.round.is_multiple_of(SAVE_EVERY) {
            own.save()?;
        }
        let stats = UpdateStats {
            episodes: u32::try_from(out.episodes.episodes).unwrap_or(u32::MAX),
            mean_return: out.episodes.mean_return,
            success_rate: out.episodes.success_rate,
        };

        // The tip may have moved while we trained.
        let publish_started = Instant::now();
        follow_tip(&mut p, links, rt, &mut tip_rx)?;
        if let Some(mut update) = p.local.pending_update(max_norm) {
            // Under a share rule an update weighs its shares: without one yet it waits
            // (the progress stays local and goes into a later update).
            let signer = match &links.shares {
                None => Some((fresh_key()?, Vec::new())),
                Some(book) => book.take(&p.tip.header, max_shares)?,
            };
            if let Some((key, shares)) = signer
                && let Some(noise) = release(&mut p, links, &mut update)?
            {
                let parts = UpdateParts {
                    chain_id,
                    base: p.local.base(),
                    pseudonym: [0; 32],
                    update,
                    samples: out.env_steps,
                    stats,
                    shares,
                };
                send_update(&mut p, links, rt, parts, noise.as_ref(), &key)?;
            }
        }
        let times = RoundTimes {
            train,
            wait,
            publish: publish_started.elapsed() + foresaw,
        };
        record_round(&p, &worker, links, &times, stats, validated_before);
    }
    own.save()
}

/// Under differential privacy, clips and noises `update` and records it in the ledger.
/// `None` when it must not leave the node (the budget is spent); else the noise added, if
/// any (without DP, `Some(None)`).
fn release(
    p: &mut Progress,
    links: &WorkerLinks,
    update: &mut [f32],
) -> Result<Option<Option<Privatised>>, NodeError> {
    let Some(dp) = p.privacy.as_mut() else {
        return Ok(Some(None));
    };
    let r = dp.release(update)?;
    let view = dp.view();
    if r == Release::BudgetSpent && !p.budget_logged {
        p.budget_logged = true;
        info!(
            epsilon = format_args!("{:.3}", view.epsilon),
            delta = view.delta,
            releases = view.releases,
            "privacy budget reached: no more updates leave this node"
        );
    }
    links.metrics.set_privacy(view);
    Ok(match r {
        Release::Publish(noise) => Some(Some(noise)),
        Release::BudgetSpent => None,
    })
}

/// Blocks until the tip moves (true) or the node stops (false).
fn wait_for_tip(
    rt: &Handle,
    tip_rx: &mut watch::Receiver<Tip>,
    stop: &mut watch::Receiver<bool>,
) -> bool {
    rt.block_on(async {
        tokio::select! {
            r = tip_rx.changed() => r.is_ok(),
            () = crate::supervisor::stopped(stop) => false,
        }
    })
}

/// When the best tip has moved: counts our updates it took, rebases the local model on
/// it, and refreshes the peer count.
fn follow_tip(
    p: &mut Progress,
    links: &WorkerLinks,
    rt: &Handle,
    tip_rx: &mut watch::Receiver<Tip>,
) -> Result<(), NodeError> {
    let moved = {
        let latest = tip_rx.borrow_and_update();
        (latest.info.hash != p.local.base()).then(|| latest.clone())
    };
    let Some(new_tip) = moved else {
        return Ok(());
    };
    let included = rt.block_on(p.pending.settle(&links.chain, &p.tip, &new_tip))?;
    links.metrics.own_updates_included.add(included);
    p.local.rebase(new_tip.info.hash, new_tip.state.params());
    p.foreseen = None;
    p.tip = new_tip;
    // For the progress line; asked once a tip, not every round.
    if let Some(net) = &links.net {
        p.peers = rt
            .block_on(net.peers())
            .map_or(p.peers, |peers| peers.len());
    }
    Ok(())
}

/// Once our update on the tip is in the pool, moves the local model onto the block the
/// pool would make now (`LocalModel::speculate`: our update and every peer's that has
/// arrived, through the chain's own template), and again whenever the pool changed: the
/// rounds trained while the block is mined then start from where the swarm is about to be
/// instead of from the tip plus our own update, and are stale by only what the block
/// that arrives holds beyond it. In the sim (`--foresight 0.5`, N = 8, 32 seeds) seeing
/// half the peers' updates took the train-ahead worker from +19.5 % episodes over a
/// lockstep worker to -3.0 % (results/tuning.md, "Training from the foreseen block").
fn foresee(p: &mut Progress, links: &WorkerLinks, rt: &Handle) -> Result<(), NodeError> {
    let base = p.local.base();
    let Some(own) = p.pending.on(base) else {
        return Ok(());
    };
    let status = links.mempool.status();
    if status.tip != base || p.foreseen.is_some_and(|(v, _)| v == status.version) {
        return Ok(());
    }
    let candidates = rt.block_on(links.mempool.candidates(base))?;
    let now = crate::chain_service::now_ms();
    let Ok(t) = rt.block_on(links.chain.template(base, candidates, now))? else {
        return Ok(());
    };
    if !t.msgs.iter().any(|m| m.id() == own) {
        return Ok(());
    }
    p.local.speculate(t.state.params());
    p.foreseen = Some((status.version, t.header.update_count));
    Ok(())
}

/// Signs `parts` with the round's key (dropped, hence zeroized, by the caller right
/// after), admits it to our mempool and publishes it; the local model counts it as sent
/// only once the pool took it, and without the DP `noise` (see swarm-worker's `privacy`).
fn send_update(
    p: &mut Progress,
    links: &WorkerLinks,
    rt: &Handle,
    parts: UpdateParts,
    noise: Option<&Privatised>,
    key: &SigningKey,
) -> Result<(), NodeError> {
    let msg = UpdateMsg::sign_with(parts, links.mempool.genesis().config().codec, key);
    let own_id = msg.id();
    // A copy only for the stem (none in `--solo`): the pool takes the message itself.
    let for_stem = links.stem.as_ref().map(|stem| (stem.clone(), msg.clone()));
    let sent = match noise {
        Some(n) => n.without_noise(msg.update()),
        None => msg.update().to_vec(),
    };
    let admission = rt.block_on(links.mempool.insert(msg))?;
    if admission.is_added() {
        p.local.sent(&sent);
        p.pending.push(own_id, p.local.base());
        if let Some((stem, msg)) = for_stem {
            // In the background: a slow stem hop must not hold up training. With no peers
            // yet (a lone node, every round) nothing is sent; our miner still has it.
            rt.spawn(async move { stem.send_own(msg).await });
        }
    } else {
        // A full pool, or the tip moved on again: the progress stays local and goes into
        // the next update.
        debug!(?admission, "own update not admitted");
    }
    Ok(())
}

/// The round's counters, gauges and progress line.
fn record_round(
    p: &Progress,
    worker: &Worker<ArmEnv>,
    links: &WorkerLinks,
    t: &RoundTimes,
    stats: UpdateStats,
    validated_before: f64,
) {
    let m = &links.metrics;
    let mine = Duration::from_secs_f64(m.round_mine_seconds.get().max(0.0));
    m.rounds.inc();
    m.train_seconds.add(t.train);
    m.wait_seconds.add(t.wait);
    m.publish_seconds.add(t.publish);
    m.round_train_seconds.set(t.train.as_secs_f64());
    m.round_wait_seconds.set(t.wait.as_secs_f64());
    m.round_publish_seconds.set(t.publish.as_secs_f64());
    m.round_validate_seconds
        .set((m.validate_seconds.get() - validated_before).max(0.0));
    m.mean_return.set(f64::from(stats.mean_return));
    m.success_rate.set(f64::from(stats.success_rate));
    m.recent_rounds.push(swarm_api::view::RoundPoint {
        round: m.rounds.get(),
        height: p.tip.info.height,
        episodes: stats.episodes,
        mean_return: f64::from(stats.mean_return),
        success_rate: f64::from(stats.success_rate),
        time_ms: crate::chain_service::now_ms(),
    });
    info!(
        height = p.tip.info.height,
        round = p.round,
        env_steps = worker.env_steps(),
        mean_return = format_args!("{:.3}", stats.mean_return),
        success = format_args!("{:.2}", stats.success_rate),
        episodes = stats.episodes,
        peers = p.peers,
        updates = p.tip.header.update_count,
        train_s = format_args!("{:.2}", t.train.as_secs_f64()),
        wait_s = format_args!("{:.2}", t.wait.as_secs_f64()),
        publish_s = format_args!("{:.3}", t.publish.as_secs_f64()),
        mine_s = format_args!("{:.2}", mine.as_secs_f64()),
        // Only under differential privacy (a `None` field is left out of the line).
        dp_epsilon = p.privacy.as_ref().map(|dp| dp.view().epsilon),
        "round"
    );
}
