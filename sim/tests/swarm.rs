//! The simulated round is the chain's: a lone worker's block applies exactly its own
//! update (a `--solo` node), blocks carry every on-time update, late ones land in the next
//! block based on the grandparent, and every tip state is what `apply_updates` gives.

#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use serde_json::json;
use swarm_chain::aggregate::AggregationRule;
use swarm_rl::arm::ArmEnv;
use swarm_rl::round::Worker;
use swarm_sim::genesis::{self, Overrides};
use swarm_sim::swarm::{Pipeline, worker_seed};
use swarm_sim::{NetworkConfig, Swarm};

/// A tiny, fast genesis: one hidden layer of 16, short rollouts, one epoch.
fn tiny(rule: AggregationRule) -> swarm_worker::genesis::NodeGenesis {
    let ppo = json!({"num_envs": 2, "rollout_steps": 16, "minibatch_size": 32, "epochs": 1});
    genesis::devnet(&Overrides {
        aggregation: Some(rule),
        ppo: Some(ppo.as_object().unwrap().clone()),
        hidden: Some(vec![16]),
        ..Overrides::default()
    })
    .unwrap()
}

/// The largest element-wise distance between two parameter vectors.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

/// The worker a lone node with `seed` trains, outside any swarm.
fn solo_worker(g: &swarm_worker::genesis::NodeGenesis, seed: u64) -> Worker<ArmEnv> {
    let envs = (0..g.ppo.num_envs)
        .map(|_| ArmEnv::new(g.arm.clone()))
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    Worker::new(envs, &g.model, &g.ppo, seed).unwrap()
}

/// A one-worker swarm on `g` under `cfg` (worker seed from `cfg.seed`), the same worker
/// to train by hand outside it, and the genesis params both start from.
fn lone_pair(
    g: &swarm_worker::genesis::NodeGenesis,
    cfg: &NetworkConfig,
) -> (Swarm, Worker<ArmEnv>, Vec<f32>) {
    let swarm = Swarm::new(g.clone(), cfg).unwrap();
    let solo = solo_worker(g, worker_seed(cfg.seed, 0));
    let params = swarm.global_params().to_vec();
    (swarm, solo, params)
}

#[test]
fn one_worker_is_a_solo_node() {
    let g = tiny(AggregationRule::SqrtScaledMean);
    let mut swarm = Swarm::new(g.clone(), &NetworkConfig::honest(1, 7)).unwrap();
    // The same worker, trained by hand on the same global params.
    let mut solo = solo_worker(&g, worker_seed(7, 0));
    for _ in 0..3 {
        let base = swarm.global_params().to_vec();
        let out = solo.run_round(&base).unwrap();
        let r = swarm.round().unwrap();
        assert_eq!((r.updates, r.stale), (1, 0));
        // sgd lr 1 on a single update: w - (w - p), the worker's own params up to rounding.
        for ((&w, &u), &got) in base.iter().zip(&out.update).zip(swarm.global_params()) {
            assert_eq!(got.to_bits(), (w - u).to_bits());
        }
        let far = max_abs_diff(&out.params, swarm.global_params());
        assert!(far < 1e-6, "{far}");
    }
    assert_eq!(swarm.ledger().tip().height, 3);
}

