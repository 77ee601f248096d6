//! Genesis: the config every node of a chain must agree on, and block 0 derived from it.
//!
//! `genesis.json` parses into [`GenesisConfig`] (every struct `deny_unknown_fields`; an
//! error names the field path and the problem), is range-checked, and together with the
//! initial parameter vector becomes a [`Genesis`]. The node computes that vector with the
//! rl crate's documented init from `model.init_seed` and passes it in; this crate never
//! computes an init itself (no second copy of rl's init to drift), it only checks the
//! vector's length and that the state built from it has the config's `model.model_root`.
//!
//! The genesis block (height 0, parent zero, nonce 0, no proof of work required) has
//! `msgs_root = sha256(canonical JSON of the whole config)`, so its hash, the [`ChainId`],
//! commits to every field, the opaque `arm` and `ppo` objects included. Canonical JSON:
//! object keys sorted by byte order (done here explicitly, so it does not depend on
//! serde_json's `preserve_order` feature), no whitespace, serde_json's number and string
//! formatting.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use swarm_consensus::{Anchor, CompactTarget, DifficultyParams, Target};

use crate::aggregate::AggregationRule;
use crate::block::{Block, Checked, Unchecked, body_encoded_len};
use crate::codec::UpdateCodec;
use crate::encode::DecodeLimits;
use crate::error::ChainError;
use crate::hash::{BlockHash, ChainId, ModelRoot, MsgsRoot, sha256};
use crate::header::{HEADER_LEN, HEADER_VERSION, Header, SealedHeader};
use crate::lag::MAX_LAG_WEIGHT;
use crate::share::{MAX_SHARES_CAP, ShareRule};
use crate::state::{ModelState, ServerOptimizer};
use crate::update::msg_encoded_len;

/// Most updates a block may ever carry, whatever genesis says (keeps decode allocations and
/// validation time bounded).
pub const MAX_UPDATES_CAP: u32 = 4096;

/// Difficulty settings (`difficulty`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DifficultyConfig {
    /// The genesis block's target (compact, e.g. `"0x1f00ffff"`); the ASERT anchor.
    pub initial_target: CompactTarget,
    /// How far past the local clock a timestamp may be (about 6 block times).
    pub max_future_drift_ms: u64,
    /// The per-block (ASERT) rule's parameters, from `swarm-consensus`.
    pub asert: DifficultyParams,
}

/// Block and message limits (`limits`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Fewest updates per block (>= 1, and >= what the aggregation rule needs).
    pub min_updates: u32,
    /// Most updates per block.
    pub max_updates: u32,
    /// Largest encoded update message.
    pub max_msg_bytes: u32,
    /// Largest encoded block (header + body).
    pub max_block_bytes: u32,
    /// Largest L2 norm of an update (computed in f64).
    pub max_update_norm: f64,
    /// How many ancestors of the parent an update's base may be (0: only the parent).
    pub staleness_blocks: u32,
    /// When set (>= 1), no update in a block may be longer than this many times the
    /// median norm of the block's updates (rule 6c): an update at the absolute bound,
    /// tens of times an honest one, cannot enter a block beside honest ones. Absent in
    /// JSON when unset, so older genesis files keep their chain id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_norm_to_median: Option<f64>,
    /// When set (> 0), the L2 norm of the change one block makes to the model: the
    /// aggregate is scaled to it before the server optimizer (so Adam's moments cannot be
    /// poisoned by one block either) and the parameter change after it. Any block, a
    /// Byzantine miner's included, then moves the model at most this far. Absent in JSON
    /// when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_step_norm: Option<f64>,
    /// When set (>= 1), the most env steps one update may claim in `samples`, so
    /// `weighted_mean` cannot hand one update all the weight and the sample total of a
    /// block cannot overflow. Absent in JSON when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_samples: Option<u64>,
    /// When set, an update's aggregation weight is its count of proof-of-work shares
    /// (`crate::share`, rule 6d) instead of 1, so the weight an attacker gets follows its
    /// hashing, not how many pseudonyms it signs with. Absent in JSON when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shares: Option<ShareRule>,
    /// When set, `lag_weights[k]` multiplies the aggregation weight of an update whose
    /// base is `k` blocks behind the block's parent (`crate::lag`): one entry per base the
    /// staleness window allows, each `1..=MAX_LAG_WEIGHT`. Absent in JSON when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lag_weights: Option<Vec<u32>>,
}

