//! The round-time figures of a local devnet: N networked nodes in this process on
//! 127.0.0.1 (the same services `swarm-node` runs, sharing this machine's cores as the
//! devnet's processes do), each dialing every earlier one. Run by hand:
//!
//! `cargo run --release -p swarm-node --example devnet_figures -- [genesis.json] [nodes] [seconds]`
//!
//! Prints, per node and on average: seconds per round spent training, publishing (sign,
//! admit, gossip, rebase), waiting for a new tip, hashing and validating; bytes on the
//! wire per round (libp2p's bandwidth transport, all protocols, both directions); block
//! propagation from the first node that accepted a block (its miner) to the last; the
//! chain's share of a round (the worker's wall time not spent training: publishing and
//! waiting), the CPU that hashing and validation take beside the worker, and the L2 norm
//! of each block's model step (the distribution `limits.max_step_norm` is chosen from).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement tool, not node code

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use swarm_chain::hash::BlockHash;
use swarm_node::node::{Node, NodeOptions};

fn options(genesis: &Path, dir: PathBuf, peers: Vec<libp2p::Multiaddr>, seed: u64) -> NodeOptions {
    NodeOptions {
        genesis: genesis.to_owned(),
        data_dir: dir,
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
        keep_blocks: Some(swarm_chain::blocktree::DEFAULT_KEEP_BLOCKS),
        dp: None,
        stem: swarm_node::stem::StemConfig::default(),
        observe_log: None,
        unlinkable: false,
    }
}

