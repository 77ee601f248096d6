//! Builders for tests of this crate and of the node: a tiny genesis (64 parameters, the
//! easiest target) and a miner that builds real blocks (signed updates, the template, a
//! nonce search) on any known block. Compiled only with the `testkit` feature, which
//! only dev-dependencies enable, so none of it reaches a node binary.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::missing_panics_doc,
    missing_docs,
    reason = "test-only builders: a failure here is a broken test, and panicking says so"
)]

use std::sync::atomic::AtomicBool;

use crate::aggregate::AggregationRule;
use crate::state::{ModelState, ServerOptimizer};
use crate::tree::Chain;
use crate::{
    Block, BlockHash, Genesis, GenesisConfig, Unchecked, UpdateMsg, UpdateParts, UpdateStats,
    build_template,
};
use ed25519_dalek::SigningKey;
use swarm_consensus::pow::{SearchOutcome, search};

pub const DIM: usize = 64;
pub const GENESIS_MS: u64 = 1_700_000_000_000;
pub const BLOCK_MS: u64 = 10_000;
/// A clock far enough ahead that no test block is "in the future".
pub const NOW: u64 = GENESIS_MS + 1_000_000_000;

pub fn genesis_params(dim: usize) -> Vec<f32> {
    (0..dim)
        .map(|j| ((j * 37 % 101) as f32 - 50.0) / 200.0)
        .collect()
}

/// A genesis with `rule` and `opt`; `name` varies the chain id.
pub fn genesis_with(name: &str, rule: AggregationRule, opt: ServerOptimizer) -> Genesis {
    genesis_dim(name, rule, opt, DIM)
}

/// As [`genesis_with`], with `dim` parameters (blocks of up to 8 updates).
pub fn genesis_dim(name: &str, rule: AggregationRule, opt: ServerOptimizer, dim: usize) -> Genesis {
    let params = genesis_params(dim);
    let root = ModelState::genesis(params.clone(), &opt)
        .unwrap()
        .model_root();
    let msg_bytes = 200 + 4 * dim;
    let json = serde_json::json!({
        "chain_name": name,
        "timestamp_ms": GENESIS_MS,
        "difficulty": {
            "initial_target": "0x207fffff",
            "max_future_drift_ms": 6 * BLOCK_MS,
            "asert": { "target_block_ms": BLOCK_MS, "half_life_ms": 100 * BLOCK_MS,
                       "pow_limit": "0x207fffff" }
        },
        "limits": {
            "min_updates": 3, "max_updates": 8,
            "max_msg_bytes": msg_bytes, "max_block_bytes": 200 + 8 * msg_bytes,
            "max_update_norm": 100.0, "staleness_blocks": 0
        },
        "model": {
            "obs_dim": 4, "action": { "continuous": 2 }, "hidden": [8], "activation": "tanh",
            "init_seed": 1, "param_count": dim, "actor_params": dim / 2, "model_root": root
        },
        "aggregation": rule,
        "server_optimizer": opt,
        "arm": {}, "ppo": {}, "bootstrap_peers": []
    });
    let config = GenesisConfig::from_json(&json.to_string()).unwrap();
    Genesis::new(config, params).unwrap()
}

pub fn adam() -> ServerOptimizer {
    ServerOptimizer::Adam {
        lr: 0.01,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    }
}

pub fn genesis() -> Genesis {
    genesis_with("swarm-test", AggregationRule::TrimmedMean { k: 1 }, adam())
}

/// `n` signed updates on `base`, distinct for every `seed`.
pub fn updates(g: &Genesis, base: BlockHash, seed: u64, n: usize) -> Vec<UpdateMsg> {
    let dim = g.config().model.param_count as usize;
    (0..n as u64)
        .map(|i| {
            let mut sk = [0u8; 32];
            sk[..8].copy_from_slice(&seed.to_le_bytes());
            sk[8..16].copy_from_slice(&i.to_le_bytes());
            sk[16] = 1;
            let key = SigningKey::from_bytes(&sk);
            let update = (0..dim)
                .map(|j| {
                    let r = (seed as usize * 131 + i as usize * 17 + j * 7) % 41;
                    (r as f32 - 20.0) / 400.0
                })
                .collect();
            let parts = UpdateParts {
                chain_id: g.chain_id(),
                base,
                pseudonym: [0; 32],
                update,
                samples: 100 + i * 10,
                stats: UpdateStats {
                    episodes: 3,
                    mean_return: 1.5,
                    success_rate: 0.25,
                },
            };
            UpdateMsg::sign(parts, &key)
        })
        .collect()
}

/// A valid block on `parent` (any known block of `chain`) carrying 3 updates from `seed`.
pub fn mine_on(chain: &Chain, parent: BlockHash, seed: u64) -> Block<Unchecked> {
    mine_with(chain, parent, seed, 3)
}

pub fn mine_with(chain: &Chain, parent: BlockHash, seed: u64, n: usize) -> Block<Unchecked> {
    let g = chain.genesis();
    let ph = chain.header(&parent).unwrap();
    let ps = chain.state_at(&parent).unwrap().unwrap();
    let msgs = updates(g, parent, seed, n);
    let t = build_template(g, chain, &ph, &ps, msgs, ph.timestamp_ms + BLOCK_MS).unwrap();
    let header = seal_with_pow(t.header);
    Block::new(header, t.msgs)
}

/// Searches nonces until the header meets its target.
pub fn seal_with_pow(header: crate::Header) -> crate::SealedHeader {
    let target = swarm_consensus::Target::from_compact(header.target).unwrap();
    match search(
        &header.to_bytes(),
        0..u64::MAX,
        &target,
        &AtomicBool::new(false),
    ) {
        SearchOutcome::Found { nonce, .. } => crate::Header { nonce, ..header }.seal(),
        other => panic!("no nonce: {other:?}"),
    }
}

/// The state after `blocks` (in order from genesis), computed from scratch: what the chain's
/// tip state must equal.
pub fn replay(g: &Genesis, blocks: &[Block<Unchecked>]) -> ModelState {
    let mut s = g.state().clone();
    for b in blocks {
        s = crate::apply_updates(g, &s, b.msgs()).unwrap();
    }
    s
}