impl LimitsConfig {
    /// Most shares one update may carry (0 without a share rule).
    #[must_use]
    pub const fn max_shares(&self) -> u32 {
        match self.shares {
            Some(rule) => rule.max_per_update,
            None => 0,
        }
    }
}

/// The policy's action space (`model.action`): `{"discrete":[3,3,3]}` or
/// `{"continuous":3}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ActionSpace {
    /// One categorical head per joint, with this many choices each.
    Discrete(Vec<u32>),
    /// A Gaussian policy over this many dimensions.
    Continuous(u32),
}

/// Hidden-layer activation (`model.activation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// Hyperbolic tangent.
    Tanh,
    /// Rectified linear unit.
    Relu,
}

/// The model architecture and its initial state (`model`). The shapes are the rl crate's;
/// the node checks that rl's layout for them has `param_count` and `actor_params`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Observation length.
    pub obs_dim: u32,
    /// Action space.
    pub action: ActionSpace,
    /// Hidden layer widths (actor and critic alike).
    pub hidden: Vec<u32>,
    /// Hidden activation (convolutions included).
    pub activation: Activation,
    /// Image observation only: convolutions before the hidden layers (each of actor and
    /// critic has its own). Absent: the hidden layers read the observation directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conv: Option<ConvModel>,
    /// Seed of rl's deterministic init.
    pub init_seed: u64,
    /// The layers the chain carries, as indices into each network's layers (0 the
    /// first convolution, or the input layer without `conv`; the last index the output layer), strictly ascending: a proper subset,
    /// the rest stay private to each robot. Absent: every layer is shared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_layers: Option<Vec<u32>>,
    /// Length of the flat parameter vector the chain carries (actor then critic; of the
    /// shared layers only, when `shared_layers` is set).
    pub param_count: u32,
    /// How many of those are the actor's (the first ones).
    pub actor_params: u32,
    /// Check value: root of the initial model state.
    pub model_root: ModelRoot,
}

/// The observation as an image, rows x columns x values per pixel (HWC order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvInput {
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Values per pixel.
    pub channels: u32,
}

/// One convolution: output channels, square kernel side, stride (no padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvLayer {
    /// Output channels.
    pub channels: u32,
    /// Kernel side.
    pub kernel: u32,
    /// Stride along both axes.
    pub stride: u32,
}

/// `model.conv`: the image input and the convolutions applied to it (§3.9).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvModel {
    /// The observation's image shape; its product is `obs_dim`.
    pub input: ConvInput,
    /// At least one layer.
    pub layers: Vec<ConvLayer>,
    /// The last layer's maps become feature points (each channel's expected position
    /// under a softmax, §3.9) instead of being flattened.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub spatial_softmax: bool,
}

/// Everything in `genesis.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GenesisConfig {
    /// Human-readable chain name (1 to 64 printable ASCII characters).
    pub chain_name: String,
    /// Genesis block timestamp, ms since the Unix epoch.
    pub timestamp_ms: u64,
    /// Difficulty settings.
    pub difficulty: DifficultyConfig,
    /// Size and content limits.
    pub limits: LimitsConfig,
    /// Model architecture and initial state.
    pub model: ModelConfig,
    /// Aggregation rule (consensus).
    pub aggregation: AggregationRule,
    /// How update vectors are encoded (consensus: decoding is part of the state rule);
    /// absent means f32 and is left out of the canonical JSON.
    #[serde(default, skip_serializing_if = "UpdateCodec::is_f32")]
    pub codec: UpdateCodec,
    /// Server optimizer (consensus).
    pub server_optimizer: ServerOptimizer,
    /// Arm task parameters (parsed by the node with rl's types; opaque here).
    pub arm: Value,
    /// PPO hyperparameters (parsed by the node with rl's types; opaque here).
    pub ppo: Value,
    /// Peers to dial at start (may be empty).
    pub bootstrap_peers: Vec<String>,
}

