//! What an update reveals (sim/src/leakage.rs), on the devnet's model and PPO settings:
//! without DP an attacker's 40 shadow workers tell a robot's build (links 30 % shorter or
//! longer) from one update well above chance (0.72-0.85 over seeds 1-6, on both kernel
//! paths: the bound 0.65 is what a chance-level probe passes with p ~ 0.01 on 60
//! victims); with the node's DP recipe at noise multiplier 10 (one release 0.80-DP under
//! replacement at delta 1e-5), it does no better than the bound that epsilon gives,
//! (e^eps + delta) / (1 + e^eps) = 0.689.

#![allow(clippy::unwrap_used)]

use swarm_sim::genesis::{self, Overrides};
use swarm_sim::leakage::{LeakageConfig, run_leakage};
use swarm_sim::swarm::DpNoise;

/// The devnet's model and PPO (a smaller model leaks less: hidden [16] gives 0.55-0.62).
fn devnet() -> swarm_worker::genesis::NodeGenesis {
    genesis::devnet(&Overrides::default()).unwrap()
}

fn attack(dp: Option<DpNoise>, seed: u64) -> swarm_sim::leakage::LeakageResult {
    run_leakage(
        &devnet(),
        &LeakageConfig {
            shadows: 40,
            victims: 60,
            spread: 0.3,
            dp,
            delta: 1e-5,
            seed,
        },
    )
    .unwrap()
}

#[test]
fn without_dp_one_update_gives_the_build_away() {
    for seed in [1, 2] {
        let r = attack(None, seed);
        assert!(r.accuracy >= 0.65, "seed {seed}: {}", r.accuracy);
        assert!(r.dp_bound.is_none());
    }
}

#[test]
fn with_dp_the_attack_stays_under_the_bound_epsilon_gives() {
    // Noise of norm 10 x 0.03 x sqrt(72 714) = 81, inside the devnet's max_update_norm.
    let dp = DpNoise {
        clip: 0.03,
        noise_multiplier: 10.0,
    };
    for seed in [1, 2] {
        let r = attack(Some(dp), seed);
        let (eps, bound) = r.dp_bound.unwrap();
        assert!((0.5..1.5).contains(&eps), "epsilon {eps}");
        assert!(r.accuracy <= bound, "seed {seed}: {} > {bound}", r.accuracy);
    }
}
