#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns
//! A Byzantine miner among real nodes: a peer that mines a block from nothing but its own
//! updates on every third height it sees until five of its blocks are on the chain, each block aiming the model back at genesis
//! as far as the rules allow. Its blocks are valid, so the honest nodes take them: the
//! genesis step bound is what limits them. Asserted: the attacker's blocks are on the
//! honest best chain, each moved the model at most `limits.max_step_norm` although it
//! asked for far more, the honest nodes keep mining beside it, and the model still moves
//! away from genesis (learning is not reset).

mod support;

use std::sync::Arc;
use std::time::Duration;

use ed25519_dalek::SigningKey;
use support::raw::RawPeer;
use swarm_chain::update::{UpdateParts, UpdateStats};
use swarm_chain::validate::l2_norm;
use swarm_chain::{BlockHash, CompactBlock, Encode, Genesis, UpdateMsg};
use swarm_node::chain_service::now_ms;
use swarm_node::network::TopicKind;

/// The genesis step bound of this test: honest blocks of this small model step 0.40-0.50
/// (median) and at most 1.28 in the runs measured.
const STEP: f64 = 1.5;
/// Heights the honest chain must reach: at 48 the learning margin was too thin (rises down
/// to 2.7 and last thirds down to 7.9 in 1 of 21 runs), at 72 it is wide.
const HEIGHT: u64 = 72;
/// Attacker blocks that must make the honest best chain.
const LANDED: usize = 5;
/// The honest chain's mean return must rise this much from the first third of the blocks
/// to the last, and reach [`MIN_LAST_RETURN`] there. Measured (this genesis, 5 attacker
/// blocks of 72): rises 9.4-16.1 and last thirds 15.8-20.9 over 16 runs (8 on the
/// portable kernel, 8 on AVX-512); the least an honest node mined was 12 blocks. At the
/// arm's entropy bonus of 0.06 (its sampled returns sit lower): rises 7.6-15.1 and last
/// thirds 13.8-19.3 over 7 runs (4 portable, 3 AVX-512).
const MIN_RISE: f64 = 5.0;
/// See [`MIN_RISE`].
const MIN_LAST_RETURN: f64 = 12.0;

/// How many of `attacked` are on `chain`'s best chain.
async fn landed(
    chain: &swarm_node::chain_service::ChainHandle,
    attacked: &[(BlockHash, f64)],
) -> usize {
    let mut n = 0;
    for (hash, _) in attacked {
        if let Some(h) = chain.header(*hash).await.unwrap()
            && let Some(b) = chain.block_at(h.height).await.unwrap()
            && b.header().hash() == *hash
        {
            n += 1;
        }
    }
    n
}

