//! Full validation of a block carrying 8 updates of the default model size (71 000 f32
//! each), and its parts: signature checks, hashing (payloads, msgs_root, model_root),
//! norms, aggregate + apply. The `shares_*` variant weighs updates by proof-of-work shares
//! (64 per update, genesis `limits.shares` as on the devnet), so the cost of rule 6d shows
//! against the unweighted block. Run: `cargo bench -p swarm-chain --bench validate`.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ed25519_dalek::SigningKey;
use swarm_chain::aggregate::AggregationRule;
use swarm_chain::encode::{Decode, Encode};
use swarm_chain::share::{ShareRule, check_shares};
use swarm_chain::state::{ModelState, ServerOptimizer};
use swarm_chain::testkit::{MemView, mine_shares, seal_with_pow};
use swarm_chain::update::{msg_encoded_len, payload_hash};
use swarm_chain::validate::{ChainView, check_block, l2_norm};
use swarm_chain::{
    Block, Genesis, GenesisConfig, HEADER_LEN, Unchecked, UpdateMsg, UpdateParts, UpdateStats,
    apply_updates, build_template,
};

const DIM: usize = 71_000;
const N: u64 = 8;
const GENESIS_MS: u64 = 1_700_000_000_000;
/// The devnet's share rule: the most shares an update may carry is what is measured.
const SHARES: ShareRule = ShareRule {
    ratio_log2: 6,
    max_per_update: 64,
    step_weight: None,
};

/// With `shares`, blocks take about 4096 hashes (`0x1f0fffff` is 2^244) so shares, 64
/// times easier, are real ones (about 1 in 64 hashes) and still quick to mine at setup;
/// without, the easiest target.
fn genesis(opt: ServerOptimizer, rule: AggregationRule, shares: Option<ShareRule>) -> Genesis {
    let params: Vec<f32> = (0..DIM)
        .map(|j| ((j * 37 % 101) as f32 - 50.0) / 512.0)
        .collect();
    let root = ModelState::genesis(params.clone(), &opt)
        .unwrap()
        .model_root();
    let per_msg = shares.map_or(0, |r| r.max_per_update as usize);
    let msg = msg_encoded_len(&swarm_chain::codec::UpdateCodec::F32, DIM, per_msg);
    let target = if shares.is_some() {
        "0x1f0fffff"
    } else {
        "0x207fffff"
    };
    let mut limits = serde_json::json!({
        "min_updates": 1, "max_updates": 16, "max_msg_bytes": msg,
        "max_block_bytes": HEADER_LEN + 4 + 16 * msg, "max_update_norm": 1000.0,
        "staleness_blocks": 2
    });
    if let Some(r) = shares {
        limits["shares"] = serde_json::json!(r);
    }
    let json = serde_json::json!({
        "chain_name": "bench",
        "timestamp_ms": GENESIS_MS,
        "difficulty": {
            "initial_target": target, "max_future_drift_ms": 60_000,
            "asert": { "target_block_ms": 10_000, "half_life_ms": 1_000_000,
                       "pow_limit": target }
        },
        "limits": limits,
        "model": {
            "obs_dim": 10, "action": { "discrete": [3, 3, 3] }, "hidden": [128, 128, 128],
            "activation": "tanh", "init_seed": 1, "param_count": DIM, "actor_params": 35_000,
            "model_root": root
        },
        "aggregation": rule,
        "server_optimizer": opt,
        "arm": {}, "ppo": {}, "bootstrap_peers": []
    });
    Genesis::new(GenesisConfig::from_json(&json.to_string()).unwrap(), params).unwrap()
}

/// The block's updates, each with `max_per_update` shares on genesis when `g` has a share
/// rule.
fn msgs(g: &Genesis) -> Vec<UpdateMsg> {
    (0..N)
        .map(|i| {
            let update = (0..DIM as u64)
                .map(|j| (((j * 13 + i * 7) % 17) as f32 - 8.0) / 1024.0)
                .collect();
            let mut seed = [7u8; 32];
            seed[..8].copy_from_slice(&i.to_le_bytes());
            let key = SigningKey::from_bytes(&seed);
            let shares = g.limits().shares.map_or_else(Vec::new, |r| {
                let k = r.max_per_update as usize;
                mine_shares(g, g.header(), key.verifying_key().to_bytes(), k, 0)
            });
            let parts = UpdateParts {
                chain_id: g.chain_id(),
                base: g.header().hash(),
                pseudonym: [0; 32],
                update,
                samples: 2048,
                stats: UpdateStats {
                    episodes: 4,
                    mean_return: -3.0,
                    success_rate: 0.5,
                },
                shares,
            };
            UpdateMsg::sign(parts, &key)
        })
        .collect()
}

