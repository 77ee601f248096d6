//! The direction attacker (`swarm_sim::linkage`) against the two ways a worker can train
//! while blocks are mined, on the devnet genesis with 8 workers (chance 1/8): training on
//! from its own model with its Adam moments kept (the node's default) links a worker's
//! consecutive updates far above chance; lockstep rounds from the tip with the moments
//! reset every round (`swarm-node --unlinkable`) leave both guesses at chance.
//!
//! Bounds from seeds 1-6 of 20 rounds on both kernel paths: trained ahead, the highest
//! cosine linked 0.33-0.47; unlinkable, both guesses 0.086-0.184 (152 trials a run: one
//! standard deviation at chance is 0.027).

#![allow(clippy::unwrap_used)]

use serde_json::json;
use swarm_sim::genesis::{self, Overrides};
use swarm_sim::linkage::LinkScore;
use swarm_sim::swarm::Pipeline;
use swarm_sim::{NetworkConfig, Swarm};

const WORKERS: usize = 8;
const ROUNDS: usize = 20;
const SEED: u64 = 4;

fn attack(pipeline: Pipeline, persist_optimizer: bool) -> LinkScore {
    let ppo = json!({ "persist_optimizer": persist_optimizer });
    let g = genesis::devnet(&Overrides {
        ppo: Some(ppo.as_object().unwrap().clone()),
        ..Overrides::default()
    })
    .unwrap();
    let cfg = NetworkConfig {
        pipeline,
        ..NetworkConfig::honest(WORKERS, SEED)
    };
    let mut swarm = Swarm::new(g, &cfg).unwrap();
    for _ in 0..ROUNDS {
        swarm.round().unwrap();
    }
    swarm.linkage().unwrap()
}

#[test]
fn a_workers_own_state_links_its_updates_and_unlinkable_rounds_do_not() {
    let ahead = attack(Pipeline::TrainAhead, true);
    assert!((ahead.chance - 0.125).abs() < 1e-9, "{ahead:?}");
    assert!(
        ahead.cosine >= 0.26,
        "trained ahead, the direction should link: {ahead:?}"
    );

    let fresh = attack(Pipeline::Lockstep, false);
    assert!(
        fresh.cosine <= 0.22 && fresh.anti_cosine <= 0.22,
        "unlinkable rounds should leave the attacker at chance: {fresh:?}"
    );
}
