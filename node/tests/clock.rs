//! Clock skew: a node whose clock runs two minutes ahead (genesis allows 10 s of
//! drift) joins two honest nodes and trains and mines like them. Its blocks carry timestamps the honest nodes reject as
//! too far in the future: a transient verdict (nothing is marked invalid, the same block
//! offered again gets the same answer, not "known invalid"), and the honest pair keeps one
//! chain that the skewed node follows whenever it is heavier, so the network does not
//! split. Once its clock is corrected (a restart on its data dir), all three converge.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::collections::HashSet;
use std::time::Duration;

use swarm_chain::{BlockHash, ChainError};
use swarm_node::chain_service::{BlockOrigin, now_ms};
use swarm_node::node::{Node, NodeTuning};

const BUDGET: Duration = Duration::from_secs(180);
const SKEW_MS: i64 = 120_000;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_miner_with_a_fast_clock_is_ignored_not_banned_and_the_network_stays_one() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let spec = support::test_spec(0x1e10_0000);
    let drift = spec.max_future_drift_ms;
    assert!(u64::try_from(SKEW_MS).unwrap() > 2 * drift);
    let genesis = support::write_genesis(dir.path(), &spec);
    let (mut honest, addrs) = support::setup(&genesis, dir.path(), 2).await;
    let (b, a) = (honest.pop().unwrap(), honest.pop().unwrap());
    let (a_addr, b_addr) = (addrs[0].clone(), addrs[1].clone());
    support::converge(&[&a, &b], 2, Duration::from_secs(60)).await;

    let s_opts = support::options(&genesis, &dir.path().join("s"), vec![a_addr, b_addr], 3);
    let s = Node::start_with(
        s_opts.clone(),
        NodeTuning {
            clock_offset_ms: SKEW_MS,
            ..NodeTuning::default()
        },
    )
    .await
    .unwrap();

    // Collect blocks the skewed node made: its tip whenever that carries a future time.
    let mut skewed: HashSet<BlockHash> = HashSet::new();
    let mut tips = s.chain().watch_tip();
    tokio::time::timeout(Duration::from_secs(90), async {
        while skewed.len() < 3 {
            tips.changed().await.unwrap();
            let t = tips.borrow_and_update().clone();
            if t.header.timestamp_ms > now_ms() + drift {
                skewed.insert(t.info.hash);
            }
        }
    })
    .await
    .expect("the skewed node mined no 3 blocks within 90 s");

    // The honest nodes never took them, marked nothing invalid, and give the same
    // transient answer when offered one again.
    let mut offered = 0;
    for h in &skewed {
        for n in [&a, &b] {
            assert!(
                !n.chain().contains(*h).await.unwrap(),
                "took future block {h}"
            );
            assert_eq!(n.chain().invalid_reason(*h).await.unwrap(), None);
        }
        // One on an honest parent gets the time rule's answer (one on another skewed
        // block is an orphan there).
        let block = s.chain().block(*h).await.unwrap().unwrap();
        if !a.chain().contains(block.header().parent).await.unwrap() {
            continue;
        }
        offered += 1;
        let again = a
            .chain()
            .submit_block(block.into_unchecked(), BlockOrigin::Sync)
            .await
            .unwrap();
        assert!(
            matches!(again, Err(ChainError::TimestampTooFarAhead { .. })),
            "{again:?}"
        );
    }
    assert!(offered >= 1, "no skewed block on an honest parent");
    let transient =
        a.metrics().blocks_rejected.transient.get() + b.metrics().blocks_rejected.transient.get();
    assert!(transient >= 3, "{transient} transient rejections");
    let invalid =
        a.metrics().blocks_rejected.invalid.get() + b.metrics().blocks_rejected.invalid.get();
    assert_eq!(invalid, 0, "a future block counted as invalid");

    // No split: the honest pair agrees and moves on, and the skewed node follows it
    // (the honest chain outgrows its private blocks).
    let h = a.chain().tip().height;
    support::converge(&[&a, &b], h + 3, Duration::from_secs(60)).await;
    support::eventually(
        Duration::from_secs(60),
        "the skewed node follows the honest chain",
        || async { s.chain().tip() == a.chain().tip() },
    )
    .await;
    let still_connected = a
        .net()
        .unwrap()
        .peers()
        .await
        .unwrap()
        .iter()
        .any(|p| p.peer == s.net().unwrap().local_peer_id());
    assert!(
        still_connected,
        "the skewed node was disconnected: its blocks are not offences"
    );
    eprintln!(
        "skewed node (+{} s) mined {} future blocks, all ignored (transient, {transient} \
         rejections), none marked invalid; honest chain at {}",
        SKEW_MS / 1000,
        skewed.len(),
        a.chain().tip().height
    );

    // Corrected clock (restarted the moment it is on the honest tip, so its store's best
    // block is an honest one): everyone converges.
    s.shutdown().await;
    let s = Node::start(s_opts).await.unwrap();
    let h = a.chain().tip().height;
    let tip = support::converge(&[&a, &b, &s], h + 3, Duration::from_secs(60)).await;
    eprintln!(
        "after the correction all three agree at height {}",
        tip.height
    );

    s.shutdown().await;
    b.shutdown().await;
    a.shutdown().await;
}
