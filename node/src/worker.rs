//! The worker: one PPO thread (a std thread, so training never blocks tokio's async
//! threads; rl's `run_round` sets flush-to-zero on it for the round).
//!
//! Data flow (DESIGN.md §2, §5): the best tip's global params (chain watch) -> the local
//! model (`local_model.rs`: the tip's params plus the worker's progress the chain does
//! not hold yet) -> `Worker::run_round` on the local arm -> at the round's end, when the
//! tip has moved, the local model is rebased on it -> once per tip, the progress since
//! the last update becomes an update: a fresh ed25519 pseudonym from the OS RNG ->
//! `UpdateMsg::sign` on that tip -> own mempool (the same checks as gossip) -> the updates
//! topic. The worker does not wait for the block it fed: it trains the next round while
//! the block is mined, relayed and validated (it waits only after
//! `MAX_ROUNDS_AHEAD` rounds without a new tip). The round's key is dropped (zeroized)
//! right after signing; no key outlives its round.

use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use swarm_chain::Encode;
use swarm_chain::hash::{BlockHash, MsgId};
use swarm_chain::update::{UpdateMsg, UpdateParts, UpdateStats};
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::round::Worker;
use tokio::runtime::Handle;
use tokio::sync::watch;
use tracing::{info, warn};

use crate::NodeError;
use crate::chain_service::{ChainHandle, Tip};
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::{NetworkClient, TopicKind};
use crate::supervisor::Essential;
use swarm_worker::local_model::LocalModel;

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
    /// Counters and the round-time split.
    pub metrics: Arc<Metrics>,
    /// Becomes true at shutdown.
    pub stop: watch::Receiver<bool>,
}

/// The worker's published updates that may still enter a block, so the node can count
/// how many of its rounds the chain took (`own_updates_included`).
#[derive(Debug, Default)]
struct OwnUpdates(Vec<(MsgId, BlockHash)>);

impl OwnUpdates {
    fn push(&mut self, id: MsgId, base: BlockHash) {
        self.0.push((id, base));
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
    rt: Handle,
    essential: Essential,
) -> Result<JoinHandle<()>, NodeError> {
    let envs = (0..cfg.ppo.num_envs)
        .map(|_| ArmEnv::new(cfg.arm.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let worker = Worker::new(envs, &cfg.model, &cfg.ppo, cfg.seed)?;
    std::thread::Builder::new()
        .name("ppo".to_owned())
        .spawn(move || {
            let _essential = essential;
            if let Err(e) = run(worker, &links, &rt)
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

fn run(mut worker: Worker<ArmEnv>, links: &WorkerLinks, rt: &Handle) -> Result<(), NodeError> {
    let chain = &links.chain;
    let genesis = Arc::clone(chain.genesis());
    let chain_id = genesis.chain_id();
    let max_norm = genesis.limits().max_update_norm;
    let m = &links.metrics;
    let mut tip_rx = chain.watch_tip();
    let mut stop = links.stop.clone();
    let mut round = 0u64;
    let mut pending = OwnUpdates::default();
    let mut tip = tip_rx.borrow_and_update().clone();
    let mut local = LocalModel::new(tip.info.hash, tip.state.params());
    let mut peers = 0usize;
    while !*stop.borrow() {
        let validated_before = links.metrics.validate_seconds.get();
        let started = Instant::now();
        let out = worker.run_round(local.params())?;
        let train = started.elapsed();
        round = round.saturating_add(1);
        local.trained(out.params);
        let stats = UpdateStats {
            episodes: u32::try_from(out.episodes.episodes).unwrap_or(u32::MAX),
            mean_return: out.episodes.mean_return,
            success_rate: out.episodes.success_rate,
        };

        // The tip may have moved while we trained, or we may have trained far enough
        // ahead to wait for it (blocks stalled).
        let mut wait = Duration::ZERO;
        if local.should_wait() {
            let wait_started = Instant::now();
            let moved = rt.block_on(async {
                tokio::select! {
                    r = tip_rx.changed() => r.is_ok(),
                    () = crate::supervisor::stopped(&mut stop) => false,
                }
            });
            if !moved {
                break;
            }
            wait = wait_started.elapsed();
        }
        let publish_started = Instant::now();
        let moved = {
            let latest = tip_rx.borrow_and_update();
            (latest.info.hash != local.base()).then(|| latest.clone())
        };
        if let Some(new_tip) = moved {
            let included = rt.block_on(pending.settle(chain, &tip, &new_tip))?;
            m.own_updates_included.add(included);
            local.rebase(new_tip.info.hash, new_tip.state.params());
            tip = new_tip;
            // For the progress line; asked once a tip, not every round.
            if let Some(net) = &links.net {
                peers = rt.block_on(net.peers()).map_or(peers, |p| p.len());
            }
        }
        if let Some(update) = local.pending_update(max_norm) {
            let key = fresh_key()?;
            let msg = UpdateMsg::sign(
                UpdateParts {
                    chain_id,
                    base: local.base(),
                    pseudonym: [0; 32],
                    update,
                    samples: out.env_steps,
                    stats,
                },
                &key,
            );
            drop(key);
            let own_id = msg.id();
            let bytes = msg.encode();
            let sent = msg.update().to_vec();
            let admission = rt.block_on(links.mempool.insert(msg))?;
            if admission.is_added() {
                local.sent(&sent);
                pending.push(own_id, local.base());
                if let Some(net) = &links.net
                    && let Err(e) = rt.block_on(net.publish(TopicKind::Updates, bytes))
                {
                    // No peers yet: our miner still has it.
                    info!(error = %e, "update not published");
                }
            } else {
                // A full pool, or the tip moved on again: the progress stays local and
                // goes into the next update.
                info!(?admission, "own update not admitted");
            }
        }
        let publish = publish_started.elapsed();

        let mine = Duration::from_secs_f64(m.round_mine_seconds.get().max(0.0));
        m.rounds.inc();
        m.train_seconds.add(train);
        m.wait_seconds.add(wait);
        m.publish_seconds.add(publish);
        m.round_train_seconds.set(train.as_secs_f64());
        m.round_wait_seconds.set(wait.as_secs_f64());
        m.round_publish_seconds.set(publish.as_secs_f64());
        m.round_validate_seconds
            .set((m.validate_seconds.get() - validated_before).max(0.0));
        m.mean_return.set(f64::from(stats.mean_return));
        m.success_rate.set(f64::from(stats.success_rate));
        info!(
            height = tip.info.height,
            round,
            env_steps = worker.env_steps(),
            mean_return = format_args!("{:.3}", stats.mean_return),
            success = format_args!("{:.2}", stats.success_rate),
            episodes = stats.episodes,
            peers,
            updates = tip.header.update_count,
            train_s = format_args!("{:.2}", train.as_secs_f64()),
            wait_s = format_args!("{:.2}", wait.as_secs_f64()),
            publish_s = format_args!("{:.3}", publish.as_secs_f64()),
            mine_s = format_args!("{:.2}", mine.as_secs_f64()),
            "round"
        );
    }
    Ok(())
}
