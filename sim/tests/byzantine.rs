//! Byzantine workers: with 1 of 4 and 2 of 7 workers sending valid but harmful updates,
//! `median` and `trimmed_mean` keep the honest workers' global model learning, and plain
//! `mean` falls to a single sign flipper (so the attacks have teeth).
//!
//! Each figure is the mean success of four evaluations between rounds 130 and 160 (50
//! deterministic episodes each), where honest-only runs have reached their plateau. The
//! bounds come from seeds 1-4 on the portable gemm path and 1-2 on the AVX-512 path
//! (`SWARM_RL_KERNEL=portable` and `avx512-model`), results/byzantine_seeds.md:
//!
//! - the 23 defended runs reached 0.725-0.980; the floor of 0.6 leaves every one at
//!   least 12 points clear (the at-bound sign flip under rule 6c gave exactly the
//!   honest-only figure wherever both ran, since the template never admits it);
//! - plain `mean` at rounds 30-40 reached 0.39-0.55 honest-only (bound 0.2) and 0.00
//!   under one sign flipper (bound 0.1).
//!
//! What is NOT asserted, because it does not hold with margin: "within 10 points of
//! honest-only" for the adaptive flip at rule 6c's edge (`sign_flip_edge`). Paired with
//! its own seed's honest-only run it moved success by -25 to +13 points at 1 of 4, and cost about 20 at 2 of
//! 7 (results/byzantine_rule6c.md); the test asserts only that the model keeps learning
//! under it. Without rule 6c the coordinate-wise rules lose ~25 points to an at-bound sign
//! flip (results/byzantine.md).

#![allow(clippy::unwrap_used)]

use swarm_chain::aggregate::AggregationRule;
use swarm_sim::NetworkConfig;
use swarm_sim::attacks::success_window;
use swarm_sim::byzantine::Attack;
use swarm_sim::genesis::{self, Overrides};

const EVAL_SEED: u64 = 0x5eed_e7a1;
const EPISODES: usize = 50;
const SEED: u64 = 1;
/// The plateau success a defended model must keep (see the module doc for its margin).
const FLOOR: f32 = 0.6;

/// Mean success over `eval_at` after `rounds` rounds.
fn success(
    rule: AggregationRule,
    max_norm_to_median: Option<f64>,
    honest: usize,
    byzantine: Option<(usize, Attack)>,
    rounds: u64,
    eval_at: &[u64],
) -> f32 {
    let g = genesis::devnet(&Overrides {
        aggregation: Some(rule),
        max_norm_to_median,
        ..Overrides::default()
    })
    .unwrap();
    let net = NetworkConfig {
        byzantine,
        ..NetworkConfig::honest(honest, SEED)
    };
    success_window(&g, &net, rounds, eval_at, EPISODES, EVAL_SEED)
        .unwrap()
        .success
}

/// Each attack, `byz` of `honest + byz` workers, leaves the model at least [`FLOOR`].
fn keeps_learning(
    rule: AggregationRule,
    ratio: Option<f64>,
    honest: usize,
    byz: usize,
    attacks: &[Attack],
) {
    for &attack in attacks {
        let got = success(
            rule,
            ratio,
            honest,
            Some((byz, attack)),
            160,
            &[130, 140, 150, 160],
        );
        eprintln!("{rule} {honest}+{byz} {}: attacked {got:.3}", attack.name());
        assert!(
            got >= FLOOR,
            "{rule} with {byz} {} of {}: plateau success {got:.3} < {FLOOR}",
            attack.name(),
            honest + byz
        );
    }
}

#[test]
fn median_keeps_learning_with_one_noisy_worker_of_four() {
    keeps_learning(AggregationRule::Median, None, 3, 1, &[Attack::Noise]);
}

#[test]
fn median_with_the_relative_norm_rule_keeps_learning_against_sign_flippers() {
    keeps_learning(
        AggregationRule::Median,
        Some(2.0),
        3,
        1,
        &[Attack::SignFlip, Attack::SignFlipEdge],
    );
}

#[test]
fn trimmed_mean_keeps_learning_with_two_noisy_workers_of_seven() {
    keeps_learning(
        AggregationRule::TrimmedMean { k: 2 },
        None,
        5,
        2,
        &[Attack::Noise],
    );
}

#[test]
fn plain_mean_falls_to_one_sign_flipper() {
    let eval_at = [30, 40];
    let honest = success(AggregationRule::Mean, None, 3, None, 40, &eval_at);
    let attacked = success(
        AggregationRule::Mean,
        None,
        3,
        Some((1, Attack::SignFlip)),
        40,
        &eval_at,
    );
    eprintln!("mean 3+1 sign_flip: honest-only {honest:.3}, attacked {attacked:.3}");
    assert!(honest >= 0.2, "honest-only mean only reaches {honest}");
    assert!(attacked <= 0.1, "one sign flipper left mean at {attacked}");
}
