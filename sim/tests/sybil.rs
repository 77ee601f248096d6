//! A Sybil with a quarter of the compute, signing first under many pseudonyms: weighed per
//! update it takes every slot of the block, weighed by proof-of-work shares its weight
//! follows its hashing however it splits it. The shares are real (mined by the simulated
//! workers, checked by the template as validators check them), so this holds the share
//! rule, the miner's heaviest-first order and the sim's accounting together.
//!
//! Expected figures (3 honest workers of 512 nonces a round, a share per 16 hashes, 8
//! updates a block): honest updates carry ~32 shares each; the attacker's 512 nonces a
//! round find ~32 shares, all in one update at K = 1, ~6.4 in each of 5 at K = 5, and ~2 in
//! each of 16 at K = 16, of which only the 5 heaviest fit beside the honest 3. Over 8
//! rounds the attacker's ~256 shares beside the honest ~768 give its weight share a
//! standard deviation of ~0.014; the bounds allow 0.06. A burst block's share is one
//! block's sum (~64 of ~160 shares), a spread of ~0.04.

#![allow(clippy::unwrap_used)]

use swarm_sim::NetworkConfig;
use swarm_sim::attacks::{Window, success_window};
use swarm_sim::byzantine::Attack;
use swarm_sim::genesis::{self, Overrides, SIM_SHARES};

const ROUNDS: u64 = 8;
const BETA: f64 = 0.25;

fn run(shares: bool, pseudonyms: usize) -> Window {
    run_timed(shares, pseudonyms, false)
}

fn run_timed(shares: bool, pseudonyms: usize, burst: bool) -> Window {
    let g = genesis::devnet(&Overrides {
        shares: Some(shares.then_some(SIM_SHARES)),
        ..Overrides::default()
    })
    .unwrap();
    let net = NetworkConfig {
        byzantine: Some((pseudonyms, Attack::SignFlip)),
        byzantine_compute: Some(BETA),
        byzantine_burst: burst,
        ..NetworkConfig::honest(3, 7)
    };
    success_window(&g, &net, ROUNDS, &[], 1, 0).unwrap()
}

fn share(part: u64, whole: u64) -> f64 {
    part as f64 / whole.max(1) as f64
}

#[test]
fn weighed_per_update_a_sybil_that_publishes_first_takes_the_whole_block() {
    let w = run(false, 16);
    assert_eq!(w.byzantine_updates, w.updates, "{w:?}");
    assert_eq!(w.byzantine_weight, w.weight, "{w:?}");
}

#[test]
fn weighed_by_shares_a_sybil_gets_its_compute_share_however_many_pseudonyms_it_uses() {
    for k in [1, 5, 16] {
        let w = run(true, k);
        let weight = share(w.byzantine_weight, w.weight);
        let slots = share(w.byzantine_updates, w.updates);
        println!("K = {k}: weight {weight:.3}, slots {slots:.3} ({w:?})");
        assert!(weight <= BETA + 0.06, "K = {k}: weight {weight:.3}");
        if k <= 5 {
            assert!(weight >= BETA - 0.06, "K = {k}: weight {weight:.3}");
        }
        // Its updates still fill every slot the honest ones leave: pseudonyms buy slots,
        // not weight.
        if k >= 5 {
            assert!(slots > 0.5, "K = {k}: slots {slots:.3}");
        }
        // Every honest update made every block: 3 per round.
        assert_eq!(
            w.updates - w.byzantine_updates,
            3 * ROUNDS,
            "K = {k}: {w:?}"
        );
    }
}

/// Held back and released every other round, the attacker's hashing of two rounds lands in
/// one block, the most the weight window counts: about `2 beta / (1 + beta)` = 0.4 of that
/// block at a quarter of the compute, under the weighted median's one half; over the run
/// its weight is still its compute share.
#[test]
fn a_bursting_sybil_weighs_at_most_two_rounds_of_its_hashing_in_one_block() {
    let w = run_timed(true, 5, true);
    let weight = share(w.byzantine_weight, w.weight);
    println!(
        "burst: weight {weight:.3}, peak {:.3} ({w:?})",
        w.byzantine_peak
    );
    // Concentrated (well above its quarter in the blocks it reaches), but short of half
    // of any block: measured 0.400 and 0.436 on the two kernel paths.
    assert!(w.byzantine_peak > BETA + 0.08, "{w:?}");
    assert!(w.byzantine_peak < 0.5, "{w:?}");
    assert!((weight - BETA).abs() < 0.06, "weight {weight:.3}");
    // It published in every other block only.
    assert_eq!(w.byzantine_updates, 5 * ROUNDS / 2, "{w:?}");
}
