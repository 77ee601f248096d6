//! Full validation of a block carrying 8 updates of the default model size (71 000 f32
//! each), and its parts: signature checks, hashing (payloads, msgs_root, model_root),
//! norms, aggregate + apply. Run: `cargo bench -p swarm-chain --bench validate`.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ed25519_dalek::SigningKey;
use swarm_chain::encode::{Decode, Encode};
use swarm_chain::state::{ModelState, ServerOptimizer};
use swarm_chain::testkit::{MemView, seal_with_pow};
use swarm_chain::update::payload_hash;
use swarm_chain::validate::{ChainView, check_block, l2_norm};
use swarm_chain::{
    Block, Genesis, GenesisConfig, Unchecked, UpdateMsg, UpdateParts, UpdateStats, apply_updates,
    build_template,
};

const DIM: usize = 71_000;
const N: u64 = 8;
const GENESIS_MS: u64 = 1_700_000_000_000;

fn genesis(opt: ServerOptimizer) -> Genesis {
    let params: Vec<f32> = (0..DIM)
        .map(|j| ((j * 37 % 101) as f32 - 50.0) / 512.0)
        .collect();
    let root = ModelState::genesis(params.clone(), &opt)
        .unwrap()
        .model_root();
    let msg = 188 + 4 * DIM;
    let json = serde_json::json!({
        "chain_name": "bench",
        "timestamp_ms": GENESIS_MS,
        "difficulty": {
            "initial_target": "0x207fffff", "max_future_drift_ms": 60_000,
            "asert": { "target_block_ms": 10_000, "half_life_ms": 1_000_000,
                       "pow_limit": "0x207fffff" }
        },
        "limits": {
            "min_updates": 1, "max_updates": 16, "max_msg_bytes": msg,
            "max_block_bytes": 172 + 16 * msg, "max_update_norm": 1000.0,
            "staleness_blocks": 2
        },
        "model": {
            "obs_dim": 10, "action": { "discrete": [3, 3, 3] }, "hidden": [128, 128, 128],
            "activation": "tanh", "init_seed": 1, "param_count": DIM, "actor_params": 35_000,
            "model_root": root
        },
        "aggregation": { "rule": "mean" },
        "server_optimizer": opt,
        "arm": {}, "ppo": {}, "bootstrap_peers": []
    });
    Genesis::new(GenesisConfig::from_json(&json.to_string()).unwrap(), params).unwrap()
}

fn msgs(g: &Genesis) -> Vec<UpdateMsg> {
    (0..N)
        .map(|i| {
            let update = (0..DIM as u64)
                .map(|j| (((j * 13 + i * 7) % 17) as f32 - 8.0) / 1024.0)
                .collect();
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
                shares: Vec::new(),
            };
            let mut seed = [7u8; 32];
            seed[..8].copy_from_slice(&i.to_le_bytes());
            UpdateMsg::sign(parts, &SigningKey::from_bytes(&seed))
        })
        .collect()
}

fn block(g: &Genesis, view: &MemView) -> Block<Unchecked> {
    let t = build_template(g, view, g.header(), g.state(), msgs(g), GENESIS_MS + 10_000).unwrap();
    Block::new(seal_with_pow(t.header), t.msgs)
}

fn bench(c: &mut Criterion) {
    for (name, opt) in [
        ("sgd", ServerOptimizer::Sgd { lr: 1.0 }),
        (
            "adam",
            ServerOptimizer::Adam {
                lr: 0.01,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
            },
        ),
    ] {
        let g = genesis(opt);
        let view = MemView::new(&g);
        let b = block(&g, &view);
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
        grp.bench_function("part: aggregate + apply", |x| {
            x.iter(|| apply_updates(&g, g.state(), black_box(b.msgs())).unwrap());
        });
        grp.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
