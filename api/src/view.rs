//! The RPC's JSON, as plain serialisable structs: the node's server fills them from chain
//! types (the `from_*` constructors here) and sends them; clients ([`crate::RpcClient`])
//! decode the same structs; `swarm-cli` shows them, filling them from a data dir's store
//! the same way when no node runs. One definition for both ends, so they cannot drift.
//! Hashes are lowercase hex, work a decimal string, vectors left out (a 35 k-parameter
//! update is not JSON material).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use swarm_chain::blocktree::TipInfo;
use swarm_chain::header::CompactTarget;
use swarm_chain::summary::BodySummary;
use swarm_chain::validate::l2_norm;
use swarm_chain::{
    Block, BlockHash, ChainId, Checked, Genesis, Header, ModelRoot, MsgId, MsgsRoot, SealedHeader,
    UpdateMsg,
};

/// Serialises an f32 as the shortest decimal that reads back as it (`0.66`, not the f64
/// widening `0.6600000262260437`), so JSON output shows what the chain holds.
///
/// # Errors
/// The serializer's.
pub fn f32_short<S: serde::Serializer>(v: &f32, s: S) -> Result<S::Ok, S::Error> {
    let shortest = v
        .to_string()
        .parse::<f64>()
        .unwrap_or_else(|_| f64::from(*v));
    s.serialize_f64(shortest)
}

/// A block named by best-chain height (decimal) or by hash (64 hex characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockId {
    /// Best-chain height.
    Height(u64),
    /// Block hash (any branch).
    Hash(BlockHash),
}

impl FromStr for BlockId {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.len() == 64 {
            return s
                .parse()
                .map(Self::Hash)
                .map_err(|e| format!("block id {s:?}: {e}"));
        }
        s.parse().map(Self::Height).map_err(|_| {
            format!("block id {s:?}: expected a height or a 64-hex-character block hash")
        })
    }
}

impl fmt::Display for BlockId {
    /// What an error says was not found ("block at height 7", "block 00ab...").
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Height(h) => write!(f, "block at height {h}"),
            Self::Hash(h) => write!(f, "block {h}"),
        }
    }
}

impl BlockId {
    /// The path segment the RPC routes take.
    #[must_use]
    pub fn segment(&self) -> String {
        match self {
            Self::Height(h) => h.to_string(),
            Self::Hash(h) => h.to_hex(),
        }
    }
}

/// A block header with its hash (the RPC's header JSON).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HeaderView {
    /// The block hash.
    pub hash: BlockHash,
    /// Header version.
    pub version: u32,
    /// Height (genesis 0).
    pub height: u64,
    /// Parent hash.
    pub parent: BlockHash,
    /// Timestamp, ms since the Unix epoch.
    pub timestamp_ms: u64,
    /// Compact target, 8 hex digits.
    pub target: String,
    /// Merkle root of the message ids.
    pub msgs_root: String,
    /// Root of the model state after the block.
    pub model_root: ModelRoot,
    /// Updates in the body.
    pub update_count: u32,
    /// Encoded body length.
    pub body_bytes: u32,
    /// The key that mined it (hex; zero in genesis).
    pub miner: String,
    /// Proof-of-work nonce.
    pub nonce: u64,
}

impl HeaderView {
    /// The view of a header.
    #[must_use]
    pub fn from_header(h: &SealedHeader) -> Self {
        Self {
            hash: h.hash(),
            version: h.version,
            height: h.height,
            parent: h.parent,
            timestamp_ms: h.timestamp_ms,
            target: format!("{:08x}", h.target.0),
            msgs_root: h.msgs_root.to_hex(),
            model_root: h.model_root,
            update_count: h.update_count,
            body_bytes: h.body_bytes,
            miner: hex::encode(h.miner),
            nonce: h.nonce,
        }
    }

