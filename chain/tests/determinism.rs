//! Determinism test vector: aggregating and applying fixed updates must give the same
//! `model_root` on every machine. The inputs come from a simple integer formula (so
//! nothing large is checked in); the expected roots are in `data/determinism/roots.tsv`.
//! A mismatch here means this machine (or a code change) computes different bits, i.e. it
//! would fork from the network.
//!
//! Regenerate the file only on a deliberate consensus change:
//! `SWARM_WRITE_VECTORS=1 cargo test --release -p swarm-chain --test determinism`.

#![allow(clippy::unwrap_used)]

use swarm_chain::aggregate::{AggregationRule, UpdateView, aggregate};
use swarm_chain::state::{ModelState, ServerOptimizer};

/// Crosses the 4096-float chunk boundary of the state encoder.
const DIM: usize = 5000;
const UPDATES: usize = 5;
const BLOCKS: usize = 3;
const FILE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/determinism/roots.tsv"
);

/// A value in [-1000, 1000] / 3000: the integer part is exact, the division rounds.
fn formula(a: usize, b: usize, seed: usize) -> f32 {
    let r = (a * 7919 + b * 104_729 + seed * 15_485_863) % 2001;
    (r as f32 - 1000.0) / 3000.0
}

fn run(rule: AggregationRule, opt: ServerOptimizer) -> String {
    let params = (0..DIM).map(|j| formula(j, 1, 0)).collect();
    let mut state = ModelState::genesis(params, &opt).unwrap();
    for block in 0..BLOCKS {
        let updates: Vec<Vec<f32>> = (0..UPDATES)
            .map(|i| (0..DIM).map(|j| formula(i + 1, j, block + 1)).collect())
            .collect();
        let views: Vec<UpdateView<'_>> = updates
            .iter()
            .enumerate()
            .map(|(i, v)| UpdateView {
                values: v,
                samples: 100 + 37 * i as u64,
                weight: 1,
            })
            .collect();
        let g = aggregate(rule, &views).unwrap();
        state = state.into_applied(&g, &opt).unwrap();
    }
    state.model_root().to_hex()
}

fn cases() -> Vec<(AggregationRule, ServerOptimizer)> {
    let rules = [
        AggregationRule::Mean,
        AggregationRule::WeightedMean,
        AggregationRule::Median,
        AggregationRule::TrimmedMean { k: 1 },
        AggregationRule::Krum { f: 1 },
        AggregationRule::SqrtScaledMean,
    ];
    let opts = [
        ServerOptimizer::Sgd { lr: 1.0 },
        ServerOptimizer::Sgd { lr: 0.7 },
        ServerOptimizer::Adam {
            lr: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        },
        ServerOptimizer::Momentum { lr: 0.7, beta: 0.9 },
    ];
    rules
        .iter()
        .flat_map(|&r| opts.iter().map(move |&o| (r, o)))
        .collect()
}

#[test]
fn model_roots_match_the_checked_in_vector() {
    let lines: Vec<String> = cases()
        .into_iter()
        .map(|(r, o)| {
            format!(
                "{}\t{}\t{}",
                serde_json::to_string(&r).unwrap(),
                serde_json::to_string(&o).unwrap(),
                run(r, o)
            )
        })
        .collect();
    let got = lines.join("\n") + "\n";
    if std::env::var_os("SWARM_WRITE_VECTORS").is_some() {
        std::fs::write(FILE, &got).unwrap();
    }
    let expected = std::fs::read_to_string(FILE).unwrap();
    for (g, e) in got.lines().zip(expected.lines()) {
        assert_eq!(g, e, "model_root differs from the checked-in vector");
    }
    assert_eq!(got.lines().count(), expected.lines().count());
    // Every case leads somewhere different (the vector actually exercises each rule).
    let mut roots: Vec<&str> = got
        .lines()
        .map(|l| l.rsplit('\t').next().unwrap())
        .collect();
    roots.sort_unstable();
    roots.dedup();
    assert_eq!(roots.len(), cases().len());
}
