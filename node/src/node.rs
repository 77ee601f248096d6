//! Assembly: builds every service of a node from its options, runs them, and stops them.
//!
//! Start order (each step only needs the ones before it): genesis (chain + rl checks) ->
//! local arm (`--env`) -> data dir -> chain (the store refuses another genesis) -> chain
//! service thread -> mempool task -> network (gossip and frame limits from genesis; skipped
//! in `--solo`) -> sync -> router -> RPC -> miner -> worker. Every essential part holds a
//! supervisor guard: if one ends while the node runs (a panic included) the node stops
//! with an error.
//!
//! Shutdown (SIGINT/SIGTERM or [`Node::shutdown`]): the stop flag ends the worker (after
//! its current round), the miner (its search is cancelled) and the router; then the chain
//! thread finishes the request in progress (its store transaction) and is joined. A
//! restart on the same data dir resumes at the stored tip.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use libp2p::Multiaddr;
use swarm_chain::blocktree::{Chain, ChainOptions};
use swarm_rl::arm::ArmConfig;
use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

use crate::NodeError;
use crate::chain_service::{ChainEvent, ChainHandle, ChainService, Clock};
use crate::cli::Cli;
use crate::compact::CompactCtx;
use crate::mempool::{self, MempoolConfig, MempoolHandle};
use crate::metrics::Metrics;
use crate::network::{self, FrameLimits, GossipLimits, NetworkClient, NetworkConfig};
use crate::observe::Observer;
use crate::router::Router;
use crate::shares::ShareBook;
use crate::stem::{Stem, StemConfig};
use crate::supervisor::{Exit, Supervisor};
use crate::worker::{self, WorkerConfig, WorkerLinks};
use crate::{identity, miner, sync};
use swarm_worker::genesis::NodeGenesis;

/// Everything that configures one node (the command line, or a test).
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// genesis.json.
    pub genesis: PathBuf,
    /// Block store and node key.
    pub data_dir: PathBuf,
    /// Listen addresses.
    pub listen: Vec<Multiaddr>,
    /// Addresses announced to peers as this node's (`--announce`).
    pub announce: Vec<Multiaddr>,
    /// Bootstrap peers (genesis's are added).
    pub peers: Vec<Multiaddr>,
    /// RPC address (`None`: no RPC server).
    pub rpc: Option<SocketAddr>,
    /// Mine blocks.
    pub mine: bool,
    /// Train and publish updates.
    pub train: bool,
    /// No network at all.
    pub solo: bool,
    /// mDNS discovery.
    pub mdns: bool,
    /// Local arm overrides.
    pub env: Vec<(String, String)>,
    /// Seed of the local envs (random when `None`).
    pub seed: Option<u64>,
    /// Block bodies kept below the tip (`None`: archival, every body kept).
    pub keep_blocks: Option<u64>,
    /// Differential privacy of the published updates (`None`: none).
    pub dp: Option<swarm_worker::privacy::DpConfig>,
    /// The Dandelion stem (DESIGN.md §4).
    pub stem: StemConfig,
    /// Where to log what this node observes of every update (`None`: no log).
    pub observe_log: Option<PathBuf>,
    /// Rounds from the tip with fresh optimizer moments, one update a tip
    /// (`--unlinkable`, DESIGN.md §5).
    pub unlinkable: bool,
}

impl NodeOptions {
    /// The options a command line asks for.
    #[must_use]
    pub fn from_cli(cli: &Cli) -> Self {
        Self {
            genesis: cli.genesis.clone(),
            data_dir: cli.data_dir.clone(),
            listen: vec![cli.listen.clone()],
            announce: cli.announce.clone(),
            peers: cli.peers.clone(),
            rpc: Some(cli.rpc),
            mine: !cli.no_mine,
            train: !cli.no_train,
            solo: cli.solo,
            mdns: !cli.no_mdns,
            env: cli.env.clone(),
            seed: cli.seed,
            keep_blocks: (!cli.archive).then_some(cli.keep_blocks),
            dp: cli
                .dp_clip
                .zip(cli.dp_noise)
                .map(|(clip, noise_multiplier)| swarm_worker::privacy::DpConfig {
                    clip,
                    noise_multiplier,
                    delta: cli.dp_delta,
                    epsilon_budget: cli.dp_epsilon_budget,
                }),
            stem: StemConfig {
                own: !cli.no_stem,
                fluff: cli.stem_fluff,
                ..StemConfig::default()
            },
            observe_log: cli.observe_log.clone(),
            unlinkable: cli.unlinkable,
        }
    }
}

