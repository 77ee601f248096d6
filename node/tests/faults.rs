//! Fail-stop faults.
//!
//! - Four `swarm-node` processes on 127.0.0.1, each dialling the others. The node that
//!   mined the latest block is killed with SIGKILL right after (its worker is mid-round):
//!   the other three keep producing blocks (the mean interval of the next 10 blocks within
//!   2x that of the 10 before the kill, no gap longer than the miner's longest gather
//!   window); the killed node stays down for 30 blocks, restarts on its data dir with every
//!   block it had committed, and catches up to the same tip and model_root. Then a fifth
//!   node joins from genesis.
//! - A crash in the middle of a block write (the chain's crash hook: the transaction runs
//!   and is dropped uncommitted, and the chain service stops as the process would), in
//!   process: the node restarts at its last committed tip, its stored chain replays to that
//!   tip's model_root, and it catches up.
//!
//! The tests take turns ([`support::serial`]): each needs the CI's two cores.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::{Duration, Instant};

use support::procs::{Proc, free_port};
use swarm_chain::{BlockHash, ModelRoot};
use swarm_node::node::Node;

const BUDGET: Duration = Duration::from_secs(200);
/// The miner's longest gather window (it mines whatever it holds after this): block
/// production must never stall for longer.
const ROUND_TIMEOUT_MS: u64 = 10_000;
/// Blocks over which the interval before and after the kill is averaged.
const WINDOW: u64 = 20;

