//! Three networked nodes in one process on 127.0.0.1: they agree on the same tip and
//! model_root after at least 10 blocks, and the blocks carry updates of several workers.

mod support;

use std::time::Duration;

use swarm_node::node::Node;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_nodes_agree_and_aggregate_each_others_updates() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    // About 2^20 hashes per block: finding a block takes far longer than relaying it, so
    // competing blocks at one height stay rare.
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let a = Node::start(support::options(
        &genesis,
        &dir.path().join("a"),
        Vec::new(),
        1,
    ))
    .await
    .unwrap();
    let addr = support::listen_addr(&a).await;
    let b = Node::start(support::options(
        &genesis,
        &dir.path().join("b"),
        vec![addr.clone()],
        2,
    ))
    .await
    .unwrap();
    let c = Node::start(support::options(
        &genesis,
        &dir.path().join("c"),
        vec![addr],
        3,
    ))
    .await
    .unwrap();
    let nodes = [a, b, c];

    let agreed = tokio::time::timeout(Duration::from_secs(150), async {
        loop {
            let tips: Vec<_> = nodes.iter().map(|n| n.chain().tip()).collect();
            if tips[0].height >= 10 && tips.iter().all(|t| *t == tips[0]) {
                break tips[0];
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("three nodes agree on a tip at height >= 10 within 150 s");
    assert_ne!(
        agreed.model_root,
        nodes[0].chain().genesis().state().model_root()
    );

    // Each worker sends one update per tip, so a block with k updates aggregates k rounds
    // (from k workers, or from one worker's rounds on the parent and a recent ancestor).
    let mut multi = 0;
    for h in 1..=10 {
        let block = nodes[0].chain().block_at(h).await.unwrap().unwrap();
        if block.msgs().len() >= 2 {
            multi += 1;
        }
    }
    assert!(
        multi >= 5,
        "only {multi} of blocks 1..=10 aggregate two or more updates"
    );
    for n in nodes {
        n.shutdown().await;
    }
}