/// Settings that are not command-line flags: knobs for tests (and, for the clock, an
/// operator's stopgap). Kept apart from [`NodeOptions`] so that adding one does not touch
/// every place that spells the options out.
#[derive(Debug, Clone, Default)]
pub struct NodeTuning {
    /// Added to the wall clock wherever the node reads the time for the chain (the
    /// future-timestamp rule, the miner's header timestamps), in milliseconds. Zero in
    /// production; the clock-skew tests set it to play a node whose clock is off.
    pub clock_offset_ms: i64,
    /// Connection caps (per peer, per IP, in total); tests lower them to reach them cheaply.
    pub connections: network::ConnectionCaps,
    /// Where the miner takes its blocks' updates from instead of the mempool: the
    /// Byzantine miner of the trust tests, hashing at the node's own rate. Never set in
    /// production.
    pub block_source: Option<miner::BlockSource>,
}

/// A running node.
#[derive(Debug)]
pub struct Node {
    chain_service: ChainService,
    chain: ChainHandle,
    mempool: MempoolHandle,
    net: Option<NetworkClient>,
    metrics: Arc<Metrics>,
    stop: watch::Sender<bool>,
    exits: mpsc::UnboundedReceiver<Exit>,
    rpc_addr: Option<SocketAddr>,
    rpc_task: Option<tokio::task::JoinHandle<()>>,
    network_task: Option<tokio::task::JoinHandle<()>>,
}

fn network_config(
    opts: &NodeOptions,
    genesis: &NodeGenesis,
    tuning: &NodeTuning,
) -> Result<NetworkConfig, NodeError> {
    let keypair = identity::load_or_create(&opts.data_dir)?;
    let g = &genesis.genesis;
    let mut cfg = NetworkConfig::new(keypair, g.chain_id().to_hex());
    cfg.listen.clone_from(&opts.listen);
    cfg.announce.clone_from(&opts.announce);
    cfg.bootstrap.clone_from(&opts.peers);
    for p in &g.config().bootstrap_peers {
        let addr = crate::cli::parse_multiaddr(p).map_err(|_| NodeError::Genesis {
            field: "bootstrap_peers".to_owned(),
            problem: format!("{p:?} is not a multiaddr"),
        })?;
        if !cfg.bootstrap.contains(&addr) {
            cfg.bootstrap.push(addr);
        }
    }
    cfg.mdns = opts.mdns;
    cfg.connections = tuning.connections;
    let l = g.limits();
    let max_updates = usize::try_from(l.max_updates).unwrap_or(usize::MAX);
    let max_block = usize::try_from(l.max_block_bytes).unwrap_or(usize::MAX);
    cfg.gossip_limits = GossipLimits {
        max_update_bytes: usize::try_from(l.max_msg_bytes).unwrap_or(usize::MAX),
        // Blocks are gossiped compactly: header, count, ids.
        max_block_bytes: swarm_chain::HEADER_LEN
            .saturating_add(4)
            .saturating_add(max_updates.saturating_mul(32)),
    };
    let defaults = FrameLimits::default();
    cfg.frame_limits = FrameLimits {
        // A stem request carries one update message.
        max_request_bytes: defaults.max_request_bytes.max(
            usize::try_from(l.max_msg_bytes)
                .unwrap_or(usize::MAX)
                .saturating_add(1024),
        ),
        // A page of blocks plus one block that overflows it, plus framing.
        max_response_bytes: defaults.max_response_bytes.max(
            crate::wire::BLOCK_PAGE_BYTES
                .saturating_add(max_block)
                .saturating_add(64 * 1024),
        ),
    };
    Ok(cfg)
}

