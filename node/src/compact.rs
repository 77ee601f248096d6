//! Compact block relay (BIP152 in spirit): a block is gossiped as its sealed header plus
//! the ordered MsgIds ([`CompactBlock`]); receivers rebuild the body from their mempool and
//! fetch only the updates they lack, by id, from the peer that relayed the block. Updates
//! thus cross the network once per round.
//!
//! Data flow: router (blocks topic) -> [`process_gossip`] -> decode + [`check`] (counts and
//! sizes from the header, ids against `msgs_root`) + proof of work at no less than the
//! genesis floor, before anything is fetched ->
//! [`Partial`] filled from [`MempoolHandle::get_many`] -> `GetUpdates` to the relayer for
//! the rest -> [`ChainHandle::submit_block`] -> a gossip verdict, and an orphan's missing
//! parent for [`crate::sync`].
//!
//! A compact block whose ids do not hash to the header's `msgs_root` is Mutated: this copy
//! is wrong, the header may still be honest, so nothing is marked invalid; the relayer is
//! penalised (an honest node only forwards blocks it accepted).

use std::collections::HashMap;

use libp2p::PeerId;
use swarm_chain::blocktree::Accepted;
use swarm_chain::merkle::msgs_root;
use swarm_chain::update::msg_encoded_len;
use swarm_chain::validate::check_header_claims;
use swarm_chain::{
    Block, BlockHash, CompactBlock, Decode, DecodeLimits, Disposition, MsgId, SealedHeader,
    UpdateMsg,
};

use crate::NodeError;
use crate::chain_service::{BlockOrigin, ChainHandle};
use crate::mempool::MempoolHandle;
use crate::metrics::Metrics;
use crate::network::{NetworkClient, Validation};
use crate::wire::{Request, Response};

/// Checks what a compact block claims before anything is fetched for it: the id count
/// equals the header's `update_count` and is within genesis `max_updates`; `body_bytes`
/// lies between what that many messages encode to without shares and with the most
/// shares genesis allows (exactly one size on a chain that weighs no shares), and within
/// `max_block_bytes`; the ids hash to `msgs_root`.
///
/// # Errors
/// `Chain(UpdateCountMismatch | EncodedTooManyUpdates | BodyBytesMismatch |
/// EncodedBlockTooLarge | MsgsRootMismatch)`: all `Mutated`.
pub fn check(c: &CompactBlock, limits: &DecodeLimits) -> Result<(), NodeError> {
    use swarm_chain::ChainError as E;
    let h = c.header.header();
    let n = u32::try_from(c.ids.len()).unwrap_or(u32::MAX);
    if n != h.update_count {
        return Err(E::UpdateCountMismatch {
            got: u64::from(n),
            expected: h.update_count,
        }
        .into());
    }
    if n > limits.max_updates {
        return Err(E::EncodedTooManyUpdates {
            got: n,
            max: limits.max_updates,
        }
        .into());
    }
    let params = usize::try_from(limits.param_count).unwrap_or(usize::MAX);
    let shares = usize::try_from(limits.max_shares).unwrap_or(usize::MAX);
    let body_of = |one: usize| (one as u64).saturating_mul(u64::from(n)).saturating_add(4);
    let (least, most) = (
        body_of(msg_encoded_len(&limits.codec, params, 0)),
        body_of(msg_encoded_len(&limits.codec, params, shares)),
    );
    let claimed = u64::from(h.body_bytes);
    if !(least..=most).contains(&claimed) {
        // `got` is the nearest size the ids allow, `expected` what the header commits to.
        return Err(E::BodyBytesMismatch {
            got: claimed.clamp(least, most),
            expected: h.body_bytes,
        }
        .into());
    }
    let body = claimed;
    let total = body.saturating_add(swarm_chain::HEADER_LEN as u64);
    if total > u64::from(limits.max_block_bytes) {
        return Err(E::EncodedBlockTooLarge {
            got: total,
            max: u64::from(limits.max_block_bytes),
        }
        .into());
    }
    let root = msgs_root(&c.ids);
    if root != h.msgs_root {
        return Err(E::MsgsRootMismatch {
            got: root,
            expected: h.msgs_root,
        }
        .into());
    }
    Ok(())
}

