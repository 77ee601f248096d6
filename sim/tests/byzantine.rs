//! Byzantine workers: with 1 of 4 and 2 of 7 workers sending valid but harmful
//! updates, `median` and `trimmed_mean` keep the honest workers' global model within 10
//! success points of the honest workers alone at the same honest episodes per worker,
//! and plain `mean` falls to a single sign flipper (so the attacks have teeth).
//!
//! Each side's figure is the mean success of four evaluations between rounds 130 and 160,
//! where the honest-only model has reached its plateau: one evaluation of a still-learning
//! model swings by 10-20 points between two trajectories, so a mid-run point would test
//! luck. "Within 10 points" is one-sided: an attack must not cost more than 10 points (a
//! copied honest update may well help). Sized to run in two to three minutes on two
//! cores, so the grid is thin: noise and copy against `median` 1 of 4, noise against
//! `trimmed_mean(2)` 2 of 7, and the sign flip (at the bound and at rule 6c's edge)
//! against `median` 1 of 4 with rule 6c (`max_norm_to_median` 2). Without rule 6c the
//! coordinate-wise rules do NOT hold this bound against an at-bound sign flip
//! (results/byzantine.md, the full `swarm-sim byzantine` grid).

#![allow(clippy::unwrap_used)]

use swarm_chain::aggregate::AggregationRule;
use swarm_sim::NetworkConfig;
use swarm_sim::attacks::success_window;
use swarm_sim::byzantine::Attack;
use swarm_sim::genesis::{self, Overrides};

const EVAL_SEED: u64 = 0x5eed_e7a1;
const EPISODES: usize = 50;
const SEED: u64 = 1;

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
        .0
}

fn holds(rule: AggregationRule, ratio: Option<f64>, honest: usize, byz: usize, attacks: &[Attack]) {
    let (rounds, eval_at) = (160, [130, 140, 150, 160]);
    let reference = success(rule, ratio, honest, None, rounds, &eval_at);
    assert!(
        reference >= 0.6,
        "{rule}: honest-only only reaches {reference}"
    );
    for &attack in attacks {
        let got = success(rule, ratio, honest, Some((byz, attack)), rounds, &eval_at);
        eprintln!(
            "{rule} {honest}+{byz} {}: honest-only {reference:.2}, attacked {got:.2}",
            attack.name()
        );
        assert!(
            got >= reference - 0.10,
            "{rule} with {byz} {} of {}: {got:.2} vs honest-only {reference:.2}",
            attack.name(),
            honest + byz
        );
    }
}

#[test]
fn median_holds_with_one_byzantine_of_four() {
    holds(
        AggregationRule::Median,
        None,
        3,
        1,
        &[Attack::Noise, Attack::Copy],
    );
}

#[test]
fn median_with_the_relative_norm_rule_holds_against_a_sign_flipper() {
    holds(
        AggregationRule::Median,
        Some(2.0),
        3,
        1,
        &[Attack::SignFlip, Attack::SignFlipEdge],
    );
}

#[test]
fn trimmed_mean_holds_with_two_byzantine_of_seven() {
    holds(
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
    eprintln!("mean 3+1 sign_flip: honest-only {honest:.2}, attacked {attacked:.2}");
    assert!(honest >= 0.2, "honest-only mean only reaches {honest}");
    assert!(attacked + 0.15 < honest, "{attacked} vs {honest}");
}