/// The handles every task after the chain service and the mempool is given (the network
/// client once it runs; none in `--solo`).
struct Links {
    chain: ChainHandle,
    mempool: MempoolHandle,
    net: Option<NetworkClient>,
    /// The stem own updates take (with the network).
    stem: Option<Stem>,
    metrics: Arc<Metrics>,
    stop: watch::Receiver<bool>,
    /// The shares the hash thread finds for the worker's next update (genesis
    /// `limits.shares` only).
    shares: Option<Arc<ShareBook>>,
}

/// Creates the data dir, opens the chain (the store refuses another genesis) off the
/// async threads, and starts the chain service thread.
async fn open_chain(
    opts: &NodeOptions,
    genesis: &NodeGenesis,
    tuning: &NodeTuning,
    supervisor: &Supervisor,
) -> Result<(ChainService, mpsc::Receiver<ChainEvent>), NodeError> {
    std::fs::create_dir_all(&opts.data_dir).map_err(|source| NodeError::Io {
        context: format!("creating data dir {}", opts.data_dir.display()),
        source,
    })?;
    let chain = {
        let dir = opts.data_dir.clone();
        let g = genesis.genesis.clone();
        let chain_opts = ChainOptions {
            keep_blocks: opts.keep_blocks,
            ..ChainOptions::default()
        };
        tokio::task::spawn_blocking(move || Chain::open_with(&dir, g, chain_opts))
            .await
            .map_err(|_| NodeError::ServiceStopped("chain open"))??
    };
    let clock = Clock {
        offset_ms: tuning.clock_offset_ms,
    };
    ChainService::spawn_with_clock(chain, clock, supervisor.guard("chain"))
}

/// The network event loop (metered), the stem, sync and the router; returns the network
/// client, the stem and the event loop's task.
fn start_network(
    opts: &NodeOptions,
    genesis: &NodeGenesis,
    tuning: &NodeTuning,
    links: &Links,
    supervisor: &Supervisor,
) -> Result<(NetworkClient, Stem, tokio::task::JoinHandle<()>), NodeError> {
    let cfg = network_config(opts, genesis, tuning)?;
    let (client, net_events, event_loop) = links
        .metrics
        .with_registry(|registry| network::new_metered(cfg, registry))?;
    let observer = match &opts.observe_log {
        Some(path) => Some(Arc::new(Observer::create(path, client.local_peer_id())?)),
        None => None,
    };
    let stem = Stem::new(
        client.clone(),
        links.mempool.clone(),
        links.chain.clone(),
        opts.stem,
        observer.clone(),
    )?;
    let task = tokio::spawn(event_loop.run());
    let sync = sync::spawn(
        links.chain.clone(),
        links.mempool.clone(),
        client.clone(),
        Arc::clone(&links.metrics),
        supervisor.guard("sync"),
    );
    let router = Router {
        ctx: CompactCtx {
            chain: links.chain.clone(),
            mempool: links.mempool.clone(),
            net: client.clone(),
            metrics: Arc::clone(&links.metrics),
            fetches: crate::fetch_slots::FetchSlots::default(),
        },
        sync,
        stem: stem.clone(),
        observer,
    };
    tokio::spawn(router.run(net_events, links.stop.clone(), supervisor.guard("router")));
    info!(peer_id = %client.local_peer_id(), "network started");
    Ok((client, stem, task))
}

/// The RPC server on `addr`; returns the bound address and its task.
async fn start_rpc(
    addr: SocketAddr,
    links: &Links,
) -> Result<(SocketAddr, tokio::task::JoinHandle<()>), NodeError> {
    let (bound, task) = crate::rpc::serve(
        addr,
        crate::rpc::RpcCtx {
            chain: links.chain.clone(),
            mempool: links.mempool.clone(),
            net: links.net.clone(),
            metrics: Arc::clone(&links.metrics),
            start_height: links.chain.tip().height,
        },
    )
    .await?;
    info!(rpc = %bound, "rpc listening");
    Ok((bound, task))
}

