#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
//! Kademlia discovery among real nodes: six nodes on a star (each bootstraps from node 0
//! only, no mDNS) find each other through the chain's DHT, so every node reaches at least
//! three peers and a gossipsub mesh that goes beyond the hub.

mod support;

use std::time::{Duration, Instant};

use swarm_node::network::TopicKind;
use swarm_node::node::Node;

const NODES: usize = 6;
/// Peers every node must reach (the hub alone gives a leaf one).
const MIN_PEERS: usize = 3;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_star_of_bootstrap_peers_becomes_a_mesh() {
    support::init_logs();
    let _serial = support::serial().await;
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let mut nodes: Vec<Node> = Vec::with_capacity(NODES);
    let mut hub = Vec::new();
    for i in 0..NODES {
        let mut opts = support::options(
            &genesis,
            &dir.path().join(format!("n{i}")),
            hub.clone(),
            i as u64 + 1,
        );
        opts.mine = false;
        opts.train = false;
        let node = Node::start(opts).await.unwrap();
        if i == 0 {
            hub.push(support::listen_addr(&node).await);
        }
        nodes.push(node);
    }
    let started = Instant::now();
    support::eventually(
        Duration::from_secs(60),
        "every node reaches MIN_PEERS peers",
        || async {
            let mut ok = true;
            for n in &nodes {
                ok &= n.net().unwrap().peers().await.unwrap().len() >= MIN_PEERS;
            }
            ok
        },
    )
    .await;
    let took = started.elapsed();
    // The mesh: every leaf's blocks mesh holds a peer other than the hub.
    let hub_id = nodes[0].net().unwrap().local_peer_id();
    support::eventually(
        Duration::from_secs(30),
        "every leaf meshes with another leaf",
        || async {
            let mut ok = true;
            for n in &nodes[1..] {
                let mesh = n
                    .net()
                    .unwrap()
                    .mesh_peers(TopicKind::Blocks)
                    .await
                    .unwrap();
                ok &= mesh.iter().any(|p| *p != hub_id);
            }
            ok
        },
    )
    .await;
    let mut counts = Vec::new();
    for n in &nodes {
        counts.push(n.net().unwrap().peers().await.unwrap().len());
    }
    println!(
        "star of {NODES}: every node at >= {MIN_PEERS} peers after {took:.1?}; peers {counts:?}"
    );
    for n in nodes {
        n.shutdown().await;
    }
}
