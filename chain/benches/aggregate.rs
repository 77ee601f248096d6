//! Aggregate + apply for one block of 8 updates x 71 000 f32 (the default model's size), for
//! every aggregation rule, with SGD and with Adam, and the share-weighted rules (weights
//! 1..=8, so the weighted code paths run): the state-transition part of block validation
//! (`cargo bench -p swarm-chain --bench aggregate -- --quick`).

#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use swarm_chain::aggregate::{AggregationRule, UpdateView, aggregate};
use swarm_chain::state::{ModelState, ServerOptimizer, apply};

const DIM: usize = 71_000;
const UPDATES: usize = 8;

fn bench(c: &mut Criterion) {
    let updates: Vec<Vec<f32>> = (0..UPDATES)
        .map(|i| {
            (0..DIM)
                .map(|j| (((i * 7919 + j * 104_729) % 2001) as f32 - 1000.0) / 3e5)
                .collect()
        })
        .collect();
    let views: Vec<UpdateView<'_>> = updates
        .iter()
        .enumerate()
        .map(|(i, v)| UpdateView {
            values: v,
            samples: 1000 + i as u64,
            weight: 1,
        })
        .collect();
    let weighted: Vec<UpdateView<'_>> = views
        .iter()
        .zip(1u64..)
        .map(|(v, weight)| UpdateView { weight, ..*v })
        .collect();
    let params: Vec<f32> = (0..DIM).map(|j| ((j % 97) as f32 - 48.0) / 100.0).collect();
    let rules = [
        ("mean", AggregationRule::Mean),
        ("weighted_mean", AggregationRule::WeightedMean),
        ("median", AggregationRule::Median),
        ("trimmed_mean_k1", AggregationRule::TrimmedMean { k: 1 }),
        ("krum_f1", AggregationRule::Krum { f: 1 }),
    ];
    let opts = [
        ("sgd", ServerOptimizer::Sgd { lr: 1.0 }),
        (
            "adam",
            ServerOptimizer::Adam {
                lr: 1e-3,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
            },
        ),
    ];
    let mut group = c.benchmark_group("aggregate_apply_8x71000");
    for (oname, opt) in opts {
        let state = ModelState::genesis(params.clone(), &opt).unwrap();
        for (rname, rule) in rules {
            group.bench_function(format!("{rname}/{oname}"), |b| {
                b.iter(|| {
                    let g = aggregate(rule, black_box(&views)).unwrap();
                    apply(black_box(&state), &g, &opt).unwrap()
                });
            });
        }
        for (rname, rule) in [
            ("shares_sqrt_scaled_mean", AggregationRule::SqrtScaledMean),
            ("shares_median", AggregationRule::Median),
        ] {
            group.bench_function(format!("{rname}/{oname}"), |b| {
                b.iter(|| {
                    let g = aggregate(rule, black_box(&weighted)).unwrap();
                    apply(black_box(&state), &g, &opt).unwrap()
                });
            });
        }
        group.bench_function(format!("model_root/{oname}"), |b| {
            b.iter(|| black_box(&state).model_root());
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