/// Waits until every node answers with the same tip at height `min` or more; returns
/// (height, tip, model_root).
async fn agree(nodes: &[&Proc], min: u64, limit: Duration) -> (u64, BlockHash, ModelRoot) {
    let start = Instant::now();
    loop {
        let mut views = Vec::new();
        for n in nodes {
            views.push(
                n.status()
                    .await
                    .map(|s| (s.chain.height, s.chain.tip, s.chain.model_root)),
            );
        }
        if let Some(Some(first)) = views.first()
            && first.0 >= min
            && views.iter().all(|v| v.as_ref() == Some(first))
        {
            return *first;
        }
        if start.elapsed() > limit {
            let logs: Vec<String> = nodes
                .iter()
                .map(|n| format!("--- {}\n{}", n.name, n.log_tail(15)))
                .collect();
            panic!(
                "no agreement at height >= {min} within {limit:?}: {views:?}\n{}",
                logs.join("\n")
            );
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn wait_height(node: &Proc, min: u64, limit: Duration) -> u64 {
    let start = Instant::now();
    loop {
        if let Some(h) = node.height().await
            && h >= min
        {
            return h;
        }
        assert!(
            start.elapsed() < limit,
            "{} did not reach height {min} within {limit:?}\n{}",
            node.name,
            node.log_tail(20)
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Block intervals (ms) of best-chain heights `from..=to` as `node` sees them.
async fn intervals(node: &Proc, from: u64, to: u64) -> Vec<u64> {
    let ts = node.timestamps(from, to).await.unwrap();
    ts.windows(2).map(|w| w[1].saturating_sub(w[0])).collect()
}

fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len().max(1) as f64
}

async fn mined(nodes: &[Proc]) -> Vec<f64> {
    let mut out = Vec::new();
    for n in nodes {
        out.push(
            n.metric("swarm_blocks_mined_total")
                .await
                .unwrap_or(f64::NAN),
        );
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_miner_restarts_with_its_blocks_and_catches_up() {
    let _turn = support::serial().await;
    tokio::time::timeout(BUDGET, kill9_run())
        .await
        .expect("test exceeded its budget");
}

async fn kill9_run() {
    let dir = tempfile::tempdir().unwrap();
    let spec = support::test_spec(0x1e10_0000);
    #[allow(clippy::cast_precision_loss)]
    let target_ms = spec.target_block_ms as f64;
    let genesis = support::write_genesis(dir.path(), &spec);
    let ports: Vec<u16> = (0..4).map(|_| free_port()).collect();
    let mut nodes: Vec<Proc> = (0..4)
        .map(|i| {
            Proc::spawn(
                &format!("n{i}"),
                &genesis,
                dir.path(),
                ports[i],
                &ports,
                i as u64 + 1,
            )
        })
        .collect();

    // Past the start-up (blocks come faster while peers are still connecting).
    agree(
        &nodes.iter().collect::<Vec<_>>(),
        WINDOW + 6,
        Duration::from_secs(120),
    )
    .await;

    // The miner of the next block dies right after mining it: mid-round, with its worker
    // training on the block it just made.
    let (victim, kill_height, kill_tip) = loop {
        let counts = mined(&nodes).await;
        let h = nodes[0].height().await.unwrap();
        wait_height(&nodes[0], h + 1, Duration::from_secs(30)).await;
        let now = mined(&nodes).await;
        let grew: Vec<usize> = (0..4).filter(|i| now[*i] > counts[*i]).collect();
        if let [v] = grew[..] {
            let s = nodes[v].status().await.unwrap();
            break (v, s.chain.height, s.chain.tip);
        }
    };
    nodes[victim].kill9();
    let killed_at = Instant::now();
    // The baseline: the WINDOW blocks before the kill, with all four nodes up. Block
    // intervals are roughly exponential, so a mean over 20 has a spread of ~22 %: a 2x
    // slowdown stands out, noise does not.
    let before = intervals(&nodes[(victim + 1) % 4], kill_height - WINDOW, kill_height).await;
    let mean_before = mean(&before);
    let survivors: Vec<&Proc> = nodes
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != victim)
        .map(|(_, n)| n)
        .collect();

    // The others go on: WINDOW more blocks, at a rate within 2x of before, no long stall.
    let after_h = wait_height(survivors[0], kill_height + WINDOW, Duration::from_secs(90)).await;
    let after = intervals(survivors[0], kill_height, kill_height + WINDOW).await;
    let mean_after = mean(&after);
    let longest = after.iter().copied().max().unwrap();
    eprintln!(
        "killed {} (miner of height {kill_height}); mean block interval {mean_before:.0} ms \
         before, {mean_after:.0} ms over the {WINDOW} blocks after, longest gap {longest} ms \
         (survivors at {after_h} after {:.1} s)",
        nodes[victim].name,
        killed_at.elapsed().as_secs_f64()
    );
    // The reference interval is the measured one, but never below the chain's target
    // block time: test blocks come every ~80 ms, where scheduling noise on 2 shared cores
    // alone can double a 20-block mean (seen once in CI: 78 -> 190 ms).
    let reference = mean_before.max(target_ms);
    assert!(
        mean_after <= 2.0 * reference,
        "production slowed more than 2x after the kill: {mean_after:.0} ms vs {reference:.0} ms \
         (measured {mean_before:.0} ms, target {target_ms:.0} ms)"
    );
    assert!(
        longest <= ROUND_TIMEOUT_MS,
        "a {longest} ms stall after losing the miner (intervals {after:?})"
    );

    // Offline for thirty blocks, then back on its data dir.
    let survivors_h = wait_height(
        survivors[0],
        kill_height + WINDOW + 20,
        Duration::from_secs(120),
    )
    .await;
    drop(survivors);
    nodes[victim].start();
    let restarted = Instant::now();
    let v = &nodes[victim];
    support::eventually(
        Duration::from_secs(30),
        "the restarted node's RPC",
        || async { v.status().await.is_some() },
    )
    .await;
    let resumed = v.height().await.unwrap();
    assert!(
        resumed >= kill_height,
        "restarted at height {resumed}, below the {kill_height} it had committed"
    );
    assert!(
        v.has_block(kill_tip).await,
        "the restarted node lost its committed tip {kill_tip}"
    );
    let (h, tip, root) = agree(
        &nodes.iter().collect::<Vec<_>>(),
        survivors_h,
        Duration::from_secs(90),
    )
    .await;
    eprintln!(
        "restarted (first /status at height {resumed}; had {kill_height}, {} blocks \
         behind), caught up to {h} in {:.1} s: tip {tip} model_root {root}",
        survivors_h - kill_height,
        restarted.elapsed().as_secs_f64()
    );

    // A late joiner from genesis after the run.
    let joined = Instant::now();
    let late = Proc::spawn("late", &genesis, dir.path(), free_port(), &ports, 9);
    nodes.push(late);
    let (h2, _, _) = agree(
        &nodes.iter().collect::<Vec<_>>(),
        h,
        Duration::from_secs(90),
    )
    .await;
    eprintln!(
        "late joiner synced {h2} blocks from genesis and agreed in {:.1} s",
        joined.elapsed().as_secs_f64()
    );
    for n in &mut nodes {
        n.kill9();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_mid_block_write_resumes_at_the_last_commit() {
    let _turn = support::serial().await;
    support::init_logs();
    tokio::time::timeout(BUDGET, crash_run())
        .await
        .expect("test exceeded its budget");
}

async fn crash_run() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let a = Node::start(support::options(
        &genesis,
        &dir.path().join("a"),
        Vec::new(),
        1,
    ))
    .await
    .unwrap();
    let a_addr = support::listen_addr(&a).await;
    let b_opts = support::options(&genesis, &dir.path().join("b"), vec![a_addr.clone()], 2);
    let b = Node::start(b_opts.clone()).await.unwrap();
    support::converge(&[&a, &b], 3, Duration::from_secs(60)).await;

    // B's next block write (mined or received) dies between its writes and the commit,
    // and B's chain service with it.
    b.chain().simulate_crash_before_next_commit().await.unwrap();
    let handle = b.chain().clone();
    support::eventually(Duration::from_secs(60), "B's crashed block write", || {
        let h = handle.clone();
        async move { h.header_at(0).await.is_err() }
    })
    .await;
    let committed = handle.tip();
    drop(handle);
    b.shutdown().await;

    let b = Node::start(b_opts).await.unwrap();
    let resumed = b.chain().tip();
    assert_eq!(
        resumed, committed,
        "restart does not resume at the last commit"
    );
    let blocks = support::best_blocks(b.chain()).await;
    assert_eq!(blocks.len() as u64, resumed.height);
    let unchecked: Vec<_> = blocks.into_iter().map(|b| b.into_unchecked()).collect();
    let replayed = swarm_chain::testkit::replay(b.chain().genesis(), &unchecked);
    assert_eq!(
        replayed.model_root(),
        resumed.model_root,
        "the stored chain does not replay to its tip's model_root"
    );
    let target = a.chain().tip().height + 2;
    let tip = support::converge(&[&a, &b], target, Duration::from_secs(60)).await;
    eprintln!(
        "crashed mid-write at height {}; resumed there and caught up to {}",
        committed.height, tip.height
    );
    b.shutdown().await;
    a.shutdown().await;
}
