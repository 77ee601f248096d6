#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
//! Three networked nodes in one process on 127.0.0.1: they agree on the same tip and
//! model_root after 30 blocks, the blocks carry updates of several workers, and the mean
//! return the chain records rises.

mod support;

use std::time::Duration;

/// Blocks the nodes must agree on; the learning check compares its first and last third.
const AGREE_HEIGHT: u64 = 30;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_nodes_agree_and_aggregate_each_others_updates() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    // About 2^20 hashes per block: finding a block takes far longer than relaying it, so
    // competing blocks at one height stay rare.
    // Updates weighed by shares, aggregated and encoded as on the devnet.
    let mut spec = support::test_spec(0x1e10_0000);
    let devnet = swarm_worker::genesis::devnet_spec(0);
    (spec.shares, spec.aggregation, spec.codec) = (devnet.shares, devnet.aggregation, devnet.codec);
    spec.ppo.swarm_clip = devnet.ppo.swarm_clip;
    let genesis = support::write_genesis(dir.path(), &spec);
    let (nodes, _) = support::setup(&genesis, dir.path(), 3).await;

    let agreed = tokio::time::timeout(Duration::from_secs(150), async {
        loop {
            let tips: Vec<_> = nodes.iter().map(|n| n.chain().tip()).collect();
            if tips[0].height >= AGREE_HEIGHT && tips.iter().all(|t| *t == tips[0]) {
                break tips[0];
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("three nodes agree on a tip within 150 s");
    assert_ne!(
        agreed.model_root,
        nodes[0].chain().genesis().state().model_root()
    );

    // Each worker sends one update per tip (its progress since its last one), so a block
    // with k updates aggregates k workers' work (or one worker's on the parent and on a
    // recent ancestor).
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

    // The learning curve the chain records: the episode-weighted mean return of the
    // updates in the first and the last third of the chain.
    let third = AGREE_HEIGHT / 3;
    let early = support::mean_return(nodes[0].chain(), 1, third).await;
    let late = support::mean_return(nodes[0].chain(), AGREE_HEIGHT - third + 1, AGREE_HEIGHT).await;
    eprintln!("chain mean return: blocks 1..={third}: {early:.3}, last {third} blocks: {late:.3}");
    // Measured on both gemm paths with the devnet's swarm clip and the workers training
    // from the foreseen block (8 runs): early 3.5-9.1, late 12.4-17.2, a rise of 6.5-11.8
    // (from the tip plus the own update, 8 runs: 6.5-14.0; at the fixed clip, 7 runs:
    // 8.0-15.5); a rise of 2 keeps every run 4 clear.
    assert!(
        late > early + 2.0,
        "mean return recorded in the chain did not rise: {early:.3} -> {late:.3}"
    );
    // While a block is mined, the workers train from the block their pool foresees: 0.90-0.95
    // of all rounds in 11 runs (the rest are the rounds before an update is sent on a tip).
    let (rounds, foreseen) = nodes.iter().fold((0, 0), |(r, f), n| {
        let m = n.metrics();
        (r + m.rounds.get(), f + m.rounds_foreseen.get())
    });
    eprintln!("rounds {rounds}, of them from a foreseen block {foreseen}");
    assert!(
        foreseen * 2 > rounds,
        "only {foreseen} of {rounds} rounds started from a foreseen block"
    );
    for n in nodes {
        n.shutdown().await;
    }
}
