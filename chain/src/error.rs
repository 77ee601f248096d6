//! The one error type of the chain crate. Every rule failure is its own variant; mismatch
//! variants carry what was got and what was expected.

/// Everything that can go wrong in `swarm-chain`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ChainError {
    // -- encoding, types, genesis, validation rules (validate.rs and friends)
    // Encoding (encode.rs, header.rs, update.rs, block.rs). Decode failures never say a
    // header is invalid: the bytes are only this copy (disposition `Mutated`).
    /// The input ended before a field did.
    #[error("unexpected end of input: needed {needed} more bytes, {remaining} remain")]
    UnexpectedEnd {
        /// Bytes the next field needs.
        needed: usize,
        /// Bytes left.
        remaining: usize,
    },
    /// Bytes left over after a complete value.
    #[error("{got} trailing bytes after a complete value, expected none")]
    TrailingBytes {
        /// Number of extra bytes.
        got: usize,
    },
    /// An encoded header is not exactly 168 bytes.
    #[error("header is {got} bytes, expected {expected}")]
    HeaderLength {
        /// Its length.
        got: usize,
        /// `HEADER_LEN`.
        expected: usize,
    },
    /// Unknown header version.
    #[error("header version {got}, expected {expected}")]
    HeaderVersion {
        /// The header's version.
        got: u32,
        /// The version this code speaks.
        expected: u32,
    },
    /// An encoded update vector's length prefix differs from genesis `param_count`
    /// (rejected before allocating).
    #[error("encoded update has {got} values, expected param_count = {expected}")]
    EncodedUpdateLength {
        /// The length prefix.
        got: u32,
        /// Genesis `param_count`.
        expected: u32,
    },
    /// A pseudonym's bytes are not the canonical encoding of an ed25519 point.
    #[error("pseudonym {pseudonym} is not a canonical ed25519 point encoding")]
    NonCanonicalPseudonym {
        /// The pseudonym, hex.
        pseudonym: String,
    },
    /// An encoded update message is larger than genesis `max_msg_bytes`.
    #[error("update message is {got} bytes, expected at most {max}")]
    MsgTooLarge {
        /// Its size (or the size `param_count` implies).
        got: u64,
        /// Genesis `max_msg_bytes`.
        max: u64,
    },
    /// A received block encoding is larger than genesis `max_block_bytes`.
    #[error("encoded block is {got} bytes, expected at most {max}")]
    EncodedBlockTooLarge {
        /// Bytes received.
        got: u64,
        /// Genesis `max_block_bytes`.
        max: u64,
    },
    /// An encoded message's share count exceeds genesis `limits.shares.max_per_update`
    /// (0 without a share rule), before anything is allocated for the shares.
    #[error("encoded update carries {got} shares, expected at most {max}")]
    EncodedTooManyShares {
        /// The count prefix.
        got: u32,
        /// The genesis cap.
        max: u32,
    },
    /// An `int8` payload's scale is negative (sign bit set), infinite or NaN.
    #[error("encoded update's scale {chunk} has bits {bits:#010x}, expected a finite f32 >= +0.0")]
    EncodedScale {
        /// Chunk index.
        chunk: u64,
        /// The scale's bit pattern.
        bits: u32,
    },
    /// An `int8` payload holds the byte -128 (the range is -127..=127).
    #[error("encoded update's value {index} is -128, expected -127..=127")]
    EncodedQuant {
        /// Value index.
        index: u64,
    },
    /// A top-k payload's index is not above the previous one, or not below `param_count`.
    #[error(
        "encoded update's kept index {position} is {index}, expected ascending and below param_count"
    )]
    EncodedIndex {
        /// Position in the index list.
        position: u64,
        /// The index.
        index: u32,
    },
    /// A message's payload is in another codec than genesis `codec` (only a locally built
    /// message can be: decoding reads the genesis codec).
    #[error("update {index} is encoded as {got}, expected the genesis codec {expected}")]
    WrongCodec {
        /// Position of the update in block order.
        index: usize,
        /// The message's codec.
        got: String,
        /// Genesis `codec`.
        expected: String,
    },
    /// An encoded body's count prefix exceeds genesis `max_updates` (before allocating).
    #[error("encoded body claims {got} updates, expected at most {max}")]
    EncodedTooManyUpdates {
        /// The count prefix.
        got: u32,
        /// Genesis `max_updates`.
        max: u32,
    },

    // Validation rules (validate.rs), DESIGN.md §3 order.
    /// The header commits to a block larger than genesis `max_block_bytes`.
    #[error("block size {got} bytes (header + body_bytes), expected at most {max}")]
    BlockTooLarge {
        /// `HEADER_LEN + body_bytes`.
        got: u64,
        /// Genesis `max_block_bytes`.
        max: u64,
    },
    /// `sha256d(header) > target`.
    #[error("block hash {hash} is above target {target}")]
    BadProofOfWork {
        /// The block's hash.
        hash: crate::hash::BlockHash,
        /// The header's compact target.
        target: swarm_consensus::CompactTarget,
    },
    /// The header's target is not the difficulty rule's output for the parent.
    #[error("target {got}, expected {expected}")]
    WrongTarget {
        /// The header's compact target.
        got: swarm_consensus::CompactTarget,
        /// The difficulty rule's output.
        expected: swarm_consensus::CompactTarget,
    },
    /// Timestamp not after the median of the last 11 blocks.
    #[error("timestamp {got} ms, expected more than the median time past {median} ms")]
    TimestampTooOld {
        /// The header's timestamp.
        got: u64,
        /// Median of the parent and its up to 10 ancestors.
        median: u64,
    },
    /// Timestamp beyond local time plus the genesis drift (may become valid later).
    #[error("timestamp {got} ms, expected at most now + drift = {max} ms")]
    TimestampTooFarAhead {
        /// The header's timestamp.
        got: u64,
        /// `now_ms + max_future_drift_ms`.
        max: u64,
    },
    /// Height is not the parent's plus one.
    #[error("height {got}, expected {expected}")]
    WrongHeight {
        /// The header's height.
        got: u64,
        /// Parent height + 1.
        expected: u64,
    },
    /// The parent is not known (may become valid once it arrives).
    #[error("unknown parent {parent}")]
    UnknownParent {
        /// The header's parent hash.
        parent: crate::hash::BlockHash,
    },
    /// The body's Merkle root differs from the header's.
    #[error("msgs_root of the body is {got}, header commits to {expected}")]
    MsgsRootMismatch {
        /// Root computed from the body.
        got: crate::hash::MsgsRoot,
        /// The header's `msgs_root`.
        expected: crate::hash::MsgsRoot,
    },
    /// The body's message count differs from the header's `update_count`.
    #[error("body has {got} updates, header commits to {expected}")]
    UpdateCountMismatch {
        /// Messages in the body.
        got: u64,
        /// The header's `update_count`.
        expected: u32,
    },
    /// The body's encoded length differs from the header's `body_bytes`.
    #[error("body encodes to {got} bytes, header commits to {expected}")]
    BodyBytesMismatch {
        /// Encoded body length.
        got: u64,
        /// The header's `body_bytes`.
        expected: u32,
    },
    /// Fewer updates than genesis `min_updates`.
    #[error("block has {got} updates, expected at least {min}")]
    TooFewUpdates {
        /// Update count.
        got: u64,
        /// Genesis `min_updates`.
        min: u32,
    },
    /// More updates than genesis `max_updates`.
    #[error("block has {got} updates, expected at most {max}")]
    TooManyUpdates {
        /// Update count.
        got: u64,
        /// Genesis `max_updates`.
        max: u32,
    },
    /// The same message twice in one block.
    #[error("message {id} appears twice, expected each message once")]
    DuplicateMsg {
        /// The repeated id.
        id: crate::hash::MsgId,
    },
    /// The same pseudonym signs two messages of one block.
    #[error("pseudonym {pseudonym} signs two messages, expected one message per pseudonym")]
    DuplicatePseudonym {
        /// The repeated pseudonym, hex.
        pseudonym: String,
    },
    /// Rule 6b: the message is already in a block after its base, up to the parent.
    #[error(
        "update {index} ({id}) is already in block {block} after its base, expected a new message"
    )]
    MsgAlreadyInChain {
        /// Position in block order.
        index: usize,
        /// The replayed message.
        id: crate::hash::MsgId,
        /// The block on the path that holds it.
        block: crate::hash::BlockHash,
    },
    /// Rule 6b: the pseudonym already signed a message in a block after this message's
    /// base, up to the parent (pseudonyms are single use).
    #[error(
        "update {index} reuses pseudonym {pseudonym} from block {block}, expected a new pseudonym"
    )]
    PseudonymAlreadyInChain {
        /// Position in block order.
        index: usize,
        /// The reused pseudonym, hex.
        pseudonym: String,
        /// The block on the path that used it.
        block: crate::hash::BlockHash,
    },
    /// A message is for another chain.
    #[error("update {index} is for chain {got}, expected {expected}")]
    WrongChainId {
        /// Position in block order.
        index: usize,
        /// The message's chain id.
        got: crate::hash::ChainId,
        /// This chain's id.
        expected: crate::hash::ChainId,
    },
    /// A message's base is neither the parent nor an ancestor within the staleness bound.
    #[error(
        "update {index} is based on {got}, expected the parent {parent} or one of its \
         {staleness} nearest ancestors"
    )]
    StaleBase {
        /// Position in block order.
        index: usize,
        /// The message's base.
        got: crate::hash::BlockHash,
        /// The block's parent.
        parent: crate::hash::BlockHash,
        /// Genesis `staleness_blocks`.
        staleness: u32,
    },
    /// `verify_strict` rejected a message's signature.
    #[error("bad signature on message {id}")]
    BadSignature {
        /// The message.
        id: crate::hash::MsgId,
    },
    /// A NaN or infinite value in an update.
    #[error("update {index} has non-finite value {value} at position {position}, expected finite")]
    NonFiniteUpdate {
        /// Position of the update in block order.
        index: usize,
        /// Position of the value in the vector.
        position: usize,
        /// The value.
        value: f32,
    },
    /// An update's L2 norm (computed in f64) exceeds genesis `max_update_norm`.
    #[error("update {index} has L2 norm {got}, expected at most {max}")]
    NormTooLarge {
        /// Position in block order.
        index: usize,
        /// Its norm.
        got: f64,
        /// Genesis `max_update_norm`.
        max: f64,
    },
    /// An update is longer than genesis `max_norm_to_median` times the median norm of
    /// the block's updates (rule 6c).
    #[error(
        "update {index} has L2 norm {got}, expected at most {max} (a multiple of the block's median norm)"
    )]
    NormOutlier {
        /// Position in block order.
        index: usize,
        /// Its norm.
        got: f64,
        /// `max_norm_to_median * median norm`.
        max: f64,
    },
    /// An update carries more shares than genesis allows (`max_per_update`, or 0 on a
    /// chain that weighs no shares).
    #[error("update {index} carries {got} shares, expected at most {max}")]
    TooManyShares {
        /// Position in block order.
        index: usize,
        /// Shares carried.
        got: u64,
        /// The genesis cap.
        max: u32,
    },
    /// On a chain that weighs updates by shares, an update carries none (weight 0).
    #[error("update {index} carries no proof-of-work share, expected at least 1")]
    NoShares {
        /// Position in block order.
        index: usize,
    },
    /// A share is not a header on the update's base.
    #[error("update {index} share {share} has parent {got}, expected the update's base {expected}")]
    ShareParent {
        /// Position in block order.
        index: usize,
        /// Position in the update's shares.
        share: usize,
        /// The share's parent.
        got: crate::hash::BlockHash,
        /// The update's base.
        expected: crate::hash::BlockHash,
    },
    /// A share's height is not its parent's height + 1.
    #[error("update {index} share {share} has height {got}, expected {expected}")]
    ShareHeight {
        /// Position in block order.
        index: usize,
        /// Position in the update's shares.
        share: usize,
        /// The share's height.
        got: u64,
        /// Its parent's height + 1.
        expected: u64,
    },
    /// None of an update's shares is on the block's parent or grandparent, so it would
    /// weigh nothing in a block at this height.
    #[error("update {index} has no share on a parent of a block at height {height}")]
    SharesTooOld {
        /// Position in block order.
        index: usize,
        /// The block's height.
        height: u64,
    },
    /// A share was mined for another key than the update's pseudonym.
    #[error("update {index} share {share} names another miner than the update's pseudonym")]
    ShareMiner {
        /// Position in block order.
        index: usize,
        /// Position in the update's shares.
        share: usize,
    },
    /// A share's hash does not meet the share target of the update's base.
    #[error("update {index} share {share} has hash {hash} above the share target")]
    ShareAboveTarget {
        /// Position in block order.
        index: usize,
        /// Position in the update's shares.
        share: usize,
        /// The share's hash.
        hash: crate::hash::BlockHash,
    },
    /// Shares are not in strictly ascending hash order (a repeated share, or a
    /// non-canonical order).
    #[error("update {index} share {share} does not hash above the share before it")]
    ShareOrder {
        /// Position in block order.
        index: usize,
        /// Position in the update's shares.
        share: usize,
    },
    /// An update claims more env steps than genesis `max_samples` allows.
    #[error("update {index} claims {got} samples, expected at most {max}")]
    TooManySamples {
        /// Position in block order.
        index: usize,
        /// The claimed `samples`.
        got: u64,
        /// Genesis `max_samples`.
        max: u64,
    },
    /// A message's round statistics are out of range.
    #[error("update {index} has {field} = {got}, expected {expected}")]
    BadStats {
        /// Position in block order.
        index: usize,
        /// `mean_return` or `success_rate`.
        field: &'static str,
        /// The value.
        got: f32,
        /// The allowed range, as text.
        expected: &'static str,
    },
    /// The header's model_root is not the root of the state the block implies.
    #[error("model_root after applying the block is {got}, header commits to {expected}")]
    ModelRootMismatch {
        /// Root of `apply(parent_state, aggregate(updates))`.
        got: crate::hash::ModelRoot,
        /// The header's `model_root`.
        expected: crate::hash::ModelRoot,
    },
    /// Another rule of `swarm-consensus` failed (an invalid compact target, for one).
    #[error(transparent)]
    Consensus(#[from] swarm_consensus::ConsensusError),
    /// A block in the staleness window is known but its body is not (a local store
    /// problem: rule 6b cannot be checked).
    #[error("no body stored for block {block}")]
    MissingBody {
        /// The block whose body is missing.
        block: crate::hash::BlockHash,
    },
    /// The block's branch leaves the best chain below this node's prune floor: the states
    /// and bodies it would need are deleted, so it can be neither validated nor reorged to.
    /// Says nothing about the block (an archival node may accept it).
    #[error("block at height {height} is below the prune anchor {anchor}")]
    Pruned {
        /// Height of the block whose state or body is gone.
        height: u64,
        /// The lowest height whose state this node can still rebuild.
        anchor: u64,
    },
    /// The parent's header is known but its model state is not (a local store problem).
    #[error("no model state stored for block {block}")]
    MissingState {
        /// The block whose state is missing.
        block: crate::hash::BlockHash,
    },

    // Genesis (genesis.rs).
    /// genesis.json could not be read.
    #[error("cannot read genesis file {path}: {source}")]
    GenesisIo {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// genesis.json does not parse into the config (unknown field, wrong type, ...).
    #[error("genesis field `{field}`: {problem}")]
    GenesisParse {
        /// Path of the field, e.g. `limits.max_updates`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A genesis value is out of range.
    #[error("genesis field `{field}` = {got}, expected {expected}")]
    GenesisField {
        /// Path of the field.
        field: &'static str,
        /// Its value, as text.
        got: String,
        /// The allowed range, as text.
        expected: String,
    },
    /// The initial parameter vector has the wrong length.
    #[error("initial parameters have {got} values, expected model.param_count = {expected}")]
    GenesisParamCount {
        /// Length of the vector the node passed.
        got: usize,
        /// Genesis `model.param_count`.
        expected: u32,
    },
    /// The initial state's root differs from genesis `model.model_root`.
    #[error("initial model_root is {got}, genesis `model.model_root` expects {expected}")]
    GenesisModelRoot {
        /// Root of the state built from the given parameters.
        got: crate::hash::ModelRoot,
        /// The config's check value.
        expected: crate::hash::ModelRoot,
    },

    // -- aggregation, state, store, fork choice (aggregate.rs, state.rs, store.rs, blocktree.rs)
    /// An aggregation was asked to combine zero updates.
    #[error("aggregation needs at least one update, got none")]
    NoUpdates,
    /// An update's vector length differs from the model's.
    #[error("update {index} has {got} values, expected {expected}")]
    UpdateLength {
        /// Position of the update in block order.
        index: usize,
        /// Its length.
        got: usize,
        /// The model's parameter count.
        expected: usize,
    },
    /// The aggregation rule needs more updates than the block has (trimmed_mean needs
    /// `2k + 1`, krum `2f + 3`).
    #[error("aggregation rule {rule} needs at least {expected} updates, got {got}")]
    TooFewForRule {
        /// The rule, as text.
        rule: String,
        /// Updates given.
        got: usize,
        /// Updates the rule needs.
        expected: usize,
    },
    /// `weighted_mean` over updates whose sample counts sum to zero or overflow u64.
    #[error("weighted_mean: sample counts sum to {got}, expected a total in 1..=u64::MAX")]
    BadSampleTotal {
        /// The sum (saturated at u64::MAX on overflow).
        got: u64,
    },
    /// Share weights that sum to zero or to 2^24 or more (beyond exact f32 integers).
    #[error("update weights sum to zero or to 2^24 or more")]
    BadWeightTotal,
    /// Under `limits.lag_weights`, an update whose base is unknown or lies beyond the
    /// staleness window (rule 6b rejects such a block first; this guards the weight rule).
    #[error(
        "update {index} is based on {base}, expected a base at most {staleness} blocks behind the parent"
    )]
    LagOutsideWindow {
        /// Position in block order.
        index: usize,
        /// The message's base.
        base: crate::hash::BlockHash,
        /// Genesis `staleness_blocks`.
        staleness: u32,
    },
    /// Weights other than 1 given to a rule not defined for them.
    #[error("aggregation {rule} is not defined for share weights")]
    UnweightedRule {
        /// The rule, as text.
        rule: String,
    },
    /// A server optimizer or aggregation parameter is out of range.
    #[error("{field} = {got}, expected {expected}")]
    BadParameter {
        /// The parameter's name.
        field: &'static str,
        /// Its value, as text.
        got: String,
        /// The allowed range, as text.
        expected: &'static str,
    },
    /// Applying the aggregate produced a NaN or infinite value (the block is invalid).
    #[error("model state is not finite after the update: {what}[{index}] = {value}")]
    NonFiniteState {
        /// Which vector (`params`, `adam.m`, `adam.v`, `adam.beta_pow`, `momentum.u`).
        what: &'static str,
        /// Index of the first bad value.
        index: usize,
        /// The value.
        value: f32,
    },
    /// The optimizer state's kind does not match the genesis server optimizer.
    #[error("optimizer state is {got}, expected {expected}")]
    OptimizerMismatch {
        /// The state's kind.
        got: &'static str,
        /// What the server optimizer needs.
        expected: &'static str,
    },
    /// The aggregate's length differs from the model's.
    #[error("aggregate has {got} values, expected {expected}")]
    AggregateLength {
        /// Its length.
        got: usize,
        /// The model's parameter count.
        expected: usize,
    },
    /// Stored model state bytes do not decode.
    #[error("bad model state encoding: {0}")]
    StateEncoding(String),
    /// The database failed (I/O, corruption detected by redb, ...).
    #[error("block store: {0}")]
    Store(#[from] redb::Error),
    /// A file-system operation on the data directory failed.
    #[error("block store: {0}")]
    StoreIo(String),
    /// A snapshot to start a chain from is not one (no headers, bodies that are not the
    /// window's, a state of the wrong size) or the store is not empty.
    #[error("snapshot: {0}")]
    Snapshot(String),
    /// The store's contents are inconsistent (a record of the wrong size, a missing tip).
    #[error("block store is corrupt: {0}")]
    StoreCorrupt(String),
    /// The data directory holds another chain.
    #[error("the store belongs to genesis {got}, expected genesis {expected}")]
    WrongGenesis {
        /// Genesis hash recorded in the store.
        got: crate::hash::BlockHash,
        /// Genesis hash of the loaded genesis.json.
        expected: crate::hash::BlockHash,
    },
    /// The block's header hash was marked invalid earlier.
    #[error("block {hash} was marked invalid earlier: {reason}")]
    KnownInvalid {
        /// The block.
        hash: crate::hash::BlockHash,
        /// The recorded reason.
        reason: String,
    },
    /// The block descends from a block marked invalid.
    #[error("block {hash} descends from invalid block {ancestor}")]
    InvalidAncestor {
        /// The block.
        hash: crate::hash::BlockHash,
        /// Its invalid ancestor (its parent).
        ancestor: crate::hash::BlockHash,
    },
}

/// What a failure says about the block it came from (how the node should treat the hash).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Disposition {
    /// The header commits to something that breaks a rule: mark the hash invalid forever.
    Invalid,
    /// This copy's body does not match what its header commits to (or does not decode):
    /// drop the copy and never mark the header hash invalid, because the honest block with
    /// the same header may still arrive (Bitcoin CVE-2012-2459).
    Mutated,
    /// May become valid later (future timestamp, unknown parent): keep or retry.
    Transient,
    /// A local failure (store, configuration): says nothing about the block.
    Internal,
}