    /// The header this view shows, checked to hash to `hash` (what a client that
    /// re-validates headers, such as `verify`, reads).
    ///
    /// # Errors
    /// A field that does not parse, or fields that hash to another block.
    pub fn to_sealed(&self) -> Result<SealedHeader, String> {
        let target = u32::from_str_radix(&self.target, 16)
            .map_err(|e| format!("target {:?}: {e}", self.target))?;
        let msgs_root = self
            .msgs_root
            .parse::<MsgsRoot>()
            .map_err(|e| format!("msgs_root {:?}: {e}", self.msgs_root))?;
        let mut miner = [0u8; 32];
        hex::decode_to_slice(&self.miner, &mut miner)
            .map_err(|e| format!("miner {:?}: {e}", self.miner))?;
        let sealed = Header {
            version: self.version,
            height: self.height,
            parent: self.parent,
            timestamp_ms: self.timestamp_ms,
            target: CompactTarget(target),
            msgs_root,
            model_root: self.model_root,
            update_count: self.update_count,
            body_bytes: self.body_bytes,
            miner,
            nonce: self.nonce,
        }
        .seal();
        if sealed.hash() != self.hash {
            return Err(format!(
                "the fields hash to {}, the view says {}",
                sealed.hash(),
                self.hash
            ));
        }
        Ok(sealed)
    }
}

/// An update message without its vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MsgView {
    /// Message id.
    pub id: MsgId,
    /// Chain the update is for.
    pub chain_id: ChainId,
    /// Block whose model it was computed on.
    pub base: BlockHash,
    /// The round's pseudonym (ed25519 public key, hex).
    pub pseudonym: String,
    /// Length of the update vector.
    pub params: usize,
    /// sha256 of the update payload.
    pub payload_hash: String,
    /// Environment steps the update used.
    pub samples: u64,
    /// Episodes finished in the round.
    pub episodes: u32,
    /// Their mean return.
    #[serde(serialize_with = "f32_short")]
    pub mean_return: f32,
    /// Their success rate.
    #[serde(serialize_with = "f32_short")]
    pub success_rate: f32,
    /// L2 norm of the update (f64, as the norm rule computes it).
    pub update_norm: f64,
    /// Proof-of-work shares it carries (0 on a chain without a share rule).
    #[serde(default)]
    pub shares: u32,
}

impl MsgView {
    /// The view of a message.
    #[must_use]
    pub fn from_msg(m: &UpdateMsg) -> Self {
        let s = m.stats();
        Self {
            id: m.id(),
            chain_id: m.chain_id(),
            base: m.base(),
            pseudonym: hex::encode(m.pseudonym()),
            params: m.update().len(),
            payload_hash: m.payload_hash().to_hex(),
            samples: m.samples(),
            episodes: s.episodes,
            mean_return: s.mean_return,
            success_rate: s.success_rate,
            update_norm: l2_norm(m.update()),
            shares: u32::try_from(m.shares().len()).unwrap_or(u32::MAX),
        }
    }
}

/// A message and where it was found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FoundMsg {
    /// The message.
    #[serde(flatten)]
    pub msg: MsgView,
    /// The block carrying it (`None`: the node's mempool).
    pub block: Option<BlockHash>,
}

/// A block: header, best-chain flag, messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockView {
    /// The header.
    pub header: HeaderView,
    /// Whether the block is on the best chain.
    pub best_chain: bool,
    /// Its messages, in block order.
    pub msgs: Vec<MsgView>,
    /// On a chain that weighs by shares, the block's total weight: its updates' shares on
    /// its parent or grandparent (what the state rule counts, and what scales the step
    /// bound under `limits.shares.step_weight`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<u64>,
}

impl BlockView {
    /// The view of a block.
    #[must_use]
    pub fn from_block(b: &Block<Checked>, best_chain: bool) -> Self {
        let height = b.header().height;
        let weighed = b.msgs().iter().any(|m| !m.shares().is_empty());
        let weight = weighed.then(|| {
            b.msgs()
                .iter()
                .map(|m| swarm_chain::share::counted_shares(m, height))
                .sum()
        });
        Self {
            header: HeaderView::from_header(b.header()),
            best_chain,
            msgs: b.msgs().iter().map(MsgView::from_msg).collect(),
            weight,
        }
    }
}

/// One block's line of the learning curve the chain records: what its updates report
/// about the rounds that produced them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockSummary {
    /// Height.
    pub height: u64,
    /// Hash.
    pub hash: BlockHash,
    /// Timestamp, ms since the Unix epoch.
    pub timestamp_ms: u64,
    /// Updates in the block.
    pub updates: u32,
    /// Environment steps of those updates.
    pub env_steps: u64,
    /// Episodes those rounds finished.
    pub episodes: u64,
    /// Mean return over those episodes (each update weighted by its episode count, so a
    /// round that finished more episodes counts more); `None` if no episode finished.
    pub mean_return: Option<f64>,
    /// Success rate over those episodes (weighted the same way).
    pub success_rate: Option<f64>,
}