#[test]
fn with_private_layers_the_chain_carries_the_shared_ones_and_a_lone_worker_trains_all() {
    // Two hidden layers: layers 0, 1, 2; the chain carries the middle one.
    let ppo = json!({"num_envs": 2, "rollout_steps": 16, "minibatch_size": 32, "epochs": 1});
    let g = genesis::devnet(&Overrides {
        aggregation: Some(AggregationRule::SqrtScaledMean),
        ppo: Some(ppo.as_object().unwrap().clone()),
        hidden: Some(vec![16, 16]),
        shared_layers: Some(vec![1]),
        ..Overrides::default()
    })
    .unwrap();
    let layers = g.layers.clone();
    // Actor [20, 16, 16, 9] and critic [20, 16, 16, 1]: the middle layers are 272 each.
    assert_eq!(layers.shared_len(), 2 * (16 * 16 + 16));
    assert_eq!(g.genesis.state().params().len(), layers.shared_len());
    let mut swarm = Swarm::new(g.clone(), &NetworkConfig::honest(1, 7)).unwrap();
    let mut solo = solo_worker(&g, worker_seed(7, 0));
    let mut full = g.initial_full().unwrap();
    let init_private = layers.private_part(&full);
    for _ in 0..3 {
        layers.scatter(swarm.global_params(), &mut full);
        let out = solo.run_round(&full).unwrap();
        let r = swarm.round().unwrap();
        assert_eq!(r.updates, 1);
        // The chain took the shared part of the round's progress ...
        let far = max_abs_diff(&layers.gather(&out.params), swarm.global_params());
        assert!(far < 1e-6, "{far}");
        // ... and the worker kept the private part, bit for bit the solo worker's.
        let own = swarm.own_model(0).unwrap();
        assert_eq!(
            layers.private_part(own.full()),
            layers.private_part(&out.params)
        );
        full = out.params;
    }
    assert!(
        max_abs_diff(&layers.private_part(&full), &init_private) > 1e-4,
        "the private layers were trained"
    );
}

#[test]
fn a_pipelined_lone_worker_is_plain_ppo_one_round_behind() {
    // Two rounds per block (the node's pipelining): each block applies the rounds the
    // chain lacks, so after k blocks the global model is the solo worker's after 2k - 1
    // rounds (the last round is the head start for block k + 1).
    let g = tiny(AggregationRule::SqrtScaledMean);
    let net = NetworkConfig {
        rounds_per_block: 2,
        ..NetworkConfig::honest(1, 7)
    };
    let (mut swarm, mut solo, mut params) = lone_pair(&g, &net);
    let mut trajectory = Vec::new();
    for _ in 0..6 {
        params = solo.run_round(&params).unwrap().params;
        trajectory.push(params.clone());
    }
    for k in 1..=3 {
        let r = swarm.round().unwrap();
        assert_eq!(r.updates, 1);
        assert_eq!(
            r.env_steps,
            2 * (g.ppo.num_envs * g.ppo.rollout_steps) as u64
        );
        let want = &trajectory[2 * k - 2];
        let far = max_abs_diff(want, swarm.global_params());
        assert!(far < 1e-4, "block {k}: {far}");
    }
}

#[test]
fn late_updates_reach_the_next_block_and_states_follow_the_rule() {
    let g = tiny(AggregationRule::Mean);
    let net = NetworkConfig {
        late_fraction: 0.4,
        ..NetworkConfig::honest(3, 2)
    };
    let mut swarm = Swarm::new(g, &net).unwrap();
    let (mut updates, mut stale) = (0, 0);
    let rounds = 12;
    for round in 1..=rounds {
        let r = swarm.round().unwrap();
        assert_eq!(r.height, round);
        assert!(
            r.updates >= 1 && r.updates <= 6 && r.stale <= r.updates,
            "{r:?}"
        );
        updates += r.updates;
        stale += r.stale;
    }
    // Every update is included once, on time or one block late; the last round's late
    // ones are still pending.
    assert!(stale > 0, "no late update in {rounds} rounds");
    assert!(
        updates <= 3 * rounds as u32 && updates + 3 >= 3 * rounds as u32,
        "{updates}"
    );
}

#[test]
fn trained_ahead_updates_are_the_rounds_of_the_last_block_signed_on_the_next_tip() {
    let g = tiny(AggregationRule::SqrtScaledMean);
    let cfg = NetworkConfig {
        pipeline: Pipeline::TrainAhead,
        ..NetworkConfig::honest(2, 3)
    };
    let mut swarm = Swarm::new(g.clone(), &cfg).unwrap();
    // Nothing was trained before the first block: no update, no block.
    let r = swarm.round().unwrap();
    assert_eq!((r.updates, swarm.ledger().tip().height), (0, 0));
    assert!(
        r.env_steps > 0,
        "the round trains while the block would be mined"
    );
    for height in 1..=3 {
        let r = swarm.round().unwrap();
        assert_eq!((r.updates, r.stale), (2, 0));
        assert_eq!(swarm.ledger().tip().height, height);
    }

    // A lone worker: each round trains on from the model the last one left (its own),
    // and block k applies round k: plain PPO, to the rounding of the rebase.
    let cfg = NetworkConfig {
        pipeline: Pipeline::TrainAhead,
        ..NetworkConfig::honest(1, 7)
    };
    let (mut swarm, mut solo, mut params) = lone_pair(&g, &cfg);
    swarm.round().unwrap();
    for height in 1..=3u64 {
        params = solo.run_round(&params).unwrap().params;
        swarm.round().unwrap();
        assert_eq!(swarm.ledger().tip().height, height);
        let far = max_abs_diff(&params, swarm.global_params());
        assert!(far < 1e-5, "block {height} is {far} from round {height}");
    }
}

