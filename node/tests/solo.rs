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

/// `--unlinkable`: every update is one round trained from the tip it is signed on, with
/// fresh Adam moments, and the worker trains no further until the next tip. Blocks here
/// take longer than a round (a worker that trained ahead would pack several rounds, from
/// its own model, into one update), so both halves show: each block's update is exactly
/// what a fresh-moment PPO round from the parent's model gives, and the worker trained
/// no round it did not publish (but the one in progress).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unlinkable_node_publishes_one_fresh_round_per_tip() {
    use swarm_rl::arm::ArmEnv;
    use swarm_rl::round::Worker;

    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let mut opts = support::options(&genesis, &dir.path().join("data"), Vec::new(), 11);
    opts.solo = true;
    opts.listen.clear();
    opts.unlinkable = true;
    let node = Node::start(opts).await.unwrap();
    let mut tip_rx = node.chain().watch_tip();
    tokio::time::timeout(
        Duration::from_secs(120),
        tip_rx.wait_for(|t| t.info.height >= 4),
    )
    .await
    .expect("4 blocks within 120 s")
    .unwrap();
    let rounds = node.metrics().rounds.get();
    let height = node.chain().tip().height;
    let mut blocks = Vec::new();
    for h in 1..=4 {
        let block = node.chain().block_at(h).await.unwrap().unwrap();
        let parent = block.header().parent;
        let start = node.chain().state_at(parent).await.unwrap().unwrap();
        blocks.push((block, start.params().to_vec()));
    }
    node.shutdown().await;
    assert!(
        rounds <= height + 1,
        "{rounds} rounds trained for {height} blocks: the worker trained ahead"
    );

    // The same worker outside the node: the same seed and arm, moments reset each round.
    let g = swarm_worker::genesis::NodeGenesis::load(&genesis).unwrap();
    let mut ppo = g.ppo.clone();
    ppo.persist_optimizer = false;
    let envs = (0..ppo.num_envs)
        .map(|_| ArmEnv::new(g.arm.clone()))
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    let mut solo = Worker::new(envs, &g.model, &ppo, 11).unwrap();
    for (h, (block, start)) in (1..).zip(&blocks) {
        let [msg] = block.msgs() else {
            panic!("block {h} holds {} updates", block.msgs().len());
        };
        assert_eq!(msg.base(), block.header().parent, "block {h}: a stale base");
        let trained = solo.run_round(start).unwrap().params;
        let far = start
            .iter()
            .zip(&trained)
            .zip(msg.update())
            .map(|((s, t), u)| (s - t - u).abs())
            .fold(0.0f32, f32::max);
        assert!(far < 1e-5, "block {h}'s update is {far} from a fresh round");
    }
}