impl BlockSummary {
    /// The summary of a block.
    #[must_use]
    pub fn from_block(b: &Block<Checked>) -> Self {
        Self::from_parts(b.header(), &BodySummary::of(b))
    }

    /// The summary from a header and its body's stored sums (all a pruned block keeps).
    #[must_use]
    pub fn from_parts(h: &SealedHeader, s: &BodySummary) -> Self {
        Self {
            height: h.height,
            hash: h.hash(),
            timestamp_ms: h.timestamp_ms,
            updates: h.update_count,
            env_steps: s.env_steps,
            episodes: s.episodes,
            mean_return: s.mean_return(),
            success_rate: s.success_rate(),
        }
    }
}

/// Mempool counts of a running node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MempoolView {
    /// Messages held.
    pub count: u64,
    /// Their bytes.
    pub bytes: u64,
    /// How many a child of the tip may carry.
    pub for_tip: u64,
}

/// The node's last round (gauges; `None` before the first round reports).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LastRound {
    /// Mean return of the round's episodes.
    pub mean_return: Option<f64>,
    /// Their success rate.
    pub success_rate: Option<f64>,
    /// Seconds training.
    pub train_seconds: Option<f64>,
    /// Seconds waiting for updates.
    pub wait_seconds: Option<f64>,
    /// Seconds mining.
    pub mine_seconds: Option<f64>,
    /// Seconds validating.
    pub validate_seconds: Option<f64>,
}

/// What only a running node knows (absent when reading a data dir).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Live {
    /// Connected peers.
    pub peers: u64,
    /// Mempool counts.
    pub mempool: MempoolView,
    /// Rounds trained.
    pub rounds: u64,
    /// Hashes per second.
    pub hash_rate: Option<f64>,
    /// The last round.
    pub last_round: LastRound,
    /// Blocks this node mined since it started.
    #[serde(default)]
    pub blocks_mined: u64,
    /// This node's updates found in best-chain blocks since it started.
    #[serde(default)]
    pub own_updates_included: u64,
    /// The best tip's height when the node started: the blocks above it are the ones its
    /// `own_updates_included` can be a share of.
    #[serde(default)]
    pub start_height: u64,
    /// Differential privacy of the node's updates (`None`: it publishes them as trained).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub privacy: Option<PrivacyView>,
}

/// What a node's published updates have spent of its privacy (user-level DP: the node is
/// the user, each update one Gaussian release; see swarm-worker's `privacy`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrivacyView {
    /// Epsilon at `delta` over every update the node has published (Renyi-DP accountant).
    pub epsilon: f64,
    /// The delta epsilon is stated at.
    pub delta: f64,
    /// Updates published under the mechanism.
    pub releases: u64,
    /// The L2 norm each update is clipped to.
    pub clip: f64,
    /// Noise standard deviation over `clip`.
    pub noise_multiplier: f64,
    /// The epsilon the node stops publishing at, if any.
    pub epsilon_budget: Option<f64>,
    /// Whether one more update would pass the budget (the node no longer contributes).
    pub budget_spent: bool,
}

/// One round of the node's own worker, as `/rounds` lists them (the node keeps its last
/// [`RECENT_ROUNDS`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundPoint {
    /// The round's number (1 = the first since the node started).
    pub round: u64,
    /// The best tip's height when the round ended.
    pub height: u64,
    /// Episodes the round finished.
    pub episodes: u32,
    /// Their mean return.
    pub mean_return: f64,
    /// Their success rate.
    pub success_rate: f64,
    /// When the round ended, ms since the Unix epoch.
    pub time_ms: u64,
}

/// How many of its last rounds a node lists at `/rounds`: about an hour of 1-2 s rounds,
/// 100 KB of JSON.
pub const RECENT_ROUNDS: usize = 2048;

/// Where a chain stands: what a running node and a data dir both know.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainStatus {
    /// The chain id (genesis hash).
    pub chain_id: ChainId,
    /// Genesis' chain name.
    pub chain_name: String,
    /// The genesis block hash.
    pub genesis: BlockHash,
    /// Best tip.
    pub tip: BlockHash,
    /// Its height.
    pub height: u64,
    /// Cumulative work through it (decimal).
    pub total_work: String,
    /// Model root after it.
    pub model_root: ModelRoot,
    /// The lowest height whose model state the node can still rebuild: below it a pruned
    /// node keeps headers and summaries only (0: every height).
    #[serde(default)]
    pub anchor: u64,
}

