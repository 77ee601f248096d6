//! Partition and heal: four in-process nodes on 127.0.0.1 split 2 + 2 (each side
//! blocks the other's peer ids, so connections drop and are refused both ways), both sides
//! mine their own branch, then the blocks are lifted and the sides redial. Asserted: one
//! branch wins by work (exactly one side's tip at the heal is on the final chain, whose
//! work is at least either side's), every node converges on the same tip and model_root,
//! and the losing side's updates are not applied twice: no MsgId or pseudonym appears
//! twice on the final chain, and each update of the orphaned blocks either re-entered a
//! block once (with a base on the winning chain) or was dropped as stale.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use libp2p::{Multiaddr, PeerId};
use swarm_chain::{BlockHash, MsgId};
use swarm_node::node::Node;

const BUDGET: Duration = Duration::from_secs(200);

fn id(n: &Node) -> PeerId {
    n.net().unwrap().local_peer_id()
}

async fn peers_of(n: &Node) -> HashSet<PeerId> {
    n.net()
        .unwrap()
        .peers()
        .await
        .unwrap()
        .into_iter()
        .map(|p| p.peer)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn partitioned_halves_reconverge_by_work_without_double_applying_updates() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let mut nodes: Vec<Node> = Vec::new();
    let mut addrs: Vec<Multiaddr> = Vec::new();
    for i in 0..4u64 {
        let opts = support::options(
            &genesis,
            &dir.path().join(format!("n{i}")),
            addrs.clone(),
            i + 1,
        );
        let n = Node::start(opts).await.unwrap();
        addrs.push(support::listen_addr(&n).await);
        nodes.push(n);
    }
    let all: Vec<&Node> = nodes.iter().collect();
    support::converge(&all, 3, Duration::from_secs(90)).await;
    let (left, right) = (&all[..2], &all[2..]);

    // Split: every node blocks the other side.
    for l in left {
        for r in right {
            assert!(l.net().unwrap().block(id(r)).await.unwrap());
            assert!(r.net().unwrap().block(id(l)).await.unwrap());
        }
    }
    support::eventually(
        Duration::from_secs(20),
        "the partition takes effect",
        || async {
            for (side, other) in [(left, right), (right, left)] {
                for n in side {
                    let peers = peers_of(n).await;
                    if other.iter().any(|o| peers.contains(&id(o))) {
                        return false;
                    }
                }
            }
            true
        },
    )
    .await;
    let split_at = Instant::now();
    let split_height = all[0].chain().tip().height.max(all[2].chain().tip().height);

    // Both sides mine their own branch.
    support::eventually(
        Duration::from_secs(90),
        "both sides mine 8 blocks",
        || async {
            let (l, r) = (left[0].chain().tip(), right[0].chain().tip());
            l.height >= split_height + 8 && r.height >= split_height + 8 && l.hash != r.hash
        },
    )
    .await;
    let side_tips = [left[0].chain().tip(), right[0].chain().tip()];
    let chains = [
        support::best_blocks(left[0].chain()).await,
        support::best_blocks(right[0].chain()).await,
    ];
    // The real fork point: blocks mined between the last agreement and the split are shared.
    let shared = chains[0]
        .iter()
        .zip(&chains[1])
        .take_while(|(l, r)| l.hash() == r.hash())
        .count();
    let fork_height = shared as u64;
    let branches: Vec<Vec<_>> = chains.iter().map(|c| c[shared..].to_vec()).collect();
    // Neither side stored the other's branch.
    assert!(!left[0].chain().contains(side_tips[1].hash).await.unwrap());
    assert!(!right[0].chain().contains(side_tips[0].hash).await.unwrap());
    eprintln!(
        "partitioned for {:.1} s, fork at height {fork_height}: left tip {} at {}, right tip {} at {}",
        split_at.elapsed().as_secs_f64(),
        side_tips[0].hash,
        side_tips[0].height,
        side_tips[1].hash,
        side_tips[1].height
    );

    // Heal: lift the blocks both ways and redial across.
    let healed_at = Instant::now();
    for l in left {
        for r in right {
            l.net().unwrap().unblock(id(r)).await.unwrap();
            r.net().unwrap().unblock(id(l)).await.unwrap();
        }
    }
    for l in left {
        for (i, _) in right.iter().enumerate() {
            l.net().unwrap().dial(addrs[2 + i].clone()).await.unwrap();
        }
    }
    let min = side_tips[0].height.max(side_tips[1].height);
    let tip = support::converge(&all, min, Duration::from_secs(90)).await;
    eprintln!(
        "healed: all four agree on {} at height {} after {:.1} s",
        tip.hash,
        tip.height,
        healed_at.elapsed().as_secs_f64()
    );

    // One branch won by work. Judged by each branch's first block, not by the tip one
    // node had when the split ended: the two nodes of a side may race at their tip (a
    // competing block at the same height), and the final chain may then extend the
    // other node's block of that side.
    let on_final = |header: swarm_chain::SealedHeader| {
        let chain = all[0].chain().clone();
        async move { chain.header_at(header.height).await.unwrap() == Some(header) }
    };
    let won: Vec<bool> = vec![
        on_final(*branches[0][0].header()).await,
        on_final(*branches[1][0].header()).await,
    ];
    assert_eq!(
        won.iter().filter(|w| **w).count(),
        1,
        "exactly one side's branch must be on the final chain: {won:?}"
    );
    let final_tip = all[0].chain().tip();
    assert!(final_tip.work >= side_tips[0].work && final_tip.work >= side_tips[1].work);
    let reorgs: u64 = all.iter().map(|n| n.metrics().reorgs.get()).sum();
    assert!(reorgs >= 1, "the losing side never reorganised");

    // Nothing applied twice; the loser's updates re-entered once or were dropped.
    let blocks = support::best_blocks(all[0].chain()).await;
    let total = support::assert_unique_msgs(&blocks);
    let mut final_hashes: HashSet<BlockHash> = blocks.iter().map(|b| b.hash()).collect();
    final_hashes.insert(all[0].chain().genesis().header().hash());
    let mut where_: HashMap<MsgId, (u64, BlockHash)> = HashMap::new();
    for b in &blocks {
        for m in b.msgs() {
            where_.insert(m.id(), (b.header().height, m.base()));
        }
    }
    let loser = if won[0] { &branches[1] } else { &branches[0] };
    let (mut reentered, mut dropped) = (0, 0);
    for b in loser {
        assert!(
            !final_hashes.contains(&b.hash()),
            "a losing block is on the final chain"
        );
        for m in b.msgs() {
            match where_.get(&m.id()) {
                Some((h, base)) => {
                    assert!(
                        *h > fork_height && final_hashes.contains(base),
                        "update {} re-entered at height {h} on a base off the final chain",
                        m.id()
                    );
                    reentered += 1;
                }
                None => dropped += 1,
            }
        }
    }
    eprintln!(
        "final chain: {} blocks, {total} updates, none twice; the losing branch's {} \
         blocks held {} updates: {reentered} re-entered once, {dropped} dropped as stale; \
         {reorgs} reorgs",
        blocks.len(),
        loser.len(),
        reentered + dropped
    );
    assert!(
        dropped + reentered > 0,
        "the losing branch carried no updates"
    );

    for n in nodes {
        n.shutdown().await;
    }
}
