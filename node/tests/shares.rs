#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
//! Weight by work among real nodes (genesis `limits.shares`): honest nodes find shares on
//! their hash threads and every update they send carries some; a Sybil peer that signs
//! a dozen updates per tip, each with one share of its own work, fills most of the block
//! slots the honest updates leave, yet gets no more than its share of the work put on the
//! wire as its share of the blocks' weight, not its slots; an update with no share is invalid (it costs its relayer
//! score) and never enters a block.

mod support;

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use ed25519_dalek::SigningKey;
use support::raw::RawPeer;
use swarm_chain::share::ShareRule;
use swarm_chain::testkit::mine_shares;
use swarm_chain::update::{UpdateParts, UpdateStats};
use swarm_chain::{Encode, Genesis, SealedHeader, UpdateMsg};
use swarm_node::network::TopicKind;

/// Heights the chain must grow by under the attack.
const BLOCKS: u64 = 16;
/// Sybil updates per tip.
const SYBILS: u64 = 12;

/// `SYBILS` updates on `base`, each under a fresh pseudonym with one share mined by this
/// test (its work), plus one with none.
fn sybil_updates(g: &Genesis, base: &SealedHeader, round: u64) -> (Vec<UpdateMsg>, UpdateMsg) {
    let dim = g.config().model.param_count as usize;
    let sign = |i: u64, with_share: bool| {
        let mut secret = [0u8; 32];
        secret[..8].copy_from_slice(&(round * 1000 + i).to_le_bytes());
        secret[8] = 0x5b;
        let key = SigningKey::from_bytes(&secret);
        let shares = if with_share {
            mine_shares(
                g,
                base,
                key.verifying_key().to_bytes(),
                1,
                round << 32 | i << 24,
            )
        } else {
            Vec::new()
        };
        let parts = UpdateParts {
            chain_id: g.chain_id(),
            base: base.hash(),
            pseudonym: [0; 32],
            update: vec![1e-4; dim],
            samples: 64,
            stats: UpdateStats::default(),
            shares,
        };
        UpdateMsg::sign(parts, &key)
    };
    let weighted = (0..SYBILS).map(|i| sign(i, true)).collect();
    (weighted, sign(999, false))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sybil_pseudonyms_buy_slots_but_not_weight() {
    support::init_logs();
    let _serial = support::serial().await;
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x1e10_0000);
    // Far below the cap (~20 shares a node a block here): capped updates would waste
    // honest work, and the weight would then follow the work less closely.
    spec.shares = Some(ShareRule {
        ratio_log2: 5,
        max_per_update: 256,
        step_weight: None,
    });
    let genesis = support::write_genesis(dir.path(), &spec);
    let (nodes, addrs) = support::setup(&genesis, dir.path(), 2).await;
    let g = Arc::clone(nodes[0].chain().genesis());
    let attacker = RawPeer::attach(&nodes[0], &addrs[0]).await;

    let start = nodes[0].chain().tip().height;
    let mut sybil_keys = HashSet::new();
    let mut unweighted = Vec::new();
    let mut published_sybil_shares = 0u64;
    let mut tips = nodes[0].chain().watch_tip();
    tokio::time::timeout(Duration::from_secs(180), async {
        let mut round = 0;
        loop {
            let tip = tips.borrow_and_update().clone();
            if tip.info.height >= start + BLOCKS {
                break;
            }
            round += 1;
            let (weighted, none) = sybil_updates(&g, &tip.header, round);
            for m in weighted {
                sybil_keys.insert(*m.pseudonym());
                published_sybil_shares += m.shares().len() as u64;
                attacker.publish(TopicKind::Updates, m.encode()).await;
            }
            if round == 1 {
                // Invalid: once (four of them get a peer banned, as they should).
                unweighted.push(*none.pseudonym());
                attacker.publish(TopicKind::Updates, none.encode()).await;
            }
            tips.changed().await.unwrap();
        }
    })
    .await
    .expect("the chain grows under the attack");

    // Every block from the attack's start: who holds the slots, who holds the weight.
    let (mut slots, mut sybil_slots) = (0u64, 0u64);
    let (mut weight, mut sybil_weight) = (0u64, 0u64);
    let end = nodes[0].chain().tip().height;
    for h in start + 1..=end {
        let block = nodes[0].chain().block_at(h).await.unwrap().unwrap();
        for m in block.msgs() {
            let w = swarm_chain::share::weight(&g, m, h);
            assert!(w >= 1, "an update of no weight in block {h}");
            assert!(
                !unweighted.contains(m.pseudonym()),
                "a share-less update was mined"
            );
            slots += 1;
            weight += w;
            if sybil_keys.contains(m.pseudonym()) {
                sybil_slots += 1;
                sybil_weight += w;
            }
        }
    }
    let honest_weight = weight - sybil_weight;
    // The honest work: every share the two hash threads found while the attack ran (and
    // a little before: the counters start with the nodes).
    let honest_found: u64 = nodes.iter().map(|n| n.metrics().shares_found.get()).sum();
    eprintln!(
        "blocks {}..={end}: {slots} updates ({sybil_slots} Sybil), weight {weight} \
         ({sybil_weight} Sybil); shares published by the Sybil {published_sybil_shares}, \
         found by the honest nodes {honest_found}",
        start + 1
    );
    assert!(honest_weight > 0, "honest updates carry shares");
    // The Sybil's share of the work done: its shares against every honest share found.
    // Its share of the blocks' weight must stay near that (a template that took updates by
    // count would give it its slot share, ~0.8). The Sybil publishes the moment a tip
    // arrives, so its one-share updates fill a block's slots before the honest updates
    // (sent a round later) arrive; the miner restarts its search when the pool could fill
    // a heavier block, so the honest ones still enter it. Measured over 25 runs on one
    // 2-core machine: weight minus work -0.095 to +0.003 (median -0.047; weight 0.11-0.20,
    // work 0.14-0.25), 54-84 % of the shares the honest nodes found reached a block. Before
    // that restart (a full template was never rebuilt) the honest updates went a block
    // late, where their shares on the base's parent no longer count: 32-58 % reached a
    // block (18 runs) and the excess was up to +0.16 (31 runs). The bound +0.05 holds the spread and
    // fails a rule that weighs by count (~0.8) or by the square root of shares (~0.65).
    let work_share = published_sybil_shares as f64 / (published_sybil_shares + honest_found) as f64;
    let weight_share = sybil_weight as f64 / weight as f64;
    let slot_share = sybil_slots as f64 / slots as f64;
    eprintln!("Sybil: slots {slot_share:.2}, weight {weight_share:.2}, work {work_share:.2}");
    assert!(
        weight_share <= work_share + 0.05,
        "weight {weight_share:.3} above the work share {work_share:.3}"
    );
    // What an unweighted rule would have given it: the slots.
    assert!(
        slot_share > weight_share + 0.2,
        "slots {slot_share:.3} vs weight {weight_share:.3}"
    );
}