impl ChainError {
    /// Classifies the error for the node's invalid-block bookkeeping.
    ///
    /// Every variant is listed, with no catch-all: a new rule does not compile until it is
    /// given a disposition.
    #[must_use]
    pub fn disposition(&self) -> Disposition {
        use Disposition::{Internal, Invalid, Mutated, Transient};
        match self {
            // This copy's bytes do not decode, or its body is not the one the header
            // commits to.
            Self::UnexpectedEnd { .. }
            | Self::TrailingBytes { .. }
            | Self::HeaderLength { .. }
            | Self::EncodedUpdateLength { .. }
            | Self::NonCanonicalPseudonym { .. }
            | Self::MsgTooLarge { .. }
            | Self::EncodedBlockTooLarge { .. }
            | Self::EncodedTooManyUpdates { .. }
            | Self::EncodedTooManyShares { .. }
            | Self::EncodedScale { .. }
            | Self::EncodedQuant { .. }
            | Self::EncodedIndex { .. }
            | Self::MsgsRootMismatch { .. }
            | Self::UpdateCountMismatch { .. }
            | Self::BodyBytesMismatch { .. } => Mutated,
            Self::TimestampTooFarAhead { .. } | Self::UnknownParent { .. } => Transient,
            Self::Consensus(e) => consensus_disposition(e),
            Self::HeaderVersion { .. }
            | Self::BlockTooLarge { .. }
            | Self::BadProofOfWork { .. }
            | Self::WrongTarget { .. }
            | Self::TimestampTooOld { .. }
            | Self::WrongHeight { .. }
            | Self::TooFewUpdates { .. }
            | Self::TooManyUpdates { .. }
            | Self::DuplicateMsg { .. }
            | Self::DuplicatePseudonym { .. }
            | Self::MsgAlreadyInChain { .. }
            | Self::PseudonymAlreadyInChain { .. }
            | Self::WrongChainId { .. }
            | Self::StaleBase { .. }
            | Self::BadSignature { .. }
            | Self::NonFiniteUpdate { .. }
            | Self::WrongCodec { .. }
            | Self::NormTooLarge { .. }
            | Self::NormOutlier { .. }
            | Self::TooManySamples { .. }
            | Self::TooManyShares { .. }
            | Self::NoShares { .. }
            | Self::ShareParent { .. }
            | Self::ShareHeight { .. }
            | Self::SharesTooOld { .. }
            | Self::ShareMiner { .. }
            | Self::ShareAboveTarget { .. }
            | Self::ShareOrder { .. }
            | Self::BadStats { .. }
            | Self::ModelRootMismatch { .. }
            // Aggregation/state failures on a block's (already checked) updates.
            | Self::NoUpdates
            | Self::UpdateLength { .. }
            | Self::TooFewForRule { .. }
            | Self::BadSampleTotal { .. }
            | Self::BadWeightTotal
            | Self::LagOutsideWindow { .. }
            | Self::UnweightedRule { .. }
            | Self::NonFiniteState { .. }
            | Self::AggregateLength { .. }
            | Self::KnownInvalid { .. }
            | Self::InvalidAncestor { .. } => Invalid,
            // Local: the store, genesis and configuration say nothing about the block.
            Self::MissingBody { .. }
            | Self::Pruned { .. }
            | Self::MissingState { .. }
            | Self::GenesisIo { .. }
            | Self::GenesisParse { .. }
            | Self::GenesisField { .. }
            | Self::GenesisParamCount { .. }
            | Self::GenesisModelRoot { .. }
            | Self::BadParameter { .. }
            | Self::OptimizerMismatch { .. }
            | Self::StateEncoding(_)
            | Self::Store(_)
            | Self::StoreIo(_)
            | Self::StoreCorrupt(_)
            | Self::Snapshot(_)
            | Self::WrongGenesis { .. } => Internal,
        }
    }
}

