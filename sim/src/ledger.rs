//! An in-memory chain: what the simulation's block template reads through
//! [`swarm_chain::ChainView`], exactly as a node's store would answer it.
//!
//! Data flow: [`crate::swarm`] asks for the tip (header + state), hands the ledger to
//! `swarm_chain::build_template` (which reads the staleness window's headers and bodies
//! and the median time past through the view), and pushes the resulting block back.
//! Blocks are not sealed with proof of work: the simulation measures learning, and PoW
//! does not touch the model. Only what the rules can still ask for is kept: every header
//! (168 bytes each), the bodies of the last `staleness + 1` blocks, and the tip's state.

use std::collections::{HashMap, VecDeque};

use swarm_chain::state::ModelState;
use swarm_chain::update::Pseudonym;
use swarm_chain::{BlockHash, ChainError, ChainView, Genesis, MsgId, SealedHeader, Template};

/// The simulated chain's best (and only) branch.
#[derive(Debug)]
pub struct Ledger {
    headers: HashMap<BlockHash, SealedHeader>,
    bodies: HashMap<BlockHash, Vec<(MsgId, Pseudonym)>>,
    recent: VecDeque<BlockHash>,
    keep_bodies: usize,
    tip: SealedHeader,
    tip_state: ModelState,
}

impl Ledger {
    /// A ledger holding only `genesis`.
    pub fn new(genesis: &Genesis) -> Self {
        let header = *genesis.header();
        let staleness = usize::try_from(genesis.limits().staleness_blocks).unwrap_or(usize::MAX);
        let mut ledger = Self {
            headers: HashMap::from([(header.hash(), header)]),
            bodies: HashMap::new(),
            recent: VecDeque::new(),
            keep_bodies: staleness.saturating_add(1),
            tip: header,
            tip_state: genesis.state().clone(),
        };
        ledger.remember_body(header.hash(), Vec::new());
        ledger
    }

    /// The tip's header.
    pub fn tip(&self) -> &SealedHeader {
        &self.tip
    }

    /// The model state after the tip.
    pub fn tip_state(&self) -> &ModelState {
        &self.tip_state
    }

    /// Appends a block built by `build_template` on the current tip; returns its hash.
    pub fn push(&mut self, template: Template) -> BlockHash {
        let header = template.header.seal();
        let hash = header.hash();
        let keys = template
            .msgs
            .iter()
            .map(|m| (m.id(), *m.pseudonym()))
            .collect();
        self.headers.insert(hash, header);
        self.remember_body(hash, keys);
        self.tip = header;
        self.tip_state = template.state;
        hash
    }

    fn remember_body(&mut self, hash: BlockHash, keys: Vec<(MsgId, Pseudonym)>) {
        self.bodies.insert(hash, keys);
        self.recent.push_back(hash);
        while self.recent.len() > self.keep_bodies {
            if let Some(old) = self.recent.pop_front() {
                self.bodies.remove(&old);
            }
        }
    }
}

impl ChainView for Ledger {
    fn header(&self, hash: &BlockHash) -> Option<SealedHeader> {
        self.headers.get(hash).copied()
    }

    fn state(&self, hash: &BlockHash) -> Result<Option<ModelState>, ChainError> {
        Ok((*hash == self.tip.hash()).then(|| self.tip_state.clone()))
    }

    fn body_keys(&self, hash: &BlockHash) -> Result<Option<Vec<(MsgId, Pseudonym)>>, ChainError> {
        Ok(self.bodies.get(hash).cloned())
    }
}
