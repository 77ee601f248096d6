#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Shared by the node's integration tests: a small, fast test genesis and node options on
//! 127.0.0.1, in-process nodes ([`setup`]) or only a chain service and mempool over a
//! stored chain ([`services`]; the chain itself from `swarm_chain::testkit`), child
//! processes of the node's binaries ([`procs`]), and a raw libp2p peer ([`raw`]).

#![allow(dead_code, unreachable_pub)]

pub mod procs;
pub mod raw;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use swarm_api::RpcClient;
use swarm_chain::block::{Block, Checked};
use swarm_chain::blocktree::{Chain, TipInfo};
use swarm_node::chain_service::ChainHandle;

use swarm_chain::genesis::Activation;
use swarm_node::chain_service::now_ms;
use swarm_node::node::{Node, NodeOptions};
use swarm_worker::genesis::{GenesisSpec, build_config, devnet_spec};

/// A deterministic signing key per seed (the tests' pseudonyms).
pub fn key(seed: u64) -> ed25519_dalek::SigningKey {
    let mut sk = [7u8; 32];
    sk[..8].copy_from_slice(&seed.to_le_bytes());
    ed25519_dalek::SigningKey::from_bytes(&sk)
}

/// A valid signed update of `len` values on `base` (small values, well inside the norm
/// bound), signed by [`key`]`(seed)`.
pub fn signed_update(
    g: &swarm_chain::Genesis,
    base: swarm_chain::BlockHash,
    seed: u64,
    len: usize,
) -> swarm_chain::UpdateMsg {
    let values = (0..len)
        .map(|j| ((seed as usize * 31 + j * 7) % 17) as f32 * 1e-4 - 8e-4)
        .collect();
    swarm_chain::UpdateMsg::sign(
        swarm_chain::UpdateParts {
            chain_id: g.chain_id(),
            base,
            pseudonym: [0; 32],
            update: values,
            samples: 64,
            stats: swarm_chain::UpdateStats {
                episodes: 2,
                mean_return: 0.5,
                success_rate: 0.0,
            },
            shares: Vec::new(),
        },
        &key(seed),
    )
}

/// A genesis with a tiny model and short rounds; `pow_limit` sets the hashing per block.
pub fn test_spec(pow_limit: u32) -> GenesisSpec {
    let mut spec = devnet_spec(now_ms().saturating_sub(1_000));
    spec.chain_name = "swarm-rl-test".to_owned();
    spec.pow_limit = swarm_consensus::CompactTarget(pow_limit);
    spec.target_block_ms = 300;
    // Slow adjustment: the difficulty stays near the floor for the whole test.
    spec.half_life_ms = 3_600_000;
    spec.max_future_drift_ms = 10_000;
    spec.hidden = vec![16];
    spec.activation = Activation::Tanh;
    spec.ppo.num_envs = 2;
    spec.ppo.rollout_steps = 32;
    spec.ppo.minibatch_size = 32;
    spec.ppo.epochs = 2;
    // The learning bounds of these tests were measured at the fixed clip; devnet3 runs
    // the devnet's swarm clip.
    spec.ppo.swarm_clip = None;
    // The raw peers of these tests sign updates without hashing for them; the tests of
    // share weighting (devnet3, shares) put the devnet's rule back.
    spec.shares = None;
    // Without share weights the median's hold on a Sybil is gone, and on this small model
    // the unweighted scaled median learns slower than the mean (byzantine_miner's honest
    // last third: 10.7-17.6 over 6 runs against 15.8-20.9 over 16 with the mean), so the
    // node tests' learning bounds keep the mean; devnet3 runs the devnet's pair.
    spec.aggregation = swarm_chain::aggregate::AggregationRule::SqrtScaledMean;
    // The raw peers build their messages as f32 (devnet3 and devnet_script run the
    // devnet's int8).
    spec.codec = swarm_chain::codec::UpdateCodec::F32;
    // Blocks of at most 8 (f32) updates, as these tests' attack and flood figures were
    // measured with; the devnet's 32 is a byte budget for int8.
    spec.max_updates = 8;
    spec
}

/// Writes `spec` as genesis.json in `dir`.
pub fn write_genesis(dir: &Path, spec: &GenesisSpec) -> PathBuf {
    let config = build_config(spec).expect("test genesis builds");
    let path = dir.join("genesis.json");
    std::fs::write(&path, serde_json::to_string_pretty(&config).unwrap()).unwrap();
    path
}

