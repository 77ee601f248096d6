//! A `--solo` node (no network) trains and mines alone: the chain grows, its model moves
//! away from genesis, and a restart on the same data dir resumes at the stored tip.

mod support;

use std::time::Duration;

use swarm_node::node::Node;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn solo_node_mines_and_its_model_changes_then_resumes() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let data = dir.path().join("data");
    let mut opts = support::options(&genesis, &data, Vec::new(), 7);
    opts.solo = true;
    opts.listen.clear();

    let node = Node::start(opts.clone()).await.unwrap();
    let genesis_root = node.chain().genesis().state().model_root();
    let mut tip_rx = node.chain().watch_tip();
    tokio::time::timeout(
        Duration::from_secs(60),
        tip_rx.wait_for(|t| t.info.height >= 3),
    )
    .await
    .expect("3 blocks within 60 s")
    .unwrap();
    let tip = node.chain().tip();
    assert_ne!(tip.model_root, genesis_root, "blocks must change the model");
    let b1 = node.chain().block_at(1).await.unwrap().unwrap();
    assert!(!b1.msgs().is_empty());
    node.shutdown().await;

    // Resume: a node that neither trains nor mines starts at (at least) the old tip.
    opts.train = false;
    opts.mine = false;
    let node = Node::start(opts).await.unwrap();
    let resumed = node.chain().tip();
    assert!(
        resumed.height >= tip.height,
        "resumed at {} < {}",
        resumed.height,
        tip.height
    );
    assert_eq!(
        node.chain()
            .header_at(tip.height)
            .await
            .unwrap()
            .map(|h| h.hash()),
        Some(tip.hash)
    );
    node.shutdown().await;
}
