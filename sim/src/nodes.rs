//! `--nodes` mode: the same measurement against real `swarm-node` processes, to confirm a
//! simulated figure end to end (gossip, mempool, miner, proof of work, sync).
//!
//! One fresh genesis (the devnet spec, timestamped now) in a temp dir; N nodes on
//! 127.0.0.1 with their own data dirs and ports (`--solo` for N = 1), each given the
//! others as `--peer`s and `--seed seed*1000+i` (the simulation's worker seeds). The tip
//! is polled over RPC (`/status`, through swarm-api's `RpcClient`); every `eval_every`
//! blocks its model (`/model/{height}`) is evaluated with rl's deterministic `evaluate`
//! exactly as the simulation does, and training episodes are summed from the blocks'
//! update stats (`/blocks/{height}`). The processes are killed when the run ends, on
//! every path (a drop guard).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use swarm_api::launch::{self, LocalNode};
use swarm_api::{BlockId, RpcClient};
use swarm_rl::arm::ArmEnv;
use swarm_rl::policy::Policy;
use swarm_rl::round::evaluate;
use swarm_worker::genesis::{NodeGenesis, build_config, devnet_spec};

use crate::error::SimError;
use crate::run::{CurvePoint, RunResult, StopRule};
use crate::swarm::worker_seed;

/// What to start and when to stop.
#[derive(Debug, Clone)]
pub struct NodesConfig {
    /// Worker nodes (1 = `--solo`).
    pub workers: usize,
    /// Run seed.
    pub seed: u64,
    /// The `swarm-node` binary.
    pub node_bin: PathBuf,
    /// Wall-clock limit.
    pub timeout: Duration,
    /// Evaluate every this many blocks.
    pub eval_every: u64,
    /// Deterministic evaluation episodes.
    pub eval_episodes: usize,
    /// Success threshold.
    pub threshold: f32,
}

/// Kills and reaps the node processes when dropped.
struct Nodes(Vec<Child>);

impl Drop for Nodes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A free loopback port (bound then released; the node binds it right after).
fn free_port() -> Result<u16, SimError> {
    launch::free_port().map_err(|e| SimError::io("finding a free port", e))
}

/// Runs the nodes until the tip model reaches the threshold or the timeout; the result in
/// the simulation's shape (chain time is not measured here: `chain_s` is 0).
///
/// # Errors
/// The genesis cannot be written, a node cannot start, or RPC answers garbage.
pub fn run_nodes(
    cfg: &NodesConfig,
    mut on_eval: impl FnMut(&CurvePoint),
) -> Result<RunResult, SimError> {
    if cfg.workers == 0 {
        return Err(SimError::config("workers", "at least one"));
    }
    let dir = tempfile::tempdir().map_err(|e| SimError::io("creating a temp dir", e))?;
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX));
    let config = build_config(&devnet_spec(now))?;
    let genesis = NodeGenesis::from_config(config.clone())?;
    let genesis_path = dir.path().join("genesis.json");
    let text = serde_json::to_string_pretty(&config)
        .map_err(|e| SimError::config("genesis", e.to_string()))?;
    std::fs::write(&genesis_path, text).map_err(|e| SimError::io("writing genesis", e))?;

    let p2p: Vec<u16> = (0..cfg.workers)
        .map(|_| free_port())
        .collect::<Result<_, _>>()?;
    let rpc: Vec<u16> = (0..cfg.workers)
        .map(|_| free_port())
        .collect::<Result<_, _>>()?;
    let mut nodes = Nodes(Vec::new());
    for i in 0..cfg.workers {
        let log = std::fs::File::create(dir.path().join(format!("node-{i}.log")))
            .map_err(|e| SimError::io("creating a node log", e))?;
        let data_dir = dir.path().join(format!("node-{i}"));
        let node = LocalNode {
            genesis: &genesis_path,
            data_dir: &data_dir,
            p2p_port: p2p[i],
            rpc_port: rpc[i],
            peers: &p2p,
            seed: worker_seed(cfg.seed, i),
            solo: cfg.workers == 1,
        };
        let child = Command::new(&cfg.node_bin)
            .args(node.args())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(|e| SimError::io(format!("starting {}", cfg.node_bin.display()), e))?;
        nodes.0.push(child);
    }

    let policy = Policy::new(&genesis.spec, &genesis.model)?;
    let mut env = ArmEnv::new(genesis.arm)?;
    let stop = StopRule::default();
    let client = RpcClient::with_timeout(
        &format!("http://127.0.0.1:{}", rpc[0]),
        Duration::from_secs(10),
    );
    let param_count = u64::from(genesis.genesis.config().model.param_count);
    let started = Instant::now();
    let (mut seen, mut episodes, mut env_steps, mut last_eval) = (0u64, 0u64, 0u64, 0u64);
    let mut curve = Vec::new();
    let mut reached = false;
    let mut final_success = 0.0;
    while started.elapsed() < cfg.timeout {
        std::thread::sleep(Duration::from_millis(500));
        let Ok(status) = client.status() else {
            continue; // not up yet
        };
        let height = status.chain.height;
        for h in seen + 1..=height {
            for m in client.block(BlockId::Height(h))?.msgs {
                episodes += u64::from(m.episodes);
                env_steps += m.samples;
            }
        }
        seen = seen.max(height);
        if height < last_eval + cfg.eval_every.max(1) {
            continue;
        }
        last_eval = height;
        let params = client.model(BlockId::Height(height), param_count)?;
        let e = evaluate(
            &policy,
            &params,
            &mut env,
            cfg.eval_episodes,
            stop.eval_seed,
        )?;
        let point = CurvePoint {
            round: height,
            episodes_per_worker: episodes as f64 / cfg.workers as f64,
            env_steps,
            success_rate: e.success_rate,
            mean_return: e.mean_return,
            train_success_rate: 0.0,
        };
        on_eval(&point);
        curve.push(point);
        final_success = e.success_rate;
        if e.success_rate >= cfg.threshold {
            reached = true;
            break;
        }
    }
    drop(nodes);
    let wall_s = started.elapsed().as_secs_f64();
    Ok(RunResult {
        workers: cfg.workers,
        seed: cfg.seed,
        reached,
        rounds: seen,
        episodes_per_worker: episodes as f64 / cfg.workers as f64,
        env_steps,
        final_success_rate: final_success,
        wall_s,
        train_s: wall_s,
        chain_s: 0.0,
        eval_s: 0.0,
        mean_updates: 0.0,
        stale_share: 0.0,
        linkage: None,
        step_norm_p50: 0.0,
        step_norm_p90: 0.0,
        step_norm_max: 0.0,
        byzantine_blocks: 0,
        curve,
    })
}
