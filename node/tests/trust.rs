#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
//! Both of an attacker's means at once, against two honest nodes on a chain that weighs
//! updates by shares and scales each block's step bound by its weight (the devnet's
//! rules: `sqrt_scaled_median`, `limits.shares.step_weight`): a third node whose miner
//! (hashing at its own rate beside the honest two) builds every block it tries on one
//! height in two from its own updates only, each aiming the model back at genesis and
//! carrying the shares a quarter of the swarm's hashing finds in the two intervals a block
//! counts; and a Sybil of 16 peer ids that signs fresh pseudonyms on every tip, each
//! update aiming back at genesis with one share of its own work.
//! Asserted: every block on the honest best chain moved the model at most
//! `max_step_norm * min(1, W / step_weight)`, the attacker's blocks among them; the
//! Sybil's share of the honest blocks' weight stays near its share of the work, whatever
//! its slots; both honest nodes keep mining; and the honest workers' mean return still
//! rises.

mod support;

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ed25519_dalek::SigningKey;
use support::raw::RawPeer;
use swarm_chain::share::ShareRule;
use swarm_chain::testkit::mine_shares;
use swarm_chain::update::{UpdateParts, UpdateStats};
use swarm_chain::validate::l2_norm;
use swarm_chain::{Encode, Genesis, SealedHeader, UpdateMsg};
use swarm_node::chain_service::Tip;
use swarm_node::miner::BlockSource;
use swarm_node::network::TopicKind;
use swarm_node::node::{Node, NodeTuning};

/// The genesis step bound: the median honest block step of this small model (0.40-0.50,
/// node/tests/byzantine_miner.rs), so the bound binds as the devnet's 2 does (honest p50
/// 2.8 there).
const STEP: f64 = 0.5;
/// Share rule: 2^5 shares a block interval across the swarm, and a block takes its whole
/// step from that weight on.
const RATIO_LOG2: u32 = 5;
const FULL: u32 = 1 << RATIO_LOG2;
/// Heights the honest chain must reach.
const HEIGHT: u64 = 96;
/// Miner blocks that must make the honest best chain.
const LANDED: usize = 2;
/// Sybil peer ids (half on each honest node: a node takes 16 inbound connections an IP).
const SYBIL_PEERS: usize = 16;
/// Shares on each of the miner's 8 updates: 16 in all, the two intervals of a quarter of
/// the swarm's hashing (2 x 32 / 4).
const MINER_SHARES: usize = 2;
/// The honest chain's mean return must rise this much from the first third of the blocks
/// to the last, and reach [`MIN_LAST_RETURN`] there: an attack that steered the model
/// would hold it near genesis (first thirds 4.1-7.6, the untrained policy's return).
/// Measured with the Dandelion stem, whose hops the Sybil ids swallow until each node's
/// relay record passes them over: at the arm's entropy bonus of 0.06 and a height of 96,
/// last thirds 12.1-17.9 and rises 7.0-11.8 (10 runs, 5 on each kernel path). The
/// sampled return the workers report sits lower at 0.06 than at 0.01 (a wider policy
/// samples more detours), and at the height of 72 used before the last thirds fell to
/// 8.9-18.8 (10 runs; at 0.01, 27 runs: 11.1-19.2).
const MIN_RISE: f64 = 3.0;
/// See [`MIN_RISE`].
const MIN_LAST_RETURN: f64 = 10.0;

/// `w - w0` scaled to just under the per-update norm bound: a pseudo-gradient that steps
/// the model straight back to genesis.
fn reset_vector(g: &Genesis, w: &[f32], w0: &[f32]) -> Vec<f32> {
    let mut v: Vec<f32> = w.iter().zip(w0).map(|(&a, &b)| a - b).collect();
    let c = (g.limits().max_update_norm * 0.999 / l2_norm(&v).max(1e-9)) as f32;
    v.iter_mut().for_each(|x| *x *= c);
    v
}