/// A compact block being filled in.
#[derive(Debug, Clone)]
pub struct Partial {
    header: SealedHeader,
    ids: Vec<MsgId>,
    slots: Vec<Option<UpdateMsg>>,
}

impl Partial {
    /// An empty body for `c` (call [`check`] first).
    #[must_use]
    pub fn new(c: CompactBlock) -> Self {
        let slots = vec![None; c.ids.len()];
        Self {
            header: c.header,
            ids: c.ids,
            slots,
        }
    }

    /// Fills slots from messages (the mempool's answer, or a peer's); a message goes to
    /// every slot whose id it hashes to, anything else is ignored. Returns how many slots
    /// were filled.
    pub fn fill(&mut self, msgs: impl IntoIterator<Item = UpdateMsg>) -> usize {
        let mut wanted: HashMap<MsgId, Vec<usize>> = HashMap::new();
        for (i, (id, slot)) in self.ids.iter().zip(&self.slots).enumerate() {
            if slot.is_none() {
                wanted.entry(*id).or_default().push(i);
            }
        }
        let mut filled = 0;
        for m in msgs {
            let Some(at) = wanted.remove(&m.id()) else {
                continue;
            };
            for i in at {
                if let Some(slot) = self.slots.get_mut(i) {
                    *slot = Some(m.clone());
                    filled += 1;
                }
            }
        }
        filled
    }

    /// Ids still missing, in block order, without repeats.
    #[must_use]
    pub fn missing(&self) -> Vec<MsgId> {
        let mut seen = std::collections::HashSet::new();
        self.ids
            .iter()
            .zip(&self.slots)
            .filter(|(id, s)| s.is_none() && seen.insert(**id))
            .map(|(id, _)| *id)
            .collect()
    }

    /// The full block once every slot is filled (the partial block is then spent: its
    /// slots are moved into the block); `None` while anything is missing.
    pub fn take_block(&mut self) -> Option<Block> {
        if self.slots.iter().any(Option::is_none) {
            return None;
        }
        let msgs = std::mem::take(&mut self.slots)
            .into_iter()
            .flatten()
            .collect();
        self.ids.clear();
        Some(Block::new(self.header, msgs))
    }

    /// The block's hash.
    #[must_use]
    pub fn hash(&self) -> BlockHash {
        self.header.hash()
    }
}

/// How long a rebuild waits for a fetch slot of its relayer, looking in the mempool again
/// every [`SLOT_POLL`]: over a long link the relayer's earlier fetches take a round trip
/// or more, and the missing updates are often on their way by gossip meanwhile.
pub const SLOT_WAIT: std::time::Duration = std::time::Duration::from_secs(2);
/// How often a waiting rebuild looks in the mempool again.
const SLOT_POLL: std::time::Duration = std::time::Duration::from_millis(100);