/// `max_updates` copies of `w - w0` scaled to the per-update norm bound: under
/// `sqrt_scaled_mean` their aggregate is `sqrt(k)` times that, so without a step bound
/// the block would throw the model back through genesis and far beyond.
fn reset_updates(g: &Genesis, base: BlockHash, w: &[f32], w0: &[f32], seed: u64) -> Vec<UpdateMsg> {
    let k = g.limits().max_updates as usize;
    let mut v: Vec<f32> = w.iter().zip(w0).map(|(&a, &b)| a - b).collect();
    let c = (g.limits().max_update_norm * 0.999 / l2_norm(&v)) as f32;
    v.iter_mut().for_each(|x| *x *= c);
    (0..k as u64)
        .map(|i| {
            let mut secret = [0u8; 32];
            secret[..8].copy_from_slice(&(seed * 100 + i).to_le_bytes());
            secret[8] = 0xb7;
            let parts = UpdateParts {
                chain_id: g.chain_id(),
                base,
                pseudonym: [0; 32],
                update: v.clone(),
                samples: 64,
                stats: UpdateStats::default(),
                shares: Vec::new(),
            };
            UpdateMsg::sign(parts, &SigningKey::from_bytes(&secret))
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_byzantine_miner_is_held_to_the_step_bound_and_honest_nodes_keep_mining() {
    support::init_logs();
    let _serial = support::serial().await;
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x1e10_0000);
    spec.max_step_norm = Some(STEP);
    let genesis = support::write_genesis(dir.path(), &spec);
    let (nodes, addrs) = support::setup(&genesis, dir.path(), 2).await;
    let g = Arc::clone(nodes[0].chain().genesis());
    let w0 = g.state().params().to_vec();
    let attacker = RawPeer::attach(&nodes[0], &addrs[0]).await;

    // The attack: on every third height until LANDED of its blocks are on node 0's best
    // chain (a block that loses a race to an honest one at its height is retried at a
    // later height), then honest blocks only, up to HEIGHT and at least 8 past the last.
    let mut attacked: Vec<(BlockHash, f64)> = Vec::new();
    let mut tips = nodes[0].chain().watch_tip();
    tokio::time::timeout(Duration::from_secs(300), async {
        let mut last_attack = 0;
        loop {
            tips.changed().await.unwrap();
            let tip = tips.borrow_and_update().clone();
            let landed = landed(nodes[0].chain(), &attacked).await;
            if landed >= LANDED {
                if tip.info.height >= HEIGHT.max(last_attack + 8) {
                    break;
                }
                continue;
            }
            if tip.info.height % 3 != 2 {
                continue;
            }
            let msgs = reset_updates(&g, tip.info.hash, tip.state.params(), &w0, tip.info.height);
            let asked = l2_norm(msgs[0].update()) * (msgs.len() as f64).sqrt();
            let template = nodes[0]
                .chain()
                .template(tip.info.hash, msgs.clone(), now_ms())
                .await
                .unwrap()
                .unwrap();
            let ids: Vec<_> = template.msgs.iter().map(UpdateMsg::id).collect();
            let header = tokio::task::spawn_blocking(move || {
                swarm_chain::testkit::seal_with_pow(template.header)
            })
            .await
            .unwrap();
            attacker.serve(msgs);
            let compact = CompactBlock { header, ids };
            assert!(
                attacker.is_connected_to(nodes[0].net().unwrap().local_peer_id()),
                "node 0 dropped the attacker before block {}",
                attacked.len()
            );
            attacker.publish(TopicKind::Blocks, compact.encode()).await;
            attacked.push((header.hash(), asked));
            last_attack = header.height;
        }
    })
    .await
    .expect("the honest chain reaches its height beside the attacker");
    // Node 1 catches up with node 0's tip.
    let target = nodes[0].chain().tip().height;
    support::eventually(Duration::from_secs(30), "node 1 catches up", || async {
        nodes[1].chain().tip().height >= target
    })
    .await;

    // Node 1 only hears the attacker through node 0: what it holds is what honest nodes
    // accepted and relayed.
    let chain = nodes[1].chain();
    let tip = chain.tip();
    let mut on_chain = 0;
    let mut honest_after = 0;
    let mut last_attack = 0;
    let mut honest_steps = Vec::new();
    for h in 1..=tip.height {
        let block = chain.block_at(h).await.unwrap().unwrap();
        let hash = block.header().hash();
        let moved = support::block_step(chain, &block).await;
        assert!(
            moved <= STEP * (1.0 + 1e-5),
            "block {h} moved the model {moved}"
        );
        honest_steps.push(moved);
        if let Some((_, asked)) = attacked.iter().find(|(a, _)| *a == hash) {
            honest_steps.pop();
            on_chain += 1;
            last_attack = h;
            assert!(
                *asked > 100.0,
                "the attack must ask for far more than the bound: {asked}"
            );
        } else if last_attack > 0 {
            honest_after += 1;
        }
    }
    honest_steps.sort_by(f64::total_cmp);
    let end = chain.state_at(tip.hash).await.unwrap().unwrap();
    let away: Vec<f32> = end.params().iter().zip(&w0).map(|(a, b)| a - b).collect();
    let third = tip.height / 3;
    let first = support::mean_return(chain, 1, third).await;
    let last = support::mean_return(chain, tip.height - third + 1, tip.height).await;
    println!(
        "attacker blocks {on_chain}/{} on chain, model {:.3} from genesis at height {}; honest mean return first third {first:.2}, last third {last:.2}; honest block steps p50 {:.3} max {:.3}",
        attacked.len(),
        l2_norm(&away),
        tip.height,
        honest_steps
            .get(honest_steps.len() / 2)
            .copied()
            .unwrap_or(0.0),
        honest_steps.last().copied().unwrap_or(0.0),
    );
    let mined: Vec<u64> = nodes
        .iter()
        .map(|n| n.metrics().blocks_mined.get())
        .collect();
    println!("blocks mined per honest node {mined:?}");
    assert!(
        on_chain >= LANDED,
        "{on_chain} of {} attacker blocks on the honest best chain",
        attacked.len()
    );
    assert!(
        honest_after >= 4,
        "honest blocks after the last attack: {honest_after}"
    );
    for (i, n) in nodes.iter().enumerate() {
        assert!(
            n.metrics().blocks_mined.get() >= 5,
            "node {i} stopped mining"
        );
    }
    assert!(
        l2_norm(&away) > STEP,
        "the model was reset: {}",
        l2_norm(&away)
    );
    assert!(
        last >= first + MIN_RISE && last >= MIN_LAST_RETURN,
        "learning did not survive the attack: mean return {first:.2} -> {last:.2}"
    );
    attacker.stop();
    for n in nodes {
        n.shutdown().await;
    }
}