/// An update of `v` on `base` under the pseudonym of `secret`, with `shares` shares of
/// this test's hashing on `base`.
fn signed(
    g: &Genesis,
    base: &SealedHeader,
    v: Vec<f32>,
    secret: [u8; 32],
    shares: usize,
) -> UpdateMsg {
    let key = SigningKey::from_bytes(&secret);
    let nonce_base = u64::from_le_bytes(secret[..8].try_into().unwrap()) << 16;
    let parts = UpdateParts {
        chain_id: g.chain_id(),
        base: base.hash(),
        pseudonym: [0; 32],
        update: v,
        samples: 64,
        stats: UpdateStats::default(),
        shares: mine_shares(g, base, key.verifying_key().to_bytes(), shares, nonce_base),
    };
    UpdateMsg::sign(parts, &key)
}

fn secret(tag: u8, round: u64, i: u64) -> [u8; 32] {
    let mut s = [0u8; 32];
    s[..8].copy_from_slice(&(round * 1000 + i).to_le_bytes());
    s[8] = tag;
    s
}

/// Blocks on `chain`'s best chain that hold the miner's updates.
async fn miner_blocks(
    chain: &swarm_node::chain_service::ChainHandle,
    keys: &Mutex<HashSet<[u8; 32]>>,
) -> usize {
    let mut n = 0;
    for h in 1..=chain.tip().height {
        let block = chain.block_at(h).await.unwrap().unwrap();
        let keys = keys.lock().unwrap();
        if block.msgs().iter().any(|m| keys.contains(m.pseudonym())) {
            n += 1;
        }
    }
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_minority_miner_and_a_sybil_of_many_peer_ids_cannot_steer_the_model() {
    support::init_logs();
    let _serial = support::serial().await;
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x1e10_0000);
    spec.max_step_norm = Some(STEP);
    spec.aggregation = swarm_chain::aggregate::AggregationRule::SqrtScaledMedian;
    spec.shares = Some(ShareRule {
        ratio_log2: RATIO_LOG2,
        max_per_update: 256,
        step_weight: Some(FULL),
    });
    let genesis = support::write_genesis(dir.path(), &spec);
    let (nodes, addrs) = support::setup(&genesis, dir.path(), 2).await;
    let g = Arc::clone(nodes[0].chain().genesis());
    let w0 = Arc::new(g.state().params().to_vec());

    // The Byzantine miner: a node that trains nothing and mines its own updates.
    let miner_keys = Arc::new(Mutex::new(HashSet::new()));
    let source = {
        let (g, w0, keys) = (Arc::clone(&g), Arc::clone(&w0), Arc::clone(&miner_keys));
        BlockSource(Arc::new(move |tip: &Tip| {
            if tip.info.height % 2 != 1 {
                return None;
            }
            let v = reset_vector(&g, tip.state.params(), &w0);
            let msgs: Vec<UpdateMsg> = (0..u64::from(g.limits().max_updates))
                .map(|i| {
                    let s = secret(0xb7, tip.info.height, i);
                    signed(&g, &tip.header, v.clone(), s, MINER_SHARES)
                })
                .collect();
            let mut keys = keys.lock().unwrap();
            keys.extend(msgs.iter().map(|m| *m.pseudonym()));
            Some(msgs)
        }))
    };
    let mut opts = support::options(&genesis, &dir.path().join("byzantine"), addrs.clone(), 9);
    opts.train = false;
    let tuning = NodeTuning {
        block_source: Some(source),
        ..NodeTuning::default()
    };
    let byzantine = Node::start_with(opts, tuning).await.unwrap();

    let mut sybils = Vec::with_capacity(SYBIL_PEERS);
    for i in 0..SYBIL_PEERS {
        sybils.push(RawPeer::attach(&nodes[i % 2], &addrs[i % 2]).await);
    }
    let start = nodes[0].chain().tip().height;
    let mut sybil_keys = HashSet::new();
    let mut sybil_shares = 0u64;
    let mut tips = nodes[0].chain().watch_tip();
    tokio::time::timeout(Duration::from_secs(300), async {
        let mut round = 0u64;
        loop {
            let tip = tips.borrow_and_update().clone();
            // Until HEIGHT, and on until the miner has won LANDED heights (it wins races
            // at its hash rate's odds, so a run can need a few more blocks).
            if tip.info.height >= start + HEIGHT
                && miner_blocks(nodes[0].chain(), &miner_keys).await >= LANDED
            {
                break;
            }
            round += 1;
            // The Sybil: one update a peer id on every tip, each under a fresh pseudonym
            // with one share.
            let (gs, header) = (Arc::clone(&g), tip.header);
            let v = reset_vector(&g, tip.state.params(), &w0);
            let msgs = tokio::task::spawn_blocking(move || {
                (0..SYBIL_PEERS as u64)
                    .map(|i| signed(&gs, &header, v.clone(), secret(0x5b, round, i), 1))
                    .collect::<Vec<_>>()
            })
            .await
            .unwrap();
            for (m, peer) in msgs.into_iter().zip(&sybils) {
                sybil_keys.insert(*m.pseudonym());
                sybil_shares += m.shares().len() as u64;
                peer.publish(TopicKind::Updates, m.encode()).await;
            }
            tips.changed().await.unwrap();
        }
    })
    .await
    .expect("the honest chain grows beside the attacker");
    let target = nodes[0].chain().tip().height;
    support::eventually(Duration::from_secs(30), "node 1 catches up", || async {
        nodes[1].chain().tip().height >= target
    })
    .await;

    // Node 1's best chain, block by block: the step each block took against the bound its
    // weight allows, and who held the weight.
    let chain = nodes[1].chain();
    let tip = chain.tip();
    let (mut on_chain, mut scaled) = (0, 0);
    let (mut weight, mut sybil_weight, mut slots, mut sybil_slots) = (0u64, 0u64, 0u64, 0u64);
    for h in 1..=tip.height {
        let block = chain.block_at(h).await.unwrap().unwrap();
        let moved = support::block_step(chain, &block).await;
        let w: u64 = block
            .msgs()
            .iter()
            .map(|m| swarm_chain::share::weight(&g, m, h))
            .sum();
        // What `swarm-cli block` and the RPC show as the block's weight.
        assert_eq!(
            swarm_api::view::BlockView::from_block(&block, true).weight,
            Some(w)
        );
        let bound = STEP * (w as f64 / f64::from(FULL)).min(1.0);
        assert!(
            moved <= bound * (1.0 + 1e-5),
            "block {h} of weight {w} moved the model {moved}, bound {bound}"
        );
        if w < u64::from(FULL) {
            scaled += 1;
        }
        if block
            .msgs()
            .iter()
            .any(|m| miner_keys.lock().unwrap().contains(m.pseudonym()))
        {
            on_chain += 1;
            continue;
        }
        if h <= start {
            continue;
        }
        for m in block.msgs() {
            let mw = swarm_chain::share::weight(&g, m, h);
            weight += mw;
            slots += 1;
            if sybil_keys.contains(m.pseudonym()) {
                sybil_weight += mw;
                sybil_slots += 1;
            }
        }
    }
    let honest_found: u64 = nodes.iter().map(|n| n.metrics().shares_found.get()).sum();
    let work_share = sybil_shares as f64 / (sybil_shares + honest_found) as f64;
    let weight_share = sybil_weight as f64 / weight.max(1) as f64;
    let slot_share = sybil_slots as f64 / slots.max(1) as f64;
    let third = tip.height / 3;
    let first = support::mean_return(chain, 1, third).await;
    let last = support::mean_return(chain, tip.height - third + 1, tip.height).await;
    let mined: Vec<u64> = nodes
        .iter()
        .map(|n| n.metrics().blocks_mined.get())
        .collect();
    println!(
        "height {}: miner blocks {on_chain} on chain ({} mined), {scaled} blocks under the \
         full weight; Sybil slots {slot_share:.2}, weight {weight_share:.2}, work \
         {work_share:.2}; honest mean return first third {first:.2}, last third {last:.2}; \
         honest nodes mined {mined:?}",
        tip.height,
        byzantine.metrics().blocks_mined.get()
    );
    assert!(
        on_chain >= LANDED,
        "{on_chain} miner blocks on the honest best chain"
    );
    assert!(
        weight_share <= work_share + 0.10,
        "Sybil weight {weight_share:.3} above its work share {work_share:.3}"
    );
    for (i, n) in mined.iter().enumerate() {
        assert!(*n >= 5, "node {i} stopped mining: {n} blocks");
    }
    assert!(
        last >= first + MIN_RISE && last >= MIN_LAST_RETURN,
        "learning did not survive the attack: mean return {first:.2} -> {last:.2}"
    );
    for s in sybils {
        s.stop();
    }
    byzantine.shutdown().await;
    for n in nodes {
        n.shutdown().await;
    }
}