fn field(
    field: &'static str,
    got: &dyn std::fmt::Display,
    expected: impl Into<String>,
) -> ChainError {
    ChainError::GenesisField {
        field,
        got: got.to_string(),
        expected: expected.into(),
    }
}

impl GenesisConfig {
    /// Parses and range-checks genesis JSON text.
    ///
    /// # Errors
    /// `GenesisParse` (unknown field, wrong type, malformed JSON; names the field path) or
    /// `GenesisField` (a value out of range).
    pub fn from_json(text: &str) -> Result<Self, ChainError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let config: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            ChainError::GenesisParse {
                field: if path == "." {
                    "(top level)".into()
                } else {
                    path
                },
                problem: e.into_inner().to_string(),
            }
        })?;
        config.check()?;
        Ok(config)
    }

    /// Reads and parses a genesis file.
    ///
    /// # Errors
    /// `GenesisIo`, or as [`GenesisConfig::from_json`].
    pub fn load(path: &Path) -> Result<Self, ChainError> {
        let text = std::fs::read_to_string(path).map_err(|source| ChainError::GenesisIo {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_json(&text)
    }

    /// Range checks across fields.
    ///
    /// # Errors
    /// `GenesisField` naming the first field out of range.
    pub fn check(&self) -> Result<(), ChainError> {
        let name = &self.chain_name;
        if name.is_empty() || name.len() > 64 || !name.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(field(
                "chain_name",
                &format!("{name:?}"),
                "1 to 64 printable ASCII characters, no spaces",
            ));
        }
        self.check_difficulty()?;
        self.check_model()?;
        self.check_limits()?;
        self.server_optimizer.check()?;
        if !self.arm.is_object() {
            return Err(field("arm", &self.arm, "a JSON object"));
        }
        if !self.ppo.is_object() {
            return Err(field("ppo", &self.ppo, "a JSON object"));
        }
        if let Some(p) = self.bootstrap_peers.iter().find(|p| p.trim().is_empty()) {
            return Err(field(
                "bootstrap_peers",
                &format!("{p:?}"),
                "non-empty addresses",
            ));
        }
        Ok(())
    }

    fn check_difficulty(&self) -> Result<(), ChainError> {
        let d = &self.difficulty;
        let target = Target::from_compact(d.initial_target).map_err(|e| {
            field(
                "difficulty.initial_target",
                &d.initial_target,
                e.to_string(),
            )
        })?;
        if d.max_future_drift_ms == 0 {
            return Err(field("difficulty.max_future_drift_ms", &0, "> 0"));
        }
        let anchor = Anchor {
            target,
            timestamp_ms: self.timestamp_ms,
        };
        d.asert.check_anchor(&anchor).map_err(|e| {
            field(
                "difficulty.initial_target",
                &d.initial_target,
                format!(
                    "no easier than asert.pow_limit {}: {e}",
                    d.asert.pow_limit()
                ),
            )
        })
    }

    /// The ASERT anchor (the genesis block's target and time).
    ///
    /// # Errors
    /// If `initial_target` is not a valid compact target (`check` rules this out).
    pub fn anchor(&self) -> Result<Anchor, ChainError> {
        Ok(Anchor {
            target: Target::from_compact(self.difficulty.initial_target)?,
            timestamp_ms: self.timestamp_ms,
        })
    }

    fn check_model(&self) -> Result<(), ChainError> {
        let m = &self.model;
        if m.obs_dim == 0 {
            return Err(field("model.obs_dim", &0, ">= 1"));
        }
        match &m.action {
            ActionSpace::Discrete(v) if v.is_empty() || v.iter().any(|&n| n < 2) => {
                return Err(field(
                    "model.action.discrete",
                    &format!("{v:?}"),
                    "a non-empty list of choice counts >= 2",
                ));
            }
            ActionSpace::Continuous(0) => {
                return Err(field("model.action.continuous", &0, ">= 1"));
            }
            _ => {}
        }
        if m.hidden.is_empty() || m.hidden.contains(&0) {
            return Err(field(
                "model.hidden",
                &format!("{:?}", m.hidden),
                "a non-empty list of widths >= 1",
            ));
        }
        let conv_layers = match &m.conv {
            None => 0,
            Some(conv) => {
                let i = conv.input;
                let values = u64::from(i.height)
                    .checked_mul(u64::from(i.width))
                    .and_then(|v| v.checked_mul(u64::from(i.channels)));
                if values != Some(u64::from(m.obs_dim)) {
                    return Err(field(
                        "model.conv.input",
                        &format!("{}x{}x{}", i.height, i.width, i.channels),
                        format!("height x width x channels = obs_dim {}", m.obs_dim),
                    ));
                }
                let zero = |l: &ConvLayer| l.channels == 0 || l.kernel == 0 || l.stride == 0;
                if conv.layers.is_empty() || conv.layers.iter().any(zero) {
                    return Err(field(
                        "model.conv.layers",
                        &format!("{:?}", conv.layers),
                        "a non-empty list of layers with channels, kernel and stride >= 1",
                    ));
                }
                conv.layers.len()
            }
        };
        if let Some(shared) = &m.shared_layers {
            let layers = m.hidden.len().saturating_add(1).saturating_add(conv_layers);
            let ascending = shared.windows(2).all(|w| w.first() < w.last());
            let in_range = shared
                .iter()
                .all(|&l| usize::try_from(l).is_ok_and(|l| l < layers));
            if shared.is_empty() || shared.len() >= layers || !ascending || !in_range {
                return Err(field(
                    "model.shared_layers",
                    &format!("{shared:?}"),
                    format!(
                        "strictly ascending layer indices below {layers}, not all of them \
                         (absent shares every layer)"
                    ),
                ));
            }
        }
        if m.param_count == 0 {
            return Err(field("model.param_count", &0, ">= 1"));
        }
        if m.actor_params == 0 || m.actor_params >= m.param_count {
            return Err(field(
                "model.actor_params",
                &m.actor_params,
                format!("1..{} (below param_count)", m.param_count),
            ));
        }
        Ok(())
    }

    fn check_limits(&self) -> Result<(), ChainError> {
        let l = &self.limits;
        let need = u32::try_from(self.aggregation.min_updates()).unwrap_or(u32::MAX);
        let min_floor = need.max(1);
        if l.min_updates < min_floor {
            return Err(field(
                "limits.min_updates",
                &l.min_updates,
                format!(
                    ">= {min_floor} (aggregation {} needs {need})",
                    self.aggregation
                ),
            ));
        }
        if l.max_updates < l.min_updates || l.max_updates > MAX_UPDATES_CAP {
            return Err(field(
                "limits.max_updates",
                &l.max_updates,
                format!("{}..={MAX_UPDATES_CAP}", l.min_updates),
            ));
        }
        if let Some(rule) = l.shares {
            if !(1..=32).contains(&rule.ratio_log2) {
                return Err(field(
                    "limits.shares.ratio_log2",
                    &rule.ratio_log2,
                    "1..=32",
                ));
            }
            if !(1..=MAX_SHARES_CAP).contains(&rule.max_per_update) {
                return Err(field(
                    "limits.shares.max_per_update",
                    &rule.max_per_update,
                    format!("1..={MAX_SHARES_CAP}"),
                ));
            }
            if let Some(w) = rule.step_weight {
                if w == 0 {
                    return Err(field("limits.shares.step_weight", &w, "1..=4294967295"));
                }
                if l.max_step_norm.is_none() {
                    return Err(field(
                        "limits.shares.step_weight",
                        &w,
                        "only with limits.max_step_norm (it scales that bound)",
                    ));
                }
            }
            self.check_weighted_rule()?;
        }
        if let Some(w) = &l.lag_weights {
            self.check_lag_weights(w)?;
        }
        let params = usize::try_from(self.model.param_count).unwrap_or(usize::MAX);
        let shares = usize::try_from(l.max_shares()).unwrap_or(usize::MAX);
        self.codec.check(self.model.param_count)?;
        let msg = msg_encoded_len(&self.codec, params, shares);
        if usize::try_from(l.max_msg_bytes).unwrap_or(usize::MAX) < msg {
            return Err(field(
                "limits.max_msg_bytes",
                &l.max_msg_bytes,
                format!(">= {msg} (one message of param_count values and max_per_update shares)"),
            ));
        }
        let min_block = usize::try_from(l.min_updates)
            .unwrap_or(usize::MAX)
            .saturating_mul(msg)
            .saturating_add(HEADER_LEN)
            .saturating_add(4);
        if usize::try_from(l.max_block_bytes).unwrap_or(usize::MAX) < min_block {
            return Err(field(
                "limits.max_block_bytes",
                &l.max_block_bytes,
                format!(">= {min_block} (a block of min_updates messages)"),
            ));
        }
        if !(l.max_update_norm.is_finite() && l.max_update_norm > 0.0) {
            return Err(field(
                "limits.max_update_norm",
                &l.max_update_norm,
                "finite and > 0",
            ));
        }
        if let Some(r) = l.max_norm_to_median
            && !(r.is_finite() && r >= 1.0)
        {
            return Err(field(
                "limits.max_norm_to_median",
                &r,
                "finite and >= 1 (the median update itself must pass)",
            ));
        }
        if let Some(s) = l.max_step_norm
            && !(s.is_finite() && s > 0.0)
        {
            return Err(field("limits.max_step_norm", &s, "finite and > 0"));
        }
        if let Some(s) = l.max_samples
            && (s == 0 || s.checked_mul(u64::from(MAX_UPDATES_CAP)).is_none())
        {
            return Err(field(
                "limits.max_samples",
                &s,
                format!(">= 1 and at most u64::MAX / {MAX_UPDATES_CAP} (no block total overflows)"),
            ));
        }
        Ok(())
    }

    /// Per-update weights (shares, lag weights) need a rule defined for them (§3.11).
    fn check_weighted_rule(&self) -> Result<(), ChainError> {
        if self.aggregation.takes_weights() {
            return Ok(());
        }
        Err(field(
            "aggregation",
            &self.aggregation,
            "mean, sqrt_scaled_mean, median or sqrt_scaled_median (the rules defined for weights)",
        ))
    }

    /// `limits.lag_weights`: one entry per base the window allows, each in
    /// `1..=MAX_LAG_WEIGHT`, on a rule defined for weights, and small enough that a full
    /// block's weight total stays below 2^24 (exact in f32, §3.11).
    fn check_lag_weights(&self, w: &[u32]) -> Result<(), ChainError> {
        let l = &self.limits;
        let show = format!("{w:?}");
        let entries = u64::from(l.staleness_blocks).saturating_add(1);
        if u64::try_from(w.len()).ok() != Some(entries) {
            return Err(field(
                "limits.lag_weights",
                &show,
                format!(
                    "{entries} entries (staleness_blocks + 1: lags 0..={})",
                    l.staleness_blocks
                ),
            ));
        }
        if w.iter().any(|&x| !(1..=MAX_LAG_WEIGHT).contains(&x)) {
            return Err(field(
                "limits.lag_weights",
                &show,
                format!("every entry in 1..={MAX_LAG_WEIGHT}"),
            ));
        }
        self.check_weighted_rule()?;
        let most = w.iter().max().copied().unwrap_or(1);
        let total = u64::from(l.max_updates)
            .saturating_mul(u64::from(l.max_shares().max(1)))
            .saturating_mul(u64::from(most));
        if total >= 1 << 24 {
            return Err(field(
                "limits.lag_weights",
                &show,
                format!(
                    "max_updates x max_per_update x the largest entry below 2^24 (got {total})"
                ),
            ));
        }
        Ok(())
    }

    /// The decode bounds these limits imply.
    #[must_use]
    pub const fn decode_limits(&self) -> DecodeLimits {
        DecodeLimits {
            param_count: self.model.param_count,
            max_updates: self.limits.max_updates,
            max_msg_bytes: self.limits.max_msg_bytes,
            max_block_bytes: self.limits.max_block_bytes,
            max_shares: self.limits.max_shares(),
            codec: self.codec,
        }
    }

    /// `sha256` of the canonical JSON of the whole config (the genesis `msgs_root`).
    ///
    /// # Errors
    /// Only if serde_json cannot represent a value (a non-finite float).
    pub fn config_hash(&self) -> Result<[u8; 32], ChainError> {
        let value = serde_json::to_value(self).map_err(|e| ChainError::GenesisParse {
            field: "(whole config)".into(),
            problem: e.to_string(),
        })?;
        let mut out = String::new();
        canonical_json(&value, &mut out);
        Ok(sha256(out.as_bytes()))
    }
}

