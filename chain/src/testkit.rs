//! Builders for the tests of this crate and of the node (and the benches): the one tiny
//! genesis (`tests/data/genesis-tiny.json`: 64 parameters, the easiest target) and the
//! variants tests derive from it, an in-memory [`ChainView`] ([`MemView`]), signed
//! updates, and miners that build real blocks (the template, a nonce search) on any known
//! block, or break exactly one thing and re-mine. Compiled only with the `testkit`
//! feature, which only dev-dependencies enable, so none of it reaches a node binary.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::missing_panics_doc,
    missing_docs,
    reason = "test-only builders: a failure here is a broken test, and panicking says so"
)]

use std::collections::HashMap;
use std::sync::atomic::AtomicBool;

use crate::aggregate::AggregationRule;
use crate::blocktree::{Accepted, Chain};
use crate::state::{ModelState, ServerOptimizer};
use crate::update::{Pseudonym, msg_encoded_len};
use crate::validate::{ChainView, Validated, validate_block};
use crate::{
    Block, BlockHash, ChainError, Genesis, GenesisConfig, HEADER_LEN, Header, MsgId, SealedHeader,
    Unchecked, UpdateMsg, UpdateParts, UpdateStats, build_template,
};
use ed25519_dalek::SigningKey;
use swarm_consensus::Target;
use swarm_consensus::pow::{SearchOutcome, search};

/// Parameters of the tiny genesis.
pub const DIM: usize = 64;
/// The tiny genesis, as a file (what `GenesisConfig::load` reads in the genesis tests).
pub const TINY: &str = include_str!("../tests/data/genesis-tiny.json");
/// Its `timestamp_ms`.
pub const GENESIS_MS: u64 = 1_700_000_000_000;
/// Its ASERT block interval: test blocks are this far apart (on schedule).
pub const BLOCK_MS: u64 = 1_000;
/// A clock far enough ahead that no on-schedule test block is "in the future".
pub const NOW: u64 = GENESIS_MS + 1_000_000_000;

/// The initial parameters a tiny genesis of `dim` values commits to (exact in f32: no
/// libm).
pub fn initial_params(dim: usize) -> Vec<f32> {
    (0..dim)
        .map(|j| ((j * 37 % 101) as f32 - 50.0) / 256.0)
        .collect()
}

/// The tiny genesis file, parsed.
pub fn tiny_config() -> GenesisConfig {
    GenesisConfig::from_json(TINY).unwrap()
}

/// The tiny genesis as the file says (mean, sgd lr 1, blocks of 1 to 4 updates,
/// staleness 1, norm bound 10).
pub fn tiny() -> Genesis {
    tiny_with(|_| {})
}

/// The tiny genesis after `edit` (its `model_root` stays the file's unless edited, so an
/// edit of the model or the optimizer makes a genesis `Genesis::new` refuses).
pub fn tiny_with(edit: impl FnOnce(&mut GenesisConfig)) -> Genesis {
    let mut c = tiny_config();
    edit(&mut c);
    let dim = c.model.param_count as usize;
    Genesis::new(c, initial_params(dim)).unwrap()
}

/// The tiny genesis with `rule` and `opt`; `name` varies the chain id.
pub fn genesis_with(name: &str, rule: AggregationRule, opt: ServerOptimizer) -> Genesis {
    genesis_dim(name, rule, opt, DIM)
}

/// As [`genesis_with`], with `dim` parameters and blocks of `rule.min_updates()` (at
/// least one) to 8 updates; the model root and size limits follow.
pub fn genesis_dim(name: &str, rule: AggregationRule, opt: ServerOptimizer, dim: usize) -> Genesis {
    let root = ModelState::genesis(initial_params(dim), &opt)
        .unwrap()
        .model_root();
    tiny_with(|c| {
        c.chain_name = name.to_owned();
        c.aggregation = rule;
        c.server_optimizer = opt;
        c.model.param_count = dim as u32;
        c.model.actor_params = (dim * 5 / 8) as u32;
        c.model.model_root = root;
        let l = &mut c.limits;
        l.min_updates = rule.min_updates().max(1) as u32;
        l.max_updates = 8;
        l.max_msg_bytes = msg_encoded_len(&c.codec, dim, 0) as u32;
        l.max_block_bytes = (HEADER_LEN + 4) as u32 + 8 * l.max_msg_bytes;
    })
}

pub fn adam() -> ServerOptimizer {
    ServerOptimizer::Adam {
        lr: 0.01,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    }
}

/// The tiny genesis of the store, reorg and node tests: trimmed mean (k = 1, so blocks of
/// 3 to 8 updates) and Adam.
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
                shares: Vec::new(),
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

/// Grows `chain` by `n` blocks on its tip (block `i` from seed `seed + i`), each the new
/// tip.
pub fn grow(chain: &mut Chain, n: u64, seed: u64) {
    for i in 0..n {
        let b = mine_on(chain, chain.tip().hash, seed + i);
        assert!(matches!(
            chain.accept_block(b, NOW).unwrap(),
            Accepted::NewTip { .. }
        ));
    }
}