/// Options for a networked node on 127.0.0.1 (no mDNS, no RPC).
pub fn options(
    genesis: &Path,
    data_dir: &Path,
    peers: Vec<libp2p::Multiaddr>,
    seed: u64,
) -> NodeOptions {
    NodeOptions {
        genesis: genesis.to_owned(),
        data_dir: data_dir.to_owned(),
        listen: vec!["/ip4/127.0.0.1/tcp/0".parse().unwrap()],
        announce: Vec::new(),
        peers,
        rpc: None,
        mine: true,
        train: true,
        solo: false,
        mdns: false,
        env: Vec::new(),
        seed: Some(seed),
        // Archival: these tests read whole chains back (`best_blocks`); pruning has its
        // own (snapshot_sync, and the devnet script's nodes run the default).
        keep_blocks: None,
        dp: None,
        stem: swarm_node::stem::StemConfig::default(),
        observe_log: None,
        unlinkable: false,
    }
}

/// The node's first listen address (waits for the listener).
pub async fn listen_addr(node: &Node) -> libp2p::Multiaddr {
    let net = node.net().expect("networked node");
    for _ in 0..100 {
        if let Some(a) = net.listen_addrs().await.unwrap().into_iter().next() {
            return a;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("node never listened");
}

/// Starts `n` networked nodes on `genesis` with data dirs `dir/n0, n1, ...` and seeds
/// 1..=n, each dialing every earlier one (a full mesh, as scripts/devnet.sh bootstraps);
/// returns them with their listen addresses.
pub async fn setup(genesis: &Path, dir: &Path, n: usize) -> (Vec<Node>, Vec<libp2p::Multiaddr>) {
    let mut nodes = Vec::with_capacity(n);
    let mut addrs: Vec<libp2p::Multiaddr> = Vec::with_capacity(n);
    for i in 0..n {
        let seed = u64::try_from(i).unwrap() + 1;
        let opts = options(genesis, &dir.join(format!("n{i}")), addrs.clone(), seed);
        let node = Node::start(opts).await.unwrap();
        addrs.push(listen_addr(&node).await);
        nodes.push(node);
    }
    (nodes, addrs)
}

/// Logs to the test output when `RUST_LOG` is set.
pub fn init_logs() {
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
    }
}

/// Polls `cond` every 100 ms until it holds; panics naming `what` after `limit`.
pub async fn eventually<F, Fut>(limit: Duration, what: &str, mut cond: F)
where
    F: FnMut() -> Fut,
    Fut: Future<Output = bool>,
{
    let start = Instant::now();
    loop {
        if cond().await {
            return;
        }
        assert!(
            start.elapsed() < limit,
            "timed out after {limit:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits until every node reports the same tip, at height `min_height` or more.
pub async fn converge(nodes: &[&Node], min_height: u64, limit: Duration) -> TipInfo {
    let start = Instant::now();
    loop {
        let tips: Vec<TipInfo> = nodes.iter().map(|n| n.chain().tip()).collect();
        if tips[0].height >= min_height && tips.iter().all(|t| *t == tips[0]) {
            return tips[0];
        }
        assert!(
            start.elapsed() < limit,
            "no agreement at height >= {min_height} within {limit:?}: {:?}",
            tips.iter().map(|t| (t.height, t.hash)).collect::<Vec<_>>()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The best chain of `chain`, heights 1 to its tip.
pub async fn best_blocks(chain: &ChainHandle) -> Vec<Block<Checked>> {
    let tip = chain.tip().height;
    let mut out = Vec::new();
    let mut from = 1;
    while from <= tip {
        let page = chain.block_range(from, 64).await.unwrap();
        let Some(last) = page.last() else {
            break;
        };
        from = last.header().height + 1;
        out.extend(page);
    }
    out
}

/// Panics if a MsgId or a pseudonym appears twice in `blocks`; returns the message count.
pub fn assert_unique_msgs(blocks: &[Block<Checked>]) -> usize {
    let mut ids = std::collections::HashSet::new();
    let mut keys = std::collections::HashSet::new();
    for b in blocks {
        for m in b.msgs() {
            assert!(
                ids.insert(m.id()),
                "message {} twice (again at height {})",
                m.id(),
                b.header().height
            );
            assert!(
                keys.insert(*m.pseudonym()),
                "pseudonym {} twice (again at height {})",
                hex::encode(m.pseudonym()),
                b.header().height
            );
        }
    }
    ids.len()
}

/// swarm-api's client of the RPC at `addr` (5 s per request). Its calls block: make them
/// through [`rpc`] from async code.
pub fn client(addr: SocketAddr) -> RpcClient {
    RpcClient::with_timeout(&format!("http://{addr}"), Duration::from_secs(5))
}

/// Runs the blocking RPC call `f` on `client` off the async threads (the node under test
/// may be serving on them).
pub async fn rpc<T: Send + 'static>(
    client: &RpcClient,
    f: impl FnOnce(&RpcClient) -> T + Send + 'static,
) -> T {
    let c = client.clone();
    tokio::task::spawn_blocking(move || f(&c))
        .await
        .expect("RPC call panicked")
}

/// Peak resident set of this process (`VmHWM`), in KiB.
pub fn vm_hwm_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Serialises the multi-node tests of one binary: two of them at once would fight for the
/// CI's two cores and turn timeouts into flakes.
pub async fn serial() -> tokio::sync::MutexGuard<'static, ()> {
    static LOCK: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());
    LOCK.lock().await
}

/// A chain service and mempool over an opened chain.
pub struct Services {
    pub chain: swarm_node::chain_service::ChainHandle,
    pub mempool: swarm_node::mempool::MempoolHandle,
    pub service: swarm_node::chain_service::ChainService,
    pub supervisor: swarm_node::supervisor::Supervisor,
    pub _exits: tokio::sync::mpsc::UnboundedReceiver<swarm_node::supervisor::Exit>,
}

/// Starts the chain service and the mempool over `chain` (inside a runtime).
pub fn services(chain: Chain) -> Services {
    use std::sync::Arc;
    use swarm_node::{chain_service::ChainService, mempool, supervisor::Supervisor};
    let (supervisor, exits) = Supervisor::new();
    let genesis = Arc::new(chain.genesis().clone());
    let (service, events) = ChainService::spawn(chain, supervisor.guard("chain")).unwrap();
    let handle = service.handle();
    let pool = mempool::spawn(
        Arc::clone(&genesis),
        mempool::MempoolConfig::for_genesis(&genesis),
        handle.watch_tip(),
        events,
        supervisor.guard("mempool"),
    );
    Services {
        chain: handle,
        mempool: pool,
        service,
        supervisor,
        _exits: exits,
    }
}

/// Episode-weighted mean return the updates of blocks `from..=to` of `chain`'s best chain
/// report (an attacker's updates report no episodes, so they do not count).
pub async fn mean_return(chain: &ChainHandle, from: u64, to: u64) -> f64 {
    let (mut sum, mut episodes) = (0.0, 0.0);
    for h in from..=to {
        let block = chain.block_at(h).await.unwrap().unwrap();
        for m in block.msgs() {
            let s = m.stats();
            sum += f64::from(s.mean_return) * f64::from(s.episodes);
            episodes += f64::from(s.episodes);
        }
    }
    sum / episodes.max(1.0)
}

/// The L2 length of the model step `block` made: its state's params minus its parent's.
pub async fn block_step(chain: &ChainHandle, block: &Block<Checked>) -> f64 {
    let parent = chain
        .state_at(block.header().parent)
        .await
        .unwrap()
        .unwrap();
    let state = chain
        .state_at(block.header().hash())
        .await
        .unwrap()
        .unwrap();
    let step: Vec<f32> = state
        .params()
        .iter()
        .zip(parent.params())
        .map(|(a, b)| a - b)
        .collect();
    swarm_chain::validate::l2_norm(&step)
}

/// Whether a test needing a tool the machine may lack should skip: with `why` (what is
/// missing) it says so and skips, unless `require` is set in the environment (as
/// scripts/test.sh sets it once it has installed the tool), where the lack is a failure.
pub fn skip(test: &str, require: &str, why: Option<String>) -> bool {
    let Some(why) = why else { return false };
    assert!(
        std::env::var_os(require).is_none(),
        "{require} is set but {why}"
    );
    eprintln!("SKIPPED {test}: {why}");
    true
}