#[test]
fn a_worker_that_foresees_the_whole_block_trains_as_a_lockstep_one_a_round_later() {
    let g = tiny(AggregationRule::SqrtScaledMedian);
    let mut lockstep = Swarm::new(g.clone(), &NetworkConfig::honest(3, 4)).unwrap();
    let foresee = |q| NetworkConfig {
        pipeline: Pipeline::TrainAhead,
        foresight: Some(q),
        ..NetworkConfig::honest(3, 4)
    };
    let mut ahead = Swarm::new(g.clone(), &foresee(1.0)).unwrap();
    let mut plain = Swarm::new(
        g.clone(),
        &NetworkConfig {
            pipeline: Pipeline::TrainAhead,
            ..NetworkConfig::honest(3, 4)
        },
    )
    .unwrap();
    // The first train-ahead round only trains (nothing is signed before it).
    ahead.round().unwrap();
    plain.round().unwrap();
    let mut plain_far = 0.0f32;
    for height in 1..=4u64 {
        lockstep.round().unwrap();
        ahead.round().unwrap();
        plain.round().unwrap();
        assert_eq!(ahead.ledger().tip().height, height);
        // Every round after the first starts from the block it fed, as a lockstep round
        // starts from the tip: the chains agree bit for bit.
        assert_eq!(
            ahead.global_params(),
            lockstep.global_params(),
            "block {height}"
        );
        plain_far = plain_far.max(max_abs_diff(
            plain.global_params(),
            lockstep.global_params(),
        ));
    }
    assert!(
        plain_far > 0.0,
        "the plain train-ahead worker trains from elsewhere"
    );

    // Seeing part of the peers' updates lands in between, and the setting is checked.
    let mut half = Swarm::new(g.clone(), &foresee(0.5)).unwrap();
    for _ in 0..5 {
        half.round().unwrap();
    }
    assert_eq!(half.ledger().tip().height, 4);
    for (bad, cfg) in [
        ("a probability", foresee(1.5)),
        ("a probability", foresee(f64::NAN)),
        (
            "train-ahead only",
            NetworkConfig {
                foresight: Some(0.5),
                ..NetworkConfig::honest(3, 4)
            },
        ),
    ] {
        let e = Swarm::new(g.clone(), &cfg).unwrap_err().to_string();
        assert!(e.contains("foresight"), "{bad}: {e}");
    }
}

#[test]
fn a_held_update_goes_out_with_the_next_one() {
    let g = tiny(AggregationRule::SqrtScaledMean);
    let cfg = NetworkConfig {
        hold_fraction: 0.5,
        ..NetworkConfig::honest(1, 5)
    };
    // A lone worker that holds an update back trains on from its own model; the next
    // update carries every round since, so each block lands where plain PPO is after as
    // many rounds (to the rebase's rounding).
    let (mut swarm, mut solo, mut params) = lone_pair(&g, &cfg);
    let (mut held, mut blocks) = (0, 0);
    for _ in 0..12 {
        params = solo.run_round(&params).unwrap().params;
        let r = swarm.round().unwrap();
        if r.updates == 0 {
            held += 1;
            continue;
        }
        blocks += 1;
        let far = max_abs_diff(&params, swarm.global_params());
        assert!(far < 1e-5, "block {blocks} is {far} from plain PPO");
    }
    assert!(held > 0 && blocks > 0, "held {held}, blocks {blocks}");
    let bad = NetworkConfig {
        hold_fraction: 1.0,
        ..cfg
    };
    assert!(Swarm::new(g, &bad).is_err());
}