/// Writes `v` as JSON with object keys sorted by byte order and no whitespace.
pub fn canonical_json(v: &Value, out: &mut String) {
    match v {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                if let Some(x) = map.get(k) {
                    canonical_json(x, out);
                }
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, x) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical_json(x, out);
            }
            out.push(']');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

/// A loaded, checked genesis: the config, block 0 and the initial model state.
#[derive(Debug, Clone)]
pub struct Genesis {
    config: GenesisConfig,
    header: SealedHeader,
    state: ModelState,
    anchor: Anchor,
}

impl Genesis {
    /// Builds genesis from a checked config and the initial parameters (rl's init from
    /// `model.init_seed`, computed by the node).
    ///
    /// # Errors
    /// `GenesisParamCount`, `GenesisModelRoot`, a `GenesisField` range error, or a state
    /// error from building the initial optimizer state.
    pub fn new(config: GenesisConfig, initial_params: Vec<f32>) -> Result<Self, ChainError> {
        config.check()?;
        let expected = config.model.param_count;
        if usize::try_from(expected).ok() != Some(initial_params.len()) {
            return Err(ChainError::GenesisParamCount {
                got: initial_params.len(),
                expected,
            });
        }
        if let Some(i) = initial_params.iter().position(|x| !x.is_finite()) {
            return Err(field(
                "model (initial params)",
                &format!("non-finite at {i}"),
                "finite",
            ));
        }
        let anchor = config.anchor()?;
        let state = ModelState::genesis(initial_params, &config.server_optimizer)?;
        let root = state.model_root();
        if root != config.model.model_root {
            return Err(ChainError::GenesisModelRoot {
                got: root,
                expected: config.model.model_root,
            });
        }
        let body_bytes = u32::try_from(body_encoded_len(&[])).unwrap_or(u32::MAX);
        let header = Header {
            version: HEADER_VERSION,
            height: 0,
            parent: BlockHash::ZERO,
            timestamp_ms: config.timestamp_ms,
            target: config.difficulty.initial_target,
            msgs_root: MsgsRoot::from_bytes(config.config_hash()?),
            model_root: root,
            update_count: 0,
            body_bytes,
            miner: [0; 32],
            nonce: 0,
        }
        .seal();
        Ok(Self {
            config,
            header,
            state,
            anchor,
        })
    }

    /// The chain's id (the genesis block hash).
    #[must_use]
    pub fn chain_id(&self) -> ChainId {
        ChainId::from(self.header.hash())
    }

    /// The genesis header.
    #[must_use]
    pub const fn header(&self) -> &SealedHeader {
        &self.header
    }

    /// The genesis block (empty body), checked by construction.
    #[must_use]
    pub fn block(&self) -> Block<Checked> {
        Block::<Unchecked>::new(self.header, Vec::new()).assume_checked()
    }

    /// The model state at genesis.
    #[must_use]
    pub const fn state(&self) -> &ModelState {
        &self.state
    }

    /// The config.
    #[must_use]
    pub const fn config(&self) -> &GenesisConfig {
        &self.config
    }

    /// Decode bounds for blocks and messages of this chain.
    #[must_use]
    pub const fn decode_limits(&self) -> DecodeLimits {
        self.config.decode_limits()
    }

    /// The ASERT anchor (genesis target and timestamp).
    #[must_use]
    pub const fn anchor(&self) -> &Anchor {
        &self.anchor
    }

    /// Shortcut to the limits.
    #[must_use]
    pub const fn limits(&self) -> &LimitsConfig {
        &self.config.limits
    }
}
