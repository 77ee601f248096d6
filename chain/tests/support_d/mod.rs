//! Test support for the encoding, genesis and invalid-block tests: the tiny genesis in
//! `tests/data/genesis-tiny.json` (64 parameters, the easiest target), an in-memory
//! [`ChainView`], signed messages and a block builder that makes a valid block and lets a
//! test break exactly one thing and re-mine.

#![allow(dead_code, unreachable_pub, clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;

use ed25519_dalek::SigningKey;
use swarm_chain::state::ModelState;
use swarm_chain::template::build_template;
use swarm_chain::update::Pseudonym;
use swarm_chain::validate::{ChainView, Validated, validate_block};
use swarm_chain::{
    Block, BlockHash, ChainError, Genesis, GenesisConfig, Header, MsgId, SealedHeader, Unchecked,
    UpdateMsg, UpdateParts, UpdateStats,
};
use swarm_consensus::Target;

pub const DIM: usize = 64;
pub const TINY: &str = include_str!("../data/genesis-tiny.json");
pub const GENESIS_MS: u64 = 1_700_000_000_000;
pub const BLOCK_MS: u64 = 1_000;
/// A clock far enough ahead that on-schedule test blocks are never "in the future".
pub const NOW: u64 = GENESIS_MS + 1_000_000;

/// The initial parameters the tiny genesis commits to (exact in f32: no libm).
pub fn initial_params() -> Vec<f32> {
    (0..DIM)
        .map(|j| ((j * 37 % 101) as f32 - 50.0) / 256.0)
        .collect()
}

pub fn tiny_config() -> GenesisConfig {
    GenesisConfig::from_json(TINY).unwrap()
}

pub fn tiny() -> Genesis {
    Genesis::new(tiny_config(), initial_params()).unwrap()
}

/// A genesis from the tiny config after `edit` (model_root stays valid unless edited).
pub fn tiny_with(edit: impl FnOnce(&mut GenesisConfig)) -> Genesis {
    let mut c = tiny_config();
    edit(&mut c);
    Genesis::new(c, initial_params()).unwrap()
}

/// Known blocks, their states and the keys of their bodies (rule 6b).
#[derive(Debug, Default)]
pub struct MemView {
    pub blocks: HashMap<BlockHash, (SealedHeader, ModelState)>,
    pub bodies: HashMap<BlockHash, Vec<(MsgId, Pseudonym)>>,
}

impl MemView {
    pub fn new(g: &Genesis) -> Self {
        let mut v = Self::default();
        v.blocks
            .insert(g.header().hash(), (*g.header(), g.state().clone()));
        v.bodies.insert(g.header().hash(), Vec::new());
        v
    }

    pub fn insert(&mut self, v: Validated) -> SealedHeader {
        let h = *v.block.header();
        let keys = v
            .block
            .msgs()
            .iter()
            .map(|m| (m.id(), *m.pseudonym()))
            .collect();
        self.bodies.insert(h.hash(), keys);
        self.blocks.insert(h.hash(), (h, v.state));
        h
    }

    pub fn state_of(&self, h: &BlockHash) -> ModelState {
        self.blocks[h].1.clone()
    }
}

impl ChainView for MemView {
    fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        self.blocks.get(hash).map(|(h, _)| *h)
    }

    fn state(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        Ok(self.blocks.get(hash).map(|(_, s)| s.clone()))
    }

    fn body_keys(&self, hash: &BlockHash) -> Result<Option<Vec<(MsgId, Pseudonym)>>, ChainError> {
        Ok(self.bodies.get(hash).cloned())
    }
}

pub fn key(seed: u64) -> SigningKey {
    let mut b = [0u8; 32];
    b[..8].copy_from_slice(&seed.to_le_bytes());
    b[31] = 0x5a;
    SigningKey::from_bytes(&b)
}

/// A small, deterministic update vector (norm well under the tiny bound of 10).
pub fn update_vec(seed: u64) -> Vec<f32> {
    (0..DIM as u64)
        .map(|j| (((j * 13 + seed * 7) % 17) as f32 - 8.0) / 64.0)
        .collect()
}