impl ChainStatus {
    /// The status of the chain of `genesis` at best tip `tip`, with prune anchor `anchor`.
    #[must_use]
    pub fn of(genesis: &Genesis, tip: &TipInfo, anchor: u64) -> Self {
        Self {
            chain_id: genesis.chain_id(),
            chain_name: genesis.config().chain_name.clone(),
            genesis: genesis.header().hash(),
            tip: tip.hash,
            height: tip.height,
            total_work: tip.work.to_string(),
            model_root: tip.model_root,
            anchor,
        }
    }
}

/// Chain status, as `swarm-cli status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Where the chain stands.
    #[serde(flatten)]
    pub chain: ChainStatus,
    /// A running node's live figures (`None` from a data dir).
    pub live: Option<Live>,
}

/// `/status` as the node sends it: the chain fields and the live figures side by side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusView {
    /// Where the chain stands.
    #[serde(flatten)]
    pub chain: ChainStatus,
    /// Peers, mempool, rounds.
    #[serde(flatten)]
    pub live: Live,
}

impl From<StatusView> for Status {
    fn from(s: StatusView) -> Self {
        Self {
            chain: s.chain,
            live: Some(s.live),
        }
    }
}

/// `/mempool`: counts and the ids a child of the tip may carry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MempoolIds {
    /// The tip the pool follows.
    pub tip: BlockHash,
    /// Messages held.
    pub count: u64,
    /// Their bytes.
    pub bytes: u64,
    /// How many a child of the tip may carry.
    pub for_tip: u64,
    /// Their ids.
    pub ids_on_tip: Vec<MsgId>,
}

/// One connected peer (`/peers`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerView {
    /// Its libp2p peer id.
    pub peer: String,
    /// Remote addresses of its open connections (multiaddrs).
    pub addresses: Vec<String>,
    /// Whether the node dialled its first connection.
    pub outbound: bool,
    /// Its gossipsub score, when it has one.
    pub score: Option<f64>,
}

/// `/model/{id}/summary`: statistics of a block's global model (in f64, so the summary
/// itself is exact enough to compare models by eye).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSummary {
    /// Parameter count.
    pub param_count: usize,
    /// L2 norm.
    pub l2_norm: f64,
    /// Mean value (0 for no values).
    pub mean: f64,
    /// Smallest value (0 for no values).
    pub min: f64,
    /// Largest value (0 for no values).
    pub max: f64,
    /// The block the model is after.
    pub block: BlockHash,
    /// Its model root.
    pub model_root: ModelRoot,
}

impl ParamSummary {
    /// The summary of `params`, the model after `block` with root `model_root`.
    #[must_use]
    pub fn of(params: &[f32], block: BlockHash, model_root: ModelRoot) -> Self {
        let n = params.len();
        let (mut sum, mut sq) = (0.0f64, 0.0f64);
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for &p in params {
            let p = f64::from(p);
            sum += p;
            sq += p * p;
            min = min.min(p);
            max = max.max(p);
        }
        #[allow(
            clippy::cast_precision_loss,
            reason = "parameter counts are far below 2^52"
        )]
        let mean = if n == 0 { 0.0 } else { sum / n as f64 };
        Self {
            param_count: n,
            l2_norm: sq.sqrt(),
            mean,
            min: if n == 0 { 0.0 } else { min },
            max: if n == 0 { 0.0 } else { max },
            block,
            model_root,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct W(#[serde(serialize_with = "f32_short")] f32);

    #[test]
    fn f32_prints_shortest_and_reads_back() {
        for v in [0.66f32, 1.0 / 3.0, -2.5e-7, 26.368] {
            let text = serde_json::to_string(&W(v)).unwrap();
            assert_eq!(serde_json::from_str::<f32>(&text).unwrap(), v);
        }
        assert_eq!(serde_json::to_string(&W(0.66)).unwrap(), "0.66");
    }

    #[test]
    fn block_ids() {
        assert_eq!("17".parse::<BlockId>().unwrap(), BlockId::Height(17));
        let h = "0f".repeat(32);
        assert_eq!(
            h.parse::<BlockId>().unwrap(),
            BlockId::Hash(h.parse().unwrap())
        );
        assert!("-1".parse::<BlockId>().unwrap_err().contains("64-hex"));
        assert!("zz".repeat(32).parse::<BlockId>().is_err());
        assert_eq!(BlockId::Height(3).to_string(), "block at height 3");
    }
}