fn block(g: &Genesis, view: &MemView) -> Block<Unchecked> {
    let t = build_template(g, view, g.header(), g.state(), msgs(g), GENESIS_MS + 10_000).unwrap();
    Block::new(seal_with_pow(t.header), t.msgs)
}

fn bench(c: &mut Criterion) {
    let sgd = ServerOptimizer::Sgd { lr: 1.0 };
    for (name, opt, rule, shares) in [
        ("sgd", sgd, AggregationRule::Mean, None),
        (
            "adam",
            ServerOptimizer::Adam {
                lr: 0.01,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
            },
            AggregationRule::Mean,
            None,
        ),
        (
            "shares_sqrt_scaled_mean",
            sgd,
            AggregationRule::SqrtScaledMean,
            Some(SHARES),
        ),
    ] {
        let g = genesis(opt, rule, shares);
        let view = MemView::new(&g);
        let b = block(&g, &view);
        assert_eq!(b.msgs().len() as u64, N, "the template kept every update");
        let bytes = b.encode();
        let lim = g.decode_limits();
        let now = GENESIS_MS + 1_000_000;
        check_block(&g, &view, &b, now).expect("bench block is valid");

        let mut grp = c.benchmark_group(format!("validate_8x71k_{name}"));
        grp.sample_size(20);
        grp.bench_function("check_block (decoded msgs)", |x| {
            x.iter(|| check_block(&g, &view, black_box(&b), now).unwrap());
        });
        grp.bench_function("decode + check_block (from bytes)", |x| {
            x.iter(|| {
                let d = Block::<Unchecked>::decode(black_box(&bytes), &lim).unwrap();
                check_block(&g, &view, &d, now).unwrap()
            });
        });
        if name == "sgd" {
            grp.bench_function("part: 8 signature checks", |x| {
                x.iter(|| b.msgs().iter().for_each(|m| m.verify_signature().unwrap()));
            });
            grp.bench_function("part: 8 payload hashes (decode time)", |x| {
                x.iter(|| {
                    b.msgs()
                        .iter()
                        .map(|m| payload_hash(black_box(m.update())))
                        .collect::<Vec<_>>()
                });
            });
            grp.bench_function("part: decode only", |x| {
                x.iter(|| Block::<Unchecked>::decode(black_box(&bytes), &lim).unwrap());
            });
            grp.bench_function("part: 8 norms + finite checks", |x| {
                x.iter(|| {
                    b.msgs()
                        .iter()
                        .map(|m| l2_norm(black_box(m.update())))
                        .sum::<f64>()
                });
            });
            grp.bench_function("part: model_root (hash the state)", |x| {
                x.iter(|| black_box(g.state()).model_root());
            });
            grp.bench_function("part: parent state clone (ChainView::state)", |x| {
                x.iter(|| view.state(&g.header().hash()).unwrap());
            });
        }
        if let Some(m) = b.msgs().first().filter(|_| shares.is_some()) {
            let k = m.shares().len();
            // Share hashes are cached at sealing, so rule 6d proper compares them; hashing
            // the headers is decode's part.
            grp.bench_function(format!("part: share checks, 1 update x {k} shares"), |x| {
                x.iter(|| {
                    check_shares(&g, g.header(), |h| view.header(h), black_box(m), 0, 1).unwrap();
                });
            });
            grp.bench_function(format!("part: {k} share hashes (decode time)"), |x| {
                x.iter(|| {
                    m.shares()
                        .iter()
                        .map(|s| black_box(s.header()).hash())
                        .collect::<Vec<_>>()
                });
            });
        }
        grp.bench_function("part: aggregate + apply", |x| {
            x.iter(|| apply_updates(&g, 1, g.state(), black_box(b.msgs()), |_| Some(0)).unwrap());
        });
        grp.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
