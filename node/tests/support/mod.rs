#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Shared by the node's integration tests: a small, fast test genesis and node options on
//! 127.0.0.1.

#![allow(dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use swarm_chain::genesis::Activation;
use swarm_node::chain_service::now_ms;
use swarm_node::genesis::{GenesisSpec, build_config, devnet_spec};
use swarm_node::node::{Node, NodeOptions};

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
        peers,
        rpc: None,
        mine: true,
        train: true,
        solo: false,
        mdns: false,
        env: Vec::new(),
        seed: Some(seed),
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

/// Logs to the test output when `RUST_LOG` is set.
pub fn init_logs() {
    if std::env::var_os("RUST_LOG").is_some() {
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_test_writer()
            .try_init();
    }
}