/// Rebuilds the block of a checked compact block: mempool first, then one `GetUpdates` to
/// `peer` for the rest once `peer` has a fetch slot free ([`crate::fetch_slots`]; up to
/// [`SLOT_WAIT`], the mempool checked again meanwhile, and only for
/// [`crate::fetch_slots::MAX_WAITING_PER_PEER`] waiters a peer). A relayer that answers
/// without some of the updates (its tip moved on, or a reorg took the block off its best
/// chain) is asked for the whole block, under the same slot.
///
/// # Errors
/// `Request` when the peer has no fetch slot free in time, does not answer or lacks the
/// block (`Wire` if an answer is malformed); `ServiceStopped` when the mempool is gone.
pub async fn rebuild(
    c: CompactBlock,
    peer: PeerId,
    ctx: &CompactCtx,
    limits: &DecodeLimits,
) -> Result<Block, NodeError> {
    let metrics = &ctx.metrics;
    let mut partial = Partial::new(c);
    let local = ctx.mempool.get_many(partial.missing()).await?;
    partial.fill(local.into_iter().flatten());
    if let Some(block) = partial.take_block() {
        metrics.compact_full_hits.inc();
        return Ok(block);
    }
    // Held until the answer (or the timeout): a relayer that never answers holds at most
    // this many, and this many waiters.
    let slot = match ctx.fetches.try_take(peer) {
        Some(slot) => slot,
        None => {
            let Some(_waiting) = ctx.fetches.try_wait(peer) else {
                metrics.compact_fetches_refused.inc();
                return Err(refused(peer));
            };
            let deadline = tokio::time::Instant::now() + SLOT_WAIT;
            loop {
                tokio::time::sleep(SLOT_POLL).await;
                let local = ctx.mempool.get_many(partial.missing()).await?;
                partial.fill(local.into_iter().flatten());
                if let Some(block) = partial.take_block() {
                    metrics.compact_full_hits.inc();
                    return Ok(block);
                }
                if let Some(slot) = ctx.fetches.try_take(peer) {
                    break slot;
                }
                if tokio::time::Instant::now() >= deadline {
                    metrics.compact_fetches_refused.inc();
                    return Err(refused(peer));
                }
            }
        }
    };
    let missing = partial.missing();
    let bytes = ctx
        .net
        .request(
            peer,
            Request::GetUpdates {
                ids: missing.clone(),
            }
            .encode(),
        )
        .await?;
    let msgs = match Response::decode(&bytes, limits)? {
        Response::Updates(m) => m,
        other => {
            return Err(NodeError::Wire {
                what: "getupdates answer",
                reason: format!("expected Updates, got {}", response_kind(&other)),
            });
        }
    };
    let got = partial.fill(msgs);
    metrics.compact_fetched_updates.add(got as u64);
    if let Some(block) = partial.take_block() {
        return Ok(block);
    }
    let whole = whole_block(partial.hash(), peer, ctx, limits).await;
    drop(slot);
    whole.map_err(|_| NodeError::PeerLacksUpdates {
        peer: peer.to_string(),
        block: partial.hash().to_string(),
        missing: partial.missing().len(),
        asked: missing.len(),
    })
}

fn refused(peer: PeerId) -> NodeError {
    NodeError::Request {
        peer: peer.to_string(),
        reason: format!(
            "{} fetches already outstanding",
            crate::fetch_slots::MAX_FETCHES_PER_PEER
        ),
    }
}

/// The block `hash` from `peer` by `GetBlocks` (the relayer stored it, on whichever branch).
async fn whole_block(
    hash: BlockHash,
    peer: PeerId,
    ctx: &CompactCtx,
    limits: &DecodeLimits,
) -> Result<Block, NodeError> {
    let bytes = ctx
        .net
        .request(peer, Request::GetBlocks { hashes: vec![hash] }.encode())
        .await?;
    match Response::decode(&bytes, limits)? {
        Response::Blocks(bs) => bs
            .into_iter()
            .find(|b| b.header().hash() == hash)
            .ok_or_else(|| NodeError::Request {
                peer: peer.to_string(),
                reason: format!("does not hold block {hash}"),
            }),
        other => Err(NodeError::Wire {
            what: "getblocks answer",
            reason: format!("expected Blocks, got {}", response_kind(&other)),
        }),
    }
}

pub(crate) const fn response_kind(r: &Response) -> &'static str {
    match r {
        Response::Status(_) => "Status",
        Response::Headers(_) => "Headers",
        Response::Blocks(_) => "Blocks",
        Response::Updates(_) => "Updates",
        Response::Error(_) => "Error",
        Response::State(_) => "State",
        Response::Taken => "Taken",
    }
}

/// What became of a gossiped compact block.
#[derive(Debug)]
pub struct GossipOutcome {
    /// The verdict to report to gossipsub.
    pub validation: Validation,
    /// The chain's answer, when the block reached it.
    pub accepted: Option<Accepted>,
    /// Set when the block is an orphan: the block to ask `source` for (sync does).
    pub missing_parent: Option<BlockHash>,
}

impl GossipOutcome {
    const fn verdict(validation: Validation) -> Self {
        Self {
            validation,
            accepted: None,
            missing_parent: None,
        }
    }
}

/// Everything a gossiped compact block needs.
#[derive(Debug, Clone)]
pub struct CompactCtx {
    /// The chain service.
    pub chain: ChainHandle,
    /// The mempool.
    pub mempool: MempoolHandle,
    /// The network client (for `GetUpdates`).
    pub net: NetworkClient,
    /// Counters.
    pub metrics: std::sync::Arc<Metrics>,
    /// Outstanding `GetUpdates` per relayer.
    pub fetches: crate::fetch_slots::FetchSlots,
}