pub fn parts(g: &Genesis, base: BlockHash, seed: u64, update: Vec<f32>) -> UpdateParts {
    UpdateParts {
        chain_id: g.chain_id(),
        base,
        pseudonym: [0; 32],
        update,
        samples: 100 + seed,
        stats: UpdateStats {
            episodes: 3,
            mean_return: -1.5,
            success_rate: 0.25,
        },
    }
}

/// A valid message on `base`, signed by `key(seed)`.
pub fn msg(g: &Genesis, base: BlockHash, seed: u64) -> UpdateMsg {
    UpdateMsg::sign(parts(g, base, seed, update_vec(seed)), &key(seed))
}

/// `n` valid messages on `base` with distinct keys.
pub fn msgs(g: &Genesis, base: BlockHash, n: u64) -> Vec<UpdateMsg> {
    (0..n)
        .map(|i| msg(g, base, 1000 * u64::from(base.as_bytes()[0]) + i))
        .collect()
}

/// Searches nonces from `header.nonce` until the proof of work holds.
pub fn mine(mut header: Header) -> SealedHeader {
    let target = Target::from_compact(header.target).unwrap();
    loop {
        let s = header.seal();
        if target.is_met_by(s.hash().as_bytes()) {
            return s;
        }
        header.nonce += 1;
    }
}

/// A nonce whose hash does NOT meet the target.
pub fn unmine(mut header: Header) -> SealedHeader {
    let target = Target::from_compact(header.target).unwrap();
    loop {
        let s = header.seal();
        if !target.is_met_by(s.hash().as_bytes()) {
            return s;
        }
        header.nonce += 1;
    }
}

/// The on-schedule timestamp of a child of `parent`.
pub fn next_ts(parent: &SealedHeader) -> u64 {
    parent.timestamp_ms + BLOCK_MS
}

/// A valid (template + mined) block on `parent` carrying `msgs`, and its header template.
pub fn block_on(
    g: &Genesis,
    view: &MemView,
    parent: &SealedHeader,
    msgs: Vec<UpdateMsg>,
) -> Block<Unchecked> {
    let n = msgs.len();
    let t = build_template(
        g,
        view,
        parent,
        &view.state_of(&parent.hash()),
        msgs,
        next_ts(parent),
    )
    .expect("template");
    assert_eq!(t.msgs.len(), n, "template dropped a message");
    Block::new(mine(t.header), t.msgs)
}

/// Re-mines `block` after `edit` changes its header (the body stays).
pub fn remine(block: Block<Unchecked>, edit: impl FnOnce(&mut Header)) -> Block<Unchecked> {
    let (h, msgs) = block.into_parts();
    let mut h = h.unseal();
    edit(&mut h);
    Block::new(mine(h), msgs)
}

/// Rebuilds the header of a block whose body was changed by a test, so that the header
/// commits to the new body (count, body_bytes, msgs_root) but keeps the given model_root.
pub fn commit_body(header: Header, msgs: Vec<UpdateMsg>) -> Block<Unchecked> {
    let mut h = header;
    let ids: Vec<_> = msgs.iter().map(UpdateMsg::id).collect();
    h.update_count = msgs.len() as u32;
    h.body_bytes = swarm_chain::block::body_encoded_len(&msgs) as u32;
    h.msgs_root = swarm_chain::merkle::msgs_root(&ids);
    Block::new(mine(h), msgs)
}

/// Like [`commit_body`], and also commits to the model root the body implies (via the
/// same apply path), so only the body rule under test is broken.
pub fn commit_body_and_state(
    g: &Genesis,
    parent_state: &ModelState,
    header: Header,
    msgs: Vec<UpdateMsg>,
) -> Block<Unchecked> {
    let mut h = header;
    if let Ok(s) = swarm_chain::apply_updates(g, parent_state, &msgs) {
        h.model_root = s.model_root();
    }
    commit_body(h, msgs)
}

/// Validates and panics with the error if invalid.
pub fn accept(g: &Genesis, view: &mut MemView, block: Block<Unchecked>) -> SealedHeader {
    let v = validate_block(g, view, block, NOW)
        .map_err(|r| r.error)
        .expect("valid block");
    view.insert(v)
}

/// The error validating `block` gives.
pub fn reject(g: &Genesis, view: &MemView, block: Block<Unchecked>) -> ChainError {
    match validate_block(g, view, block, NOW) {
        Ok(_) => panic!("block unexpectedly valid"),
        Err(r) => r.error,
    }
}