async fn listen_addr(node: &Node) -> libp2p::Multiaddr {
    let net = node.net().unwrap();
    loop {
        if let Some(a) = net.listen_addrs().await.unwrap().into_iter().next() {
            return a;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn percentile(sorted: &[f64], p: usize) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[(sorted.len() * p / 100).min(sorted.len() - 1)]
}

#[allow(clippy::cast_precision_loss)]
#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let genesis = PathBuf::from(args.next().unwrap_or_else(|| "genesis.json".to_owned()));
    let n: usize = args.next().map_or(3, |a| a.parse().expect("nodes"));
    let seconds: u64 = args.next().map_or(60, |a| a.parse().expect("seconds"));
    let dir = tempfile::tempdir().unwrap();

    // Each node dials every earlier one: a full mesh, as scripts/devnet.sh bootstraps.
    let mut nodes: Vec<Node> = Vec::new();
    let mut addrs = Vec::new();
    for i in 0..n {
        let seed = u64::try_from(i).unwrap() + 1;
        let opts = options(
            &genesis,
            dir.path().join(format!("n{i}")),
            addrs.clone(),
            seed,
        );
        let node = Node::start(opts).await.unwrap();
        addrs.push(listen_addr(&node).await);
        nodes.push(node);
    }

    // When each node first had each block as its tip.
    let (seen_tx, mut seen_rx) =
        tokio::sync::mpsc::unbounded_channel::<(usize, BlockHash, Instant)>();
    for (i, node) in nodes.iter().enumerate() {
        let mut tips = node.chain().watch_tip();
        let tx = seen_tx.clone();
        tokio::spawn(async move {
            while tips.changed().await.is_ok() {
                let hash = tips.borrow_and_update().info.hash;
                if tx.send((i, hash, Instant::now())).is_err() {
                    break;
                }
            }
        });
    }
    drop(seen_tx);

    let start_height = nodes[0].chain().tip().height;
    let started = Instant::now();
    let before: Vec<_> = nodes.iter().map(snapshot).collect();
    let mut seen: HashMap<BlockHash, Vec<Option<Instant>>> = HashMap::new();
    let deadline = tokio::time::sleep(Duration::from_secs(seconds));
    tokio::pin!(deadline);
    loop {
        tokio::select! {
            () = &mut deadline => break,
            Some((i, hash, at)) = seen_rx.recv() => {
                seen.entry(hash).or_insert_with(|| vec![None; n])[i].get_or_insert(at);
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let after: Vec<_> = nodes.iter().map(snapshot).collect();
    let tip = nodes[0].chain().tip();

    // Propagation: first acceptance (the miner) to the last node, for blocks all nodes had.
    let mut spread: Vec<f64> = seen
        .values()
        .filter_map(|times| {
            let times: Option<Vec<Instant>> = times.iter().copied().collect();
            let times = times?;
            let first = times.iter().min()?;
            let last = times.iter().max()?;
            Some(last.duration_since(*first).as_secs_f64())
        })
        .collect();
    spread.sort_by(f64::total_cmp);

    // Updates per block and the share based on an older block than the parent.
    let (mut updates, mut stale, mut blocks) = (0usize, 0usize, 0usize);
    let mut steps = Vec::new();
    for h in start_height.saturating_add(1)..=tip.height {
        let block = nodes[0].chain().block_at(h).await.unwrap().unwrap();
        let parent = block.header().parent;
        let chain = nodes[0].chain();
        if let (Some(a), Some(b)) = (
            chain.state_at(parent).await.unwrap(),
            chain.state_at(block.header().hash()).await.unwrap(),
        ) {
            let d: Vec<f32> = b
                .params()
                .iter()
                .zip(a.params())
                .map(|(x, y)| x - y)
                .collect();
            steps.push(swarm_chain::validate::l2_norm(&d));
        }
        blocks += 1;
        updates += block.msgs().len();
        stale += block.msgs().iter().filter(|m| m.base() != parent).count();
    }

    println!(
        "{n} nodes, {wall:.1} s: {blocks} blocks ({:.2} s/block), {:.2} updates/block, {:.0} % based on an older block than the parent",
        wall / blocks.max(1) as f64,
        updates as f64 / blocks.max(1) as f64,
        100.0 * stale as f64 / updates.max(1) as f64,
    );
    steps.sort_by(f64::total_cmp);
    println!(
        "block step L2 norm, {} blocks: p50 {:.3}, p90 {:.3}, p99 {:.3}, max {:.3}",
        steps.len(),
        percentile(&steps, 50),
        percentile(&steps, 90),
        percentile(&steps, 99),
        steps.last().copied().unwrap_or(f64::NAN),
    );
    println!(
        "node  rounds  round_s  train_s  publish_s  wait_s  mine_s  validate_s  sent_KB/round  recv_KB/round"
    );
    let mut sum = [0.0f64; 8];
    for (i, (a, b)) in before.iter().zip(&after).enumerate() {
        let rounds = (b.rounds - a.rounds).max(1) as f64;
        let row = [
            wall / rounds,
            (b.train - a.train) / rounds,
            (b.publish - a.publish) / rounds,
            (b.wait - a.wait) / rounds,
            (b.mine - a.mine) / rounds,
            (b.validate - a.validate) / rounds,
            (b.sent - a.sent) as f64 / rounds / 1e3,
            (b.received - a.received) as f64 / rounds / 1e3,
        ];
        println!(
            "{i:>4}  {:>6}  {:>7.3}  {:>7.3}  {:>9.4}  {:>6.3}  {:>6.3}  {:>10.4}  {:>13.0}  {:>13.0}",
            b.rounds - a.rounds,
            row[0],
            row[1],
            row[2],
            row[3],
            row[4],
            row[5],
            row[6],
            row[7]
        );
        for (s, v) in sum.iter_mut().zip(row) {
            *s += v / n as f64;
        }
    }
    println!(
        "mean        {:>7.3}  {:>7.3}  {:>9.4}  {:>6.3}  {:>6.3}  {:>10.4}  {:>13.0}  {:>13.0}",
        sum[0], sum[1], sum[2], sum[3], sum[4], sum[5], sum[6], sum[7]
    );
    let p50 = percentile(&spread, 50);
    println!(
        "block propagation (miner accepted -> last node accepted), {} blocks: p50 {:.1} ms, p90 {:.1} ms, max {:.1} ms",
        spread.len(),
        p50 * 1e3,
        percentile(&spread, 90) * 1e3,
        spread.last().copied().unwrap_or(f64::NAN) * 1e3,
    );
    let [round, train, publish, wait, mine, validate, ..] = sum;
    println!(
        "chain share of a round (the worker's time not training): (publish {publish:.4} + wait {wait:.4}) / round {round:.3} = {:.1} %; training {:.1} %",
        100.0 * (publish + wait) / round,
        100.0 * train / round,
    );
    println!(
        "CPU beside the worker, per round: hashing {mine:.3} s + validation {validate:.4} s = {:.0} % of the node's busy time (hashing is the proof of work; mining and validation run on their own threads)",
        100.0 * (mine + validate) / (train + publish + mine + validate),
    );
    for node in nodes {
        node.shutdown().await;
    }
}

struct Snapshot {
    rounds: u64,
    train: f64,
    publish: f64,
    wait: f64,
    mine: f64,
    validate: f64,
    sent: u64,
    received: u64,
}

fn snapshot(node: &Node) -> Snapshot {
    let m = node.metrics();
    let (out, inb) = m.wire_bytes();
    Snapshot {
        rounds: m.rounds.get(),
        train: m.train_seconds.get(),
        publish: m.publish_seconds.get(),
        wait: m.wait_seconds.get(),
        mine: m.mine_seconds.get(),
        validate: m.validate_seconds.get(),
        sent: out,
        received: inb,
    }
}