/// The disposition of a `swarm-consensus` failure, every variant listed (see
/// [`ChainError::disposition`]); transient exactly where
/// [`swarm_consensus::ConsensusError::is_transient`] says so.
fn consensus_disposition(e: &swarm_consensus::ConsensusError) -> Disposition {
    use swarm_consensus::ConsensusError as C;
    match e {
        // The header's own target, proof of work or timestamp breaks a rule.
        C::CompactNegative { .. }
        | C::CompactOverflow { .. }
        | C::CompactZero { .. }
        | C::CompactNonCanonical { .. }
        | C::TargetZero
        | C::PowAboveTarget { .. }
        | C::TargetMismatch { .. }
        | C::TimestampTooOld { .. } => Disposition::Invalid,
        C::TimestampTooFarInFuture { .. } => Disposition::Transient,
        // Bytes that are not a header: this copy only, as `ChainError::HeaderLength`.
        C::HeaderLength { .. } => Disposition::Mutated,
        // Genesis difficulty parameters: local configuration, not the block.
        C::ZeroDifficultyParam { .. }
        | C::InvalidPowLimit { .. }
        | C::AnchorAbovePowLimit { .. } => Disposition::Internal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hash::{BlockHash, ChainId, ModelRoot, MsgId, MsgsRoot};
    use swarm_consensus::{CompactTarget, ConsensusError, Target};

    /// One value of every variant with the disposition it must keep: the table is the
    /// classification DESIGN.md §3 describes, pinned.
    #[test]
    fn every_variant_keeps_its_disposition() {
        use Disposition::{Internal, Invalid, Mutated, Transient};
        let h = BlockHash::default;
        let id = MsgId::default;
        let ct = CompactTarget(0x207f_ffff);
        let s = String::new;
        let io = || std::io::Error::other("test");
        let cases: Vec<(ChainError, Disposition)> = vec![
            (
                ChainError::UnexpectedEnd {
                    needed: 1,
                    remaining: 0,
                },
                Mutated,
            ),
            (ChainError::TrailingBytes { got: 1 }, Mutated),
            (
                ChainError::HeaderLength {
                    got: 1,
                    expected: 2,
                },
                Mutated,
            ),
            (
                ChainError::HeaderVersion {
                    got: 9,
                    expected: 1,
                },
                Invalid,
            ),
            (
                ChainError::EncodedUpdateLength {
                    got: 1,
                    expected: 2,
                },
                Mutated,
            ),
            (
                ChainError::NonCanonicalPseudonym { pseudonym: s() },
                Mutated,
            ),
            (ChainError::MsgTooLarge { got: 2, max: 1 }, Mutated),
            (ChainError::EncodedBlockTooLarge { got: 2, max: 1 }, Mutated),
            (
                ChainError::EncodedTooManyUpdates { got: 2, max: 1 },
                Mutated,
            ),
            (ChainError::BlockTooLarge { got: 2, max: 1 }, Invalid),
            (
                ChainError::BadProofOfWork {
                    hash: h(),
                    target: ct,
                },
                Invalid,
            ),
            (
                ChainError::WrongTarget {
                    got: ct,
                    expected: ct,
                },
                Invalid,
            ),
            (ChainError::TimestampTooOld { got: 1, median: 2 }, Invalid),
            (
                ChainError::TimestampTooFarAhead { got: 2, max: 1 },
                Transient,
            ),
            (
                ChainError::WrongHeight {
                    got: 1,
                    expected: 2,
                },
                Invalid,
            ),
            (ChainError::UnknownParent { parent: h() }, Transient),
            (
                ChainError::MsgsRootMismatch {
                    got: MsgsRoot::default(),
                    expected: MsgsRoot::default(),
                },
                Mutated,
            ),
            (
                ChainError::UpdateCountMismatch {
                    got: 1,
                    expected: 2,
                },
                Mutated,
            ),
            (
                ChainError::BodyBytesMismatch {
                    got: 1,
                    expected: 2,
                },
                Mutated,
            ),
            (ChainError::TooFewUpdates { got: 0, min: 1 }, Invalid),
            (ChainError::TooManyUpdates { got: 2, max: 1 }, Invalid),
            (ChainError::DuplicateMsg { id: id() }, Invalid),
            (ChainError::DuplicatePseudonym { pseudonym: s() }, Invalid),
            (
                ChainError::MsgAlreadyInChain {
                    index: 0,
                    id: id(),
                    block: h(),
                },
                Invalid,
            ),
            (
                ChainError::PseudonymAlreadyInChain {
                    index: 0,
                    pseudonym: s(),
                    block: h(),
                },
                Invalid,
            ),
            (
                ChainError::WrongChainId {
                    index: 0,
                    got: ChainId::default(),
                    expected: ChainId::default(),
                },
                Invalid,
            ),
            (
                ChainError::StaleBase {
                    index: 0,
                    got: h(),
                    parent: h(),
                    staleness: 1,
                },
                Invalid,
            ),
            (ChainError::BadSignature { id: id() }, Invalid),
            (
                ChainError::NonFiniteUpdate {
                    index: 0,
                    position: 0,
                    value: f32::NAN,
                },
                Invalid,
            ),
            (
                ChainError::NormTooLarge {
                    index: 0,
                    got: 2.0,
                    max: 1.0,
                },
                Invalid,
            ),
            (
                ChainError::NormOutlier {
                    index: 0,
                    got: 2.0,
                    max: 1.0,
                },
                Invalid,
            ),
            (
                ChainError::TooManySamples {
                    index: 0,
                    got: 2,
                    max: 1,
                },
                Invalid,
            ),
            (
                ChainError::BadStats {
                    index: 0,
                    field: "success_rate",
                    got: 2.0,
                    expected: "0..=1",
                },
                Invalid,
            ),
            (
                ChainError::ModelRootMismatch {
                    got: ModelRoot::default(),
                    expected: ModelRoot::default(),
                },
                Invalid,
            ),
            (ChainError::MissingBody { block: h() }, Internal),
            (
                ChainError::Pruned {
                    height: 3,
                    anchor: 32,
                },
                Internal,
            ),
            (ChainError::MissingState { block: h() }, Internal),
            (
                ChainError::GenesisIo {
                    path: s(),
                    source: io(),
                },
                Internal,
            ),
            (
                ChainError::GenesisParse {
                    field: s(),
                    problem: s(),
                },
                Internal,
            ),
            (
                ChainError::GenesisField {
                    field: "f",
                    got: s(),
                    expected: s(),
                },
                Internal,
            ),
            (
                ChainError::GenesisParamCount {
                    got: 1,
                    expected: 2,
                },
                Internal,
            ),
            (
                ChainError::GenesisModelRoot {
                    got: ModelRoot::default(),
                    expected: ModelRoot::default(),
                },
                Internal,
            ),
            (ChainError::NoUpdates, Invalid),
            (
                ChainError::UpdateLength {
                    index: 0,
                    got: 1,
                    expected: 2,
                },
                Invalid,
            ),
            (
                ChainError::TooFewForRule {
                    rule: s(),
                    got: 1,
                    expected: 3,
                },
                Invalid,
            ),
            (ChainError::BadSampleTotal { got: 0 }, Invalid),
            (ChainError::BadWeightTotal, Invalid),
            (
                ChainError::LagOutsideWindow {
                    index: 0,
                    base: h(),
                    staleness: 2,
                },
                Invalid,
            ),
            (ChainError::UnweightedRule { rule: s() }, Invalid),
            (ChainError::EncodedTooManyShares { got: 2, max: 1 }, Mutated),
            (ChainError::EncodedScale { chunk: 0, bits: 0 }, Mutated),
            (ChainError::EncodedQuant { index: 0 }, Mutated),
            (
                ChainError::EncodedIndex {
                    position: 0,
                    index: 0,
                },
                Mutated,
            ),
            (
                ChainError::WrongCodec {
                    index: 0,
                    got: s(),
                    expected: s(),
                },
                Invalid,
            ),
            (
                ChainError::TooManyShares {
                    index: 0,
                    got: 2,
                    max: 1,
                },
                Invalid,
            ),
            (ChainError::NoShares { index: 0 }, Invalid),
            (
                ChainError::ShareParent {
                    index: 0,
                    share: 0,
                    got: BlockHash::ZERO,
                    expected: BlockHash::ZERO,
                },
                Invalid,
            ),
            (
                ChainError::ShareHeight {
                    index: 0,
                    share: 0,
                    got: 1,
                    expected: 2,
                },
                Invalid,
            ),
            (
                ChainError::SharesTooOld {
                    index: 0,
                    height: 9,
                },
                Invalid,
            ),
            (ChainError::ShareMiner { index: 0, share: 0 }, Invalid),
            (
                ChainError::ShareAboveTarget {
                    index: 0,
                    share: 0,
                    hash: BlockHash::ZERO,
                },
                Invalid,
            ),
            (ChainError::ShareOrder { index: 0, share: 0 }, Invalid),
            (
                ChainError::BadParameter {
                    field: "lr",
                    got: s(),
                    expected: "> 0",
                },
                Internal,
            ),
            (
                ChainError::NonFiniteState {
                    what: "params",
                    index: 0,
                    value: f32::INFINITY,
                },
                Invalid,
            ),
            (
                ChainError::OptimizerMismatch {
                    got: "sgd",
                    expected: "adam",
                },
                Internal,
            ),
            (
                ChainError::AggregateLength {
                    got: 1,
                    expected: 2,
                },
                Invalid,
            ),
            (ChainError::StateEncoding(s()), Internal),
            (
                ChainError::Store(redb::Error::DatabaseAlreadyOpen),
                Internal,
            ),
            (ChainError::StoreIo(s()), Internal),
            (ChainError::StoreCorrupt(s()), Internal),
            (ChainError::Snapshot(s()), Internal),
            (
                ChainError::WrongGenesis {
                    got: h(),
                    expected: h(),
                },
                Internal,
            ),
            (
                ChainError::KnownInvalid {
                    hash: h(),
                    reason: s(),
                },
                Invalid,
            ),
            (
                ChainError::InvalidAncestor {
                    hash: h(),
                    ancestor: h(),
                },
                Invalid,
            ),
        ];
        for (e, want) in &cases {
            assert_eq!(e.disposition(), *want, "{e:?}");
        }
    }

    #[test]
    fn consensus_failures_classify_by_what_they_say_about_the_block() {
        use Disposition::{Internal, Invalid, Mutated, Transient};
        let ct = CompactTarget(0x207f_ffff);
        let cases = [
            (ConsensusError::CompactNegative { compact: ct }, Invalid),
            (ConsensusError::CompactOverflow { compact: ct }, Invalid),
            (ConsensusError::CompactZero { compact: ct }, Invalid),
            (
                ConsensusError::CompactNonCanonical {
                    got: ct,
                    expected: ct,
                },
                Invalid,
            ),
            (ConsensusError::TargetZero, Invalid),
            (
                ConsensusError::HeaderLength {
                    got: 1,
                    expected: 2,
                },
                Mutated,
            ),
            (
                ConsensusError::PowAboveTarget {
                    hash: [0xff; 32],
                    target: Target::MIN,
                },
                Invalid,
            ),
            (
                ConsensusError::TargetMismatch {
                    got: ct,
                    expected: ct,
                },
                Invalid,
            ),
            (
                ConsensusError::TimestampTooOld { got: 1, median: 2 },
                Invalid,
            ),
            (
                ConsensusError::TimestampTooFarInFuture { got: 2, max: 1 },
                Transient,
            ),
            (
                ConsensusError::ZeroDifficultyParam {
                    field: "half_life_ms",
                },
                Internal,
            ),
            (
                ConsensusError::InvalidPowLimit {
                    source: Box::new(ConsensusError::TargetZero),
                },
                Internal,
            ),
            (
                ConsensusError::AnchorAbovePowLimit {
                    got: Target::MAX,
                    max: Target::MIN,
                },
                Internal,
            ),
        ];
        for (e, want) in cases {
            assert_eq!(
                want == Transient,
                e.is_transient(),
                "{e:?}: transient here exactly where swarm-consensus says so"
            );
            assert_eq!(
                ChainError::Consensus(e.clone()).disposition(),
                want,
                "{e:?}"
            );
        }
    }
}