/// Handles one message from the blocks topic end to end: decode, check, skip if known,
/// rebuild, submit. The caller reports `validation` to the network and, for an orphan,
/// tells sync to fetch the missing ancestors from `source`.
pub async fn process_gossip(ctx: &CompactCtx, data: &[u8], source: PeerId) -> GossipOutcome {
    let limits = ctx.chain.genesis().decode_limits();
    let compact = match CompactBlock::decode(data, &limits) {
        Ok(c) => c,
        Err(e) => {
            ctx.metrics.blocks_rejected.count(&e);
            return GossipOutcome::verdict(Validation::Reject);
        }
    };
    if let Err(e) = check(&compact, &limits) {
        if let NodeError::Chain(e) = &e {
            ctx.metrics.blocks_rejected.count(e);
        }
        tracing::debug!(%source, error = %e, "compact block rejected");
        return GossipOutcome::verdict(Validation::Reject);
    }
    // Proof of work at no less than the floor before anything is fetched: without it a
    // peer could make the node spend a request slot and its timeout on free headers.
    if let Err(e) = check_header_claims(ctx.chain.genesis(), &compact.header) {
        ctx.metrics.blocks_rejected.count(&e);
        tracing::debug!(%source, error = %e, "compact block header rejected");
        return GossipOutcome::verdict(Validation::Reject);
    }
    let hash = compact.header.hash();
    match ctx.chain.contains(hash).await {
        Ok(true) => return GossipOutcome::verdict(Validation::Ignore),
        Ok(false) => {}
        Err(_) => return GossipOutcome::verdict(Validation::Ignore),
    }
    let block = match rebuild(compact, source, ctx, &limits).await {
        Ok(b) => b,
        Err(e) => {
            tracing::debug!(%source, block = %hash, error = %e, "compact block not rebuilt");
            // A malformed answer is the relayer's fault and is penalised. A relayer that
            // lacks some of the announced updates is not: an honest node answers from its
            // mempool and its last few blocks, and under load or a fast chain it may no
            // longer hold them (penalising that split honest nodes under a flood).
            let validation = match e {
                NodeError::Wire { .. } | NodeError::WireLimit { .. } => Validation::Reject,
                _ => Validation::Ignore,
            };
            return GossipOutcome::verdict(validation);
        }
    };
    let started = std::time::Instant::now();
    let submitted = ctx.chain.submit_block(block, BlockOrigin::Gossip).await;
    ctx.metrics.validate_seconds.add(started.elapsed());
    let Ok(result) = submitted else {
        return GossipOutcome::verdict(Validation::Ignore);
    };
    outcome_of(&ctx.metrics, result)
}

/// Maps the chain's answer to a gossip verdict (and counts it).
#[must_use]
pub fn outcome_of(
    metrics: &Metrics,
    result: Result<Accepted, swarm_chain::ChainError>,
) -> GossipOutcome {
    match result {
        Ok(accepted) => {
            let (validation, missing_parent) = match &accepted {
                Accepted::NewTip { reorg, .. } => {
                    metrics.blocks_accepted.inc();
                    if reorg.is_some() {
                        metrics.reorgs.inc();
                    }
                    (Validation::Accept, None)
                }
                Accepted::SideChain => {
                    metrics.blocks_accepted.inc();
                    (Validation::Accept, None)
                }
                Accepted::Orphan { missing_parent } => {
                    metrics.blocks_orphaned.inc();
                    (Validation::Ignore, Some(*missing_parent))
                }
                Accepted::Duplicate => (Validation::Ignore, None),
            };
            GossipOutcome {
                validation,
                accepted: Some(accepted),
                missing_parent,
            }
        }
        Err(e) => {
            metrics.blocks_rejected.count(&e);
            let validation = match e.disposition() {
                Disposition::Invalid | Disposition::Mutated => Validation::Reject,
                Disposition::Transient | Disposition::Internal => Validation::Ignore,
            };
            GossipOutcome::verdict(validation)
        }
    }
}