/// Searches nonces until the header meets its target.
pub fn seal_with_pow(header: Header) -> SealedHeader {
    let target = swarm_consensus::Target::from_compact(header.target).unwrap();
    match search(
        &header.to_bytes(),
        0..u64::MAX,
        &target,
        &AtomicBool::new(false),
    ) {
        SearchOutcome::Found { nonce, .. } => Header { nonce, ..header }.seal(),
        other => panic!("no nonce: {other:?}"),
    }
}

/// `k` proof-of-work shares for `miner` on `base` under `g`'s share rule (which must be
/// set), in ascending hash order, nonces searched from `from` (vary it to get other shares).
pub fn mine_shares(
    g: &Genesis,
    base: &SealedHeader,
    miner: Pseudonym,
    k: usize,
    from: u64,
) -> Vec<SealedHeader> {
    assert!(g.limits().shares.is_some(), "a share rule");
    crate::share::mine(g, base, miner, from..u64::MAX, k)
}

/// The header a share on `base` for `miner` starts from (nonce 0).
pub fn share_header(base: &SealedHeader, miner: Pseudonym) -> Header {
    crate::share::share_only_header(base, miner, next_ts(base))
}

/// A valid message on `base` signed by `key(seed)`, carrying `k` of its shares.
pub fn msg_with_shares(g: &Genesis, base: &SealedHeader, seed: u64, k: usize) -> UpdateMsg {
    let key = key(seed);
    let mut p = parts(g, base.hash(), seed, update_vec(seed));
    p.shares = mine_shares(g, base, key.verifying_key().to_bytes(), k, seed << 32);
    UpdateMsg::sign(p, &key)
}

/// The state after `blocks` (in order from genesis), computed from scratch: what the chain's
/// tip state must equal.
pub fn replay(g: &Genesis, blocks: &[Block<Unchecked>]) -> ModelState {
    let mut s = g.state().clone();
    let mut heights = HashMap::from([(g.header().hash(), 0)]);
    for b in blocks {
        let height = |h: &BlockHash| heights.get(h).copied();
        s = crate::apply_updates(g, b.header().height, &s, b.msgs(), height).unwrap();
        heights.insert(b.header().hash(), b.header().height);
    }
    s
}

/// The state `chain`'s best branch implies, replayed out of its stored blocks: from
/// genesis, or on a pruned chain from the state kept at its anchor.
pub fn replay_best(chain: &Chain) -> ModelState {
    let g = chain.genesis();
    let anchor = chain.anchor();
    let mut s = chain
        .state_at(&chain.best_hash(anchor).unwrap())
        .unwrap()
        .unwrap();
    for h in anchor + 1..=chain.tip().height {
        let b = chain.block_at(h).unwrap().unwrap();
        let height = |h: &BlockHash| chain.header(h).map(|h| h.height);
        s = crate::apply_updates(g, h, &s, b.msgs(), height).unwrap();
    }
    s
}

// -- a view and blocks built against it, for the validation tests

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
        shares: Vec::new(),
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

/// The checked-in seed corpus of fuzz target `target` (`fuzz/corpus/<target>`).
pub fn fuzz_corpus_dir(target: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz/corpus")
        .join(target)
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
    Block::new(seal_with_pow(t.header), t.msgs)
}

/// Re-mines `block` after `edit` changes its header (the body stays).
pub fn remine(block: Block<Unchecked>, edit: impl FnOnce(&mut Header)) -> Block<Unchecked> {
    let (h, msgs) = block.into_parts();
    let mut h = h.unseal();
    edit(&mut h);
    Block::new(seal_with_pow(h), msgs)
}

/// Rebuilds the header of a block whose body was changed by a test, so that the header
/// commits to the new body (count, body_bytes, msgs_root) but keeps the given model_root.
pub fn commit_body(header: Header, msgs: Vec<UpdateMsg>) -> Block<Unchecked> {
    let mut h = header;
    let ids: Vec<_> = msgs.iter().map(UpdateMsg::id).collect();
    h.update_count = msgs.len() as u32;
    h.body_bytes = crate::block::body_encoded_len(&msgs) as u32;
    h.msgs_root = crate::merkle::msgs_root(&ids);
    Block::new(seal_with_pow(h), msgs)
}

/// Like [`commit_body`], and also commits to the model root the body implies (via the
/// same apply path), so only the body rule under test is broken. Bases are not looked up,
/// so a genesis with `limits.lag_weights` leaves the model root unset.
pub fn commit_body_and_state(
    g: &Genesis,
    parent_state: &ModelState,
    header: Header,
    msgs: Vec<UpdateMsg>,
) -> Block<Unchecked> {
    let mut h = header;
    if let Ok(s) = crate::apply_updates(g, h.height, parent_state, &msgs, |_| None) {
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