/// The miner task (and its hash thread).
fn start_miner(links: &Links, source: Option<miner::BlockSource>, supervisor: &Supervisor) {
    let miner_links = miner::MinerLinks {
        chain: links.chain.clone(),
        mempool: links.mempool.clone(),
        net: links.net.clone(),
        metrics: Arc::clone(&links.metrics),
        stop: links.stop.clone(),
        shares: links.shares.clone(),
        source,
    };
    let (e1, e2) = (supervisor.guard("miner"), supervisor.guard("hash"));
    tokio::spawn(async move {
        if let Err(e) = miner::run(miner_links, e1, e2).await {
            warn!(error = %e, "miner stopped");
        }
    });
}

/// Refuses DP settings whose noise alone would take every update past genesis
/// `max_update_norm` (the noise's norm is `sigma * clip * sqrt(n)` within a percent for
/// n parameters): such a node could never publish.
fn check_dp_noise(
    dp: &swarm_worker::privacy::DpConfig,
    genesis: &NodeGenesis,
) -> Result<(), NodeError> {
    let g = &genesis.genesis;
    let n = g.config().model.param_count;
    let max = g.limits().max_update_norm;
    if let Err(noise) = swarm_worker::privacy::noise_fits(dp.clip, dp.noise_multiplier, n, max) {
        return Err(NodeError::Usage(format!(
            "--dp-clip {} with --dp-noise {}: the noise's norm is ~{noise:.1} over {n} parameters, \
             and genesis max_update_norm is {max}: every update would be invalid \
             (keep clip * sigma * sqrt(n) under the bound)",
            dp.clip, dp.noise_multiplier
        )));
    }
    Ok(())
}

/// The PPO worker thread on the local arm (`--seed`, or one from the OS).
fn start_worker(
    opts: &NodeOptions,
    genesis: &NodeGenesis,
    arm: ArmConfig,
    links: &Links,
    supervisor: &Supervisor,
) -> Result<(), NodeError> {
    let seed = match opts.seed {
        Some(s) => s,
        None => worker::random_seed()?,
    };
    let (own, private_store) = crate::own_layers::PrivateLayers::open(&opts.data_dir, genesis)?;
    let cfg = WorkerConfig {
        arm,
        ppo: genesis.ppo.clone(),
        model: genesis.model.clone(),
        seed,
        own,
        private_store,
        unlinkable: opts.unlinkable,
    };
    let privacy = match opts.dp {
        Some(dp) => {
            check_dp_noise(&dp, genesis)?;
            Some(crate::privacy::Privacy::open(&opts.data_dir, dp)?)
        }
        None => None,
    };
    worker::spawn(
        &cfg,
        WorkerLinks {
            chain: links.chain.clone(),
            mempool: links.mempool.clone(),
            net: links.net.clone(),
            stem: links.stem.clone(),
            metrics: Arc::clone(&links.metrics),
            stop: links.stop.clone(),
            shares: links.shares.clone(),
        },
        privacy,
        tokio::runtime::Handle::current(),
        supervisor.guard("worker"),
    )?;
    Ok(())
}

impl Node {
    /// Builds and starts every service (module docs).
    ///
    /// # Errors
    /// A bad genesis, a bad `--env`, a data dir of another chain, a busy port, ...: the
    /// error says which.
    pub async fn start(opts: NodeOptions) -> Result<Self, NodeError> {
        Self::start_with(opts, NodeTuning::default()).await
    }

