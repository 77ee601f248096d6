//! Private layers on a real node: under a genesis that shares only the middle layer, the
//! node's blocks carry updates of the shared layers alone, and the node keeps its own
//! trained input and output layers in its data dir, never in the chain.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::Duration;

use swarm_node::node::Node;
use swarm_node::own_layers::FILE;
use swarm_worker::NodeGenesis;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_sends_only_the_shared_layers_and_keeps_its_private_ones() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x207f_ffff);
    spec.hidden = vec![16, 16];
    spec.shared_layers = Some(vec![1]);
    let genesis = support::write_genesis(dir.path(), &spec);
    let g = NodeGenesis::load(&genesis).unwrap();
    let data = dir.path().join("data");
    let mut opts = support::options(&genesis, &data, Vec::new(), 7);
    opts.solo = true;
    opts.listen.clear();

    let node = Node::start(opts).await.unwrap();
    let mut tip_rx = node.chain().watch_tip();
    // Past the first save (every 16 rounds; a block a round or so).
    tokio::time::timeout(
        Duration::from_secs(90),
        tip_rx.wait_for(|t| t.info.height >= 20),
    )
    .await
    .expect("20 blocks within 90 s")
    .unwrap();
    let shared = g.layers.shared_len();
    assert_eq!(
        node.chain().watch_tip().borrow().state.params().len(),
        shared
    );
    let b1 = node.chain().block_at(1).await.unwrap().unwrap();
    assert!(b1.msgs().iter().all(|m| m.update().len() == shared));
    node.shutdown().await;

    let bytes = std::fs::read(data.join(FILE)).expect("the private layers are on disk");
    let private_len = g.layers.full_len() - shared;
    assert_eq!(bytes.len(), private_len * 4);
    let stored = swarm_rl::policy::import_params(&bytes, private_len).unwrap();
    let init = g.layers.private_part(&g.initial_full().unwrap());
    let moved = stored
        .iter()
        .zip(&init)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-4, "the private layers were trained: {moved}");
}