    /// As [`Self::start`], with `tuning` applied.
    ///
    /// # Errors
    /// As [`Self::start`].
    pub async fn start_with(opts: NodeOptions, tuning: NodeTuning) -> Result<Self, NodeError> {
        let genesis = NodeGenesis::load(&opts.genesis)?;
        let arm = genesis.local_arm(&opts.env)?;
        let (supervisor, exits) = Supervisor::new();
        let metrics = Arc::new(Metrics::default());
        let (chain_service, events) = open_chain(&opts, &genesis, &tuning, &supervisor).await?;
        let chain = chain_service.handle();
        let g = Arc::clone(chain.genesis());
        let mempool = mempool::spawn(
            Arc::clone(&g),
            MempoolConfig::for_genesis(&g),
            chain.watch_tip(),
            events,
            supervisor.guard("mempool"),
        );
        let (stop, stop_rx) = watch::channel(false);
        let links = Links {
            chain: chain.clone(),
            mempool: mempool.clone(),
            net: None,
            stem: None,
            metrics: Arc::clone(&metrics),
            stop: stop_rx,
            shares: match g.limits().shares {
                Some(_) => Some(Arc::new(ShareBook::new()?)),
                None => None,
            },
        };
        let (net, stem, network_task) = if opts.solo {
            (None, None, None)
        } else {
            let (client, stem, task) =
                start_network(&opts, &genesis, &tuning, &links, &supervisor)?;
            (Some(client), Some(stem), Some(task))
        };
        let links = Links { net, stem, ..links };
        let (rpc_addr, rpc_task) = match opts.rpc {
            Some(addr) => {
                let (bound, task) = start_rpc(addr, &links).await?;
                (Some(bound), Some(task))
            }
            None => (None, None),
        };
        if opts.mine {
            start_miner(&links, tuning.block_source.clone(), &supervisor);
        }
        if opts.train {
            start_worker(&opts, &genesis, arm, &links, &supervisor)?;
        }
        let tip = chain.tip();
        info!(chain = %g.config().chain_name, genesis = %g.header().hash(), height = tip.height,
            tip = %tip.hash, solo = opts.solo, mine = opts.mine, train = opts.train, "node started");
        Ok(Self {
            chain_service,
            chain,
            mempool,
            net: links.net,
            metrics,
            stop,
            exits,
            rpc_addr,
            rpc_task,
            network_task,
        })
    }

    /// The chain service.
    #[must_use]
    pub fn chain(&self) -> &ChainHandle {
        &self.chain
    }

    /// The mempool.
    #[must_use]
    pub fn mempool(&self) -> &MempoolHandle {
        &self.mempool
    }

    /// The network client (none in `--solo`).
    #[must_use]
    pub fn net(&self) -> Option<&NetworkClient> {
        self.net.as_ref()
    }

    /// The counters.
    #[must_use]
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// Where the RPC server listens.
    #[must_use]
    pub const fn rpc_addr(&self) -> Option<SocketAddr> {
        self.rpc_addr
    }

    /// Runs until `shutdown` resolves (then stops cleanly) or an essential task ends
    /// (then stops and returns the error).
    ///
    /// # Errors
    /// `TaskDied`, or the error `shutdown` resolved with.
    pub async fn run_until(
        mut self,
        shutdown: impl Future<Output = Result<(), NodeError>>,
    ) -> Result<(), NodeError> {
        let result = tokio::select! {
            r = shutdown => r,
            exit = self.exits.recv() => match exit {
                Some(Exit { name, panicked }) => {
                    let how = if panicked { "panicked" } else { "exited" };
                    error!(task = name, how, "essential task ended; stopping");
                    Err(NodeError::TaskDied { name, how })
                }
                None => Ok(()),
            },
        };
        self.shutdown().await;
        result
    }

    /// Stops everything (module docs) and waits for the chain thread.
    pub async fn shutdown(self) {
        info!("shutting down");
        self.stop.send_replace(true);
        let Self {
            chain_service,
            chain,
            mempool,
            net,
            network_task,
            rpc_task,
            ..
        } = self;
        if let Some(t) = rpc_task {
            t.abort();
        }
        drop((chain, mempool));
        chain_service.shutdown().await;
        drop(net);
        if let Some(t) = network_task {
            t.abort();
        }
    }
}
