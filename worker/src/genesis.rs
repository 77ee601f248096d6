//! Loading genesis.json into everything the node needs: the chain's [`Genesis`] (consensus)
//! and rl's types for the sections the chain keeps opaque (`arm`, `ppo`), checked against
//! each other.
//!
//! Data flow: genesis.json -> `swarm_chain::GenesisConfig` (chain's own parsing and range
//! checks) -> `arm` into rl's [`ArmConfig`], `ppo` into [`PpoConfig`], `model` into rl's
//! [`ModelConfig`] (unknown fields rejected; errors name the field) -> consistency: the
//! arm's observation length and action space equal `model.obs_dim` / `model.action`, and
//! rl's layout has `model.param_count` values with `model.actor_params` actor values ->
//! initial params from rl's deterministic init with `model.init_seed` -> `Genesis::new`
//! (which checks `model.model_root`). The node's `--env` overrides then apply to a local
//! copy of the arm (never to genesis).

use std::path::Path;
use std::sync::Arc;

use serde::Serialize;
use swarm_chain::genesis::{
    ActionSpace as ChainAction, Activation as ChainActivation, ConvModel as ChainConv,
};
use swarm_chain::genesis::{Genesis, GenesisConfig};
use swarm_chain::share::ShareRule;
use swarm_chain::state::ModelState;
use swarm_rl::RlError;
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::config::{ModelConfig, PpoConfig, SwarmClip};
use swarm_rl::conv::{ConvConfig, ConvSpec, ImageShape};
use swarm_rl::env::{ActionSpace, Env, EnvSpec};
use swarm_rl::nn::Activation;
use swarm_rl::policy::Policy;

use crate::GenesisError;
use crate::layers::{OwnModel, SharedLayers};

/// Genesis as the node (and the simulation) uses it.
#[derive(Debug, Clone)]
pub struct NodeGenesis {
    /// The consensus genesis (limits, rules, block 0, initial state).
    pub genesis: Genesis,
    /// The genesis arm (local overrides start from it).
    pub arm: ArmConfig,
    /// PPO hyperparameters every worker uses.
    pub ppo: PpoConfig,
    /// The network shape in rl's terms.
    pub model: ModelConfig,
    /// The environment's observation and action spaces.
    pub spec: EnvSpec,
    /// Which layers the chain carries (all, unless `model.shared_layers` says otherwise).
    pub layers: Arc<SharedLayers>,
}

/// The values of `model` that genesis.json must carry and that follow from the rest of
/// the file (what `swarm-node --print-genesis-values` prints).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct GenesisValues {
    /// `model.obs_dim` the arm section implies.
    pub obs_dim: u32,
    /// `model.param_count`.
    pub param_count: u32,
    /// `model.actor_params`.
    pub actor_params: u32,
    /// `model.model_root` (hex).
    pub model_root: String,
    /// The smallest `limits.max_msg_bytes` (one message of `param_count` values).
    pub min_msg_bytes: u64,
}

fn bad(field: impl Into<String>, problem: impl Into<String>) -> GenesisError {
    GenesisError::Field {
        field: field.into(),
        problem: problem.into(),
    }
}

/// Parses an opaque section with rl's serde types, naming the failing field.
fn parse_section<T: serde::de::DeserializeOwned>(
    section: &'static str,
    value: &serde_json::Value,
) -> Result<T, GenesisError> {
    serde_path_to_error::deserialize(value.clone()).map_err(|e| {
        let path = e.path().to_string();
        let field = if path == "." {
            section.to_owned()
        } else {
            format!("{section}.{path}")
        };
        bad(field, e.into_inner().to_string())
    })
}

/// rl's config errors name a field without (arm) or with (ppo, model) the section; the
/// genesis error always carries the full path.
fn rl_err(section: &str, e: RlError) -> GenesisError {
    match e {
        RlError::Config { field, problem } => {
            let field = if field.starts_with(section) {
                field
            } else {
                format!("{section}.{field}")
            };
            bad(field, problem)
        }
        other => GenesisError::Rl(other),
    }
}

/// rl's model config for the chain's model section. `init_log_std` is not in genesis
/// (rl's default applies; it only matters for continuous actions).
fn rl_model(config: &GenesisConfig) -> Result<ModelConfig, GenesisError> {
    let m = &config.model;
    let hidden = m
        .hidden
        .iter()
        .map(|&h| usize::try_from(h).map_err(|_| bad("model.hidden", format!("{h} too large"))))
        .collect::<Result<_, _>>()?;
    let activation = match m.activation {
        ChainActivation::Tanh => Activation::Tanh,
        ChainActivation::Relu => Activation::Relu,
    };
    let conv = m.conv.as_ref().map(rl_conv).transpose()?;
    let model = ModelConfig {
        hidden,
        activation,
        conv,
        ..ModelConfig::default()
    };
    model.validate().map_err(|e| rl_err("model", e))?;
    Ok(model)
}

/// rl's convolution stack for the chain's `model.conv`.
fn rl_conv(c: &ChainConv) -> Result<ConvConfig, GenesisError> {
    let size = |v: u32| usize::try_from(v).map_err(|_| bad("model.conv", format!("{v} too large")));
    Ok(ConvConfig {
        input: ImageShape {
            height: size(c.input.height)?,
            width: size(c.input.width)?,
            channels: size(c.input.channels)?,
        },
        layers: c
            .layers
            .iter()
            .map(|l| {
                Ok(ConvSpec {
                    channels: size(l.channels)?,
                    kernel: size(l.kernel)?,
                    stride: size(l.stride)?,
                })
            })
            .collect::<Result<_, GenesisError>>()?,
        spatial_softmax: c.spatial_softmax,
    })
}

/// The chain's `model.conv` for rl's layers over an arm's image.
fn chain_conv(image: ImageShape, layers: &[ConvSpec], spatial_softmax: bool) -> ChainConv {
    let u = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    ChainConv {
        input: swarm_chain::genesis::ConvInput {
            height: u(image.height),
            width: u(image.width),
            channels: u(image.channels),
        },
        layers: layers
            .iter()
            .map(|l| swarm_chain::genesis::ConvLayer {
                channels: u(l.channels),
                kernel: u(l.kernel),
                stride: u(l.stride),
            })
            .collect(),
        spatial_softmax,
    }
}

/// The convolutions a pixel genesis uses unless it names its own: the Atari network's
/// first two layers at half their channels (8x8 stride 4, then 4x4 stride 2; a 64 x 64
/// image becomes 15 x 15 x 16, then 6 x 6 x 32 = 1152 features for the hidden layers).
pub fn pixel_conv_layers() -> Vec<ConvSpec> {
    vec![
        ConvSpec {
            channels: 16,
            kernel: 8,
            stride: 4,
        },
        ConvSpec {
            channels: 32,
            kernel: 4,
            stride: 2,
        },
    ]
}

/// A pixel arm needs `model.conv` over exactly its image; a state arm needs none.
fn conv_matches(arm: &ArmConfig, model: &ModelConfig) -> Result<(), GenesisError> {
    match (arm.image(), &model.conv) {
        (None, None) => Ok(()),
        (Some(image), Some(conv)) if conv.input == image => Ok(()),
        (image, conv) => Err(bad(
            "model.conv",
            format!(
                "got input {:?}, expected {image:?} (the arm section's image; none for a state arm)",
                conv.as_ref().map(|c| c.input)
            ),
        )),
    }
}

fn spec_matches(config: &GenesisConfig, spec: &EnvSpec) -> Result<(), GenesisError> {
    let m = &config.model;
    if usize::try_from(m.obs_dim).ok() != Some(spec.obs_dim) {
        return Err(bad(
            "model.obs_dim",
            format!(
                "got {}, expected {} (the arm section's observation length)",
                m.obs_dim, spec.obs_dim
            ),
        ));
    }
    let same = match (&m.action, &spec.action) {
        (ChainAction::Discrete(a), ActionSpace::Discrete(b)) => {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(&x, &y)| usize::try_from(x).ok() == Some(y))
        }
        (ChainAction::Continuous(a), ActionSpace::Continuous(b)) => {
            usize::try_from(*a).ok() == Some(*b)
        }
        _ => false,
    };
    if !same {
        return Err(bad(
            "model.action",
            format!(
                "got {:?}, expected {:?} (the arm section's action space)",
                m.action, spec.action
            ),
        ));
    }
    Ok(())
}

/// The sections rl owns, parsed and validated, and the policy they describe.
fn rl_parts(
    config: &GenesisConfig,
) -> Result<(ArmConfig, PpoConfig, ModelConfig, EnvSpec, Policy), GenesisError> {
    let arm: ArmConfig = parse_section("arm", &config.arm)?;
    arm.validate().map_err(|e| rl_err("arm", e))?;
    let ppo: PpoConfig = parse_section("ppo", &config.ppo)?;
    ppo.validate().map_err(|e| rl_err("ppo", e))?;
    let model = rl_model(config)?;
    conv_matches(&arm, &model)?;
    let spec = ArmEnv::new(arm.clone())
        .map_err(|e| rl_err("arm", e))?
        .spec();
    let policy = Policy::new(&spec, &model).map_err(|e| rl_err("model", e))?;
    Ok((arm, ppo, model, spec, policy))
}

/// Computes the values `model` must carry for this file's arm and model shape (no
/// check of the file's own `param_count`, `actor_params` or `model_root`).
///
/// # Errors
/// A section that does not parse, or a model rl cannot build.
pub fn compute_values(config: &GenesisConfig) -> Result<GenesisValues, GenesisError> {
    let (_, _, _, spec, policy) = rl_parts(config)?;
    let layers = SharedLayers::new(&policy, config.model.shared_layers.as_deref())?;
    let params = layers.gather(&policy.init(config.model.init_seed));
    let state = ModelState::genesis(params, &config.server_optimizer)?;
    let u32_of = |n: usize, f: &'static str| {
        u32::try_from(n).map_err(|_| bad(f, format!("{n} does not fit u32")))
    };
    Ok(GenesisValues {
        obs_dim: u32_of(spec.obs_dim, "model.obs_dim")?,
        param_count: u32_of(layers.shared_len(), "model.param_count")?,
        actor_params: u32_of(layers.shared_actor_len(), "model.actor_params")?,
        model_root: state.model_root().to_hex(),
        min_msg_bytes: swarm_chain::update::msg_encoded_len(
            &config.codec,
            layers.shared_len(),
            usize::try_from(config.limits.max_shares()).unwrap_or(usize::MAX),
        ) as u64,
    })
}

/// Reads genesis.json without the cross-checks that need rl (for `--print-genesis-values`
/// on a file whose model values are still placeholders, chain's range checks apply).
///
/// # Errors
/// As `GenesisConfig::load`.
pub fn load_config(path: &Path) -> Result<GenesisConfig, GenesisError> {
    Ok(GenesisConfig::load(path)?)
}

impl NodeGenesis {
    /// Loads and checks genesis.json (module docs).
    ///
    /// # Errors
    /// `Chain(GenesisIo | GenesisParse | GenesisField | GenesisModelRoot ...)` or
    /// `Field { field, .. }` naming the inconsistent field.
    pub fn load(path: &Path) -> Result<Self, GenesisError> {
        Self::from_config(GenesisConfig::load(path)?)
    }

    /// Parses genesis JSON text (module docs).
    ///
    /// # Errors
    /// As [`NodeGenesis::load`].
    pub fn from_json(text: &str) -> Result<Self, GenesisError> {
        Self::from_config(GenesisConfig::from_json(text)?)
    }

    /// Checks a parsed config against rl and builds genesis.
    ///
    /// # Errors
    /// As [`NodeGenesis::load`].
    pub fn from_config(config: GenesisConfig) -> Result<Self, GenesisError> {
        let (arm, ppo, model, spec, policy) = rl_parts(&config)?;
        spec_matches(&config, &spec)?;
        let m = &config.model;
        let layers = SharedLayers::new(&policy, m.shared_layers.as_deref())?;
        if usize::try_from(m.param_count).ok() != Some(layers.shared_len()) {
            return Err(bad(
                "model.param_count",
                format!(
                    "got {}, expected {} (rl's layout for this arm and model{})",
                    m.param_count,
                    layers.shared_len(),
                    if layers.is_all() {
                        ""
                    } else {
                        ", shared layers only"
                    }
                ),
            ));
        }
        if usize::try_from(m.actor_params).ok() != Some(layers.shared_actor_len()) {
            return Err(bad(
                "model.actor_params",
                format!(
                    "got {}, expected {} (rl's actor/critic split)",
                    m.actor_params,
                    layers.shared_actor_len()
                ),
            ));
        }
        let params = layers.gather(&policy.init(m.init_seed));
        let genesis = Genesis::new(config, params)?;
        Ok(Self {
            genesis,
            arm,
            ppo,
            model,
            spec,
            layers: Arc::new(layers),
        })
    }

    /// rl's full initial vector (shared and private layers): where every robot's own
    /// model starts.
    ///
    /// # Errors
    /// rl cannot build the model (it did when this genesis loaded).
    pub fn initial_full(&self) -> Result<Vec<f32>, GenesisError> {
        let policy = Policy::new(&self.spec, &self.model).map_err(GenesisError::Rl)?;
        Ok(policy.init(self.genesis.config().model.init_seed))
    }

    /// A robot's own model at its start: rl's initial vector under this genesis's split.
    ///
    /// # Errors
    /// As [`Self::initial_full`].
    pub fn own_model(&self) -> Result<OwnModel, GenesisError> {
        Ok(OwnModel::new(
            Arc::clone(&self.layers),
            self.initial_full()?,
        ))
    }

    /// The local arm: genesis's with the node's `--env KEY=VALUE` overrides (only the
    /// keys and bands rl allows; each checked against the genesis value).
    ///
    /// # Errors
    /// `Field { field: "--env KEY", .. }` for a key that may not be overridden or a value
    /// out of its band.
    pub fn local_arm(&self, overrides: &[(String, String)]) -> Result<ArmConfig, GenesisError> {
        self.arm.with_overrides(overrides).map_err(|e| match e {
            RlError::Config { field, problem } => bad(format!("--env {field}"), problem),
            other => GenesisError::Rl(other),
        })
    }
}

/// The free choices of a genesis file; [`build_config`] derives the rest (the model's
/// shape values and root, the size limits) so a generated file is consistent by
/// construction.
#[derive(Debug, Clone)]
pub struct GenesisSpec {
    /// `chain_name`.
    pub chain_name: String,
    /// `timestamp_ms`.
    pub timestamp_ms: u64,
    /// Genesis target and ASERT floor (compact).
    pub pow_limit: swarm_consensus::CompactTarget,
    /// ASERT block interval.
    pub target_block_ms: u64,
    /// ASERT half-life.
    pub half_life_ms: u64,
    /// Future-timestamp tolerance.
    pub max_future_drift_ms: u64,
    /// `limits.min_updates`.
    pub min_updates: u32,
    /// `limits.max_updates`.
    pub max_updates: u32,
    /// `limits.max_update_norm`.
    pub max_update_norm: f64,
    /// `limits.staleness_blocks`.
    pub staleness_blocks: u32,
    /// `limits.max_norm_to_median` (rule 6c; none: off).
    pub max_norm_to_median: Option<f64>,
    /// `limits.max_step_norm` (none: unbounded).
    pub max_step_norm: Option<f64>,
    /// `limits.max_samples` (none: unbounded).
    pub max_samples: Option<u64>,
    /// `limits.shares` (none: every update weighs 1).
    pub shares: Option<ShareRule>,
    /// `limits.lag_weights` (an update's weight by how far behind its base is).
    pub lag_weights: Option<Vec<u32>>,
    /// `model.hidden`.
    pub hidden: Vec<u32>,
    /// `model.activation`.
    pub activation: ChainActivation,
    /// `model.init_seed`.
    pub init_seed: u64,
    /// `model.shared_layers` (none: every layer shared).
    pub shared_layers: Option<Vec<u32>>,
    /// `model.conv.layers`, over the arm's image (required with `arm.pixels`, refused
    /// without).
    pub conv_layers: Option<Vec<ConvSpec>>,
    /// `model.conv.spatial_softmax` (with `conv_layers`).
    pub spatial_softmax: bool,
    /// `aggregation`.
    pub aggregation: swarm_chain::aggregate::AggregationRule,
    /// `codec` (how updates travel).
    pub codec: swarm_chain::codec::UpdateCodec,
    /// `server_optimizer`.
    pub server_optimizer: swarm_chain::state::ServerOptimizer,
    /// `arm`.
    pub arm: ArmConfig,
    /// `ppo`.
    pub ppo: PpoConfig,
    /// `bootstrap_peers`.
    pub bootstrap_peers: Vec<String>,
}

/// Builds a complete, checked genesis config from a spec: `model.obs_dim`, `action`,
/// `param_count`, `actor_params` and `model_root` from rl; `max_msg_bytes` exactly one
/// message; `max_block_bytes` a block of `max_updates` messages.
///
/// # Errors
/// A section rl rejects, or a value chain's range checks reject.
pub fn build_config(spec: &GenesisSpec) -> Result<GenesisConfig, GenesisError> {
    use swarm_chain::genesis::{DifficultyConfig, LimitsConfig, ModelConfig as ChainModel};
    let env = ArmEnv::new(spec.arm.clone()).map_err(|e| rl_err("arm", e))?;
    let env_spec = env.spec();
    let action = match &env_spec.action {
        ActionSpace::Discrete(v) => ChainAction::Discrete(
            v.iter()
                .map(|&n| u32::try_from(n).unwrap_or(u32::MAX))
                .collect(),
        ),
        ActionSpace::Continuous(d) => {
            ChainAction::Continuous(u32::try_from(*d).unwrap_or(u32::MAX))
        }
    };
    let placeholder = ChainModel {
        obs_dim: u32::try_from(env_spec.obs_dim).unwrap_or(u32::MAX),
        action,
        hidden: spec.hidden.clone(),
        activation: spec.activation,
        init_seed: spec.init_seed,
        shared_layers: spec.shared_layers.clone(),
        conv: match (spec.arm.image(), &spec.conv_layers) {
            (None, None) => None,
            (Some(image), Some(layers)) => Some(chain_conv(image, layers, spec.spatial_softmax)),
            (image, _) => {
                return Err(bad(
                    "model.conv",
                    format!(
                        "conv layers need an arm with pixels and a pixel arm needs them (image {image:?})"
                    ),
                ));
            }
        },
        param_count: 2,
        actor_params: 1,
        model_root: swarm_chain::hash::ModelRoot::ZERO,
    };
    let asert = swarm_consensus::DifficultyParams::new(
        spec.target_block_ms,
        spec.half_life_ms,
        spec.pow_limit,
    )
    .map_err(swarm_chain::ChainError::from)?;
    let mut config = GenesisConfig {
        chain_name: spec.chain_name.clone(),
        timestamp_ms: spec.timestamp_ms,
        difficulty: DifficultyConfig {
            initial_target: spec.pow_limit,
            max_future_drift_ms: spec.max_future_drift_ms,
            asert,
        },
        limits: LimitsConfig {
            min_updates: spec.min_updates,
            max_updates: spec.max_updates,
            max_msg_bytes: u32::MAX,
            max_block_bytes: u32::MAX,
            max_update_norm: spec.max_update_norm,
            staleness_blocks: spec.staleness_blocks,
            max_norm_to_median: spec.max_norm_to_median,
            max_step_norm: spec.max_step_norm,
            max_samples: spec.max_samples,
            shares: spec.shares,
            lag_weights: spec.lag_weights.clone(),
        },
        model: placeholder,
        aggregation: spec.aggregation,
        codec: spec.codec,
        server_optimizer: spec.server_optimizer,
        arm: to_json(&spec.arm)?,
        ppo: to_json(&spec.ppo)?,
        bootstrap_peers: spec.bootstrap_peers.clone(),
    };
    let v = compute_values(&config)?;
    config.model.param_count = v.param_count;
    config.model.actor_params = v.actor_params;
    config.model.model_root = v
        .model_root
        .parse()
        .map_err(|_| bad("model.model_root", "computed root does not parse"))?;
    let msg = u32::try_from(v.min_msg_bytes)
        .map_err(|_| bad("limits.max_msg_bytes", "model too large"))?;
    config.limits.max_msg_bytes = msg;
    let block = u64::from(msg)
        .saturating_mul(u64::from(spec.max_updates))
        .saturating_add(swarm_chain::HEADER_LEN as u64 + 4);
    config.limits.max_block_bytes =
        u32::try_from(block).map_err(|_| bad("limits.max_block_bytes", "blocks too large"))?;
    config.check()?;
    Ok(config)
}

/// A section as JSON. Through text, not `to_value`: an f32 then keeps its shortest form
/// (`0.1`, not the f64 widening `0.10000000149011612`), which parses back to the same f32.
fn to_json<T: Serialize>(v: &T) -> Result<serde_json::Value, GenesisError> {
    let text = serde_json::to_string(v).map_err(|e| bad("(section)", e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| bad("(section)", e.to_string()))
}

/// The devnet's bound on one block's model step (`limits.max_step_norm`). Honest blocks
/// step ~2.8 (p50, a 3-node devnet) under a bound of 3; capping them at 2 costs nothing
/// measurable (simulation N = 3, int8, 16 seeds: median 2543 episodes per worker against
/// 2531; with 4 rounds a block 3837 against 4358) and takes a third off what a block of
/// a Byzantine miner's own updates can do (results/trust_scaled_median.md).
pub const DEVNET_MAX_STEP_NORM: f64 = 2.0;

/// The most updates a devnet block carries. The block's real budget is its bytes
/// (`limits.max_block_bytes`, this many messages of the devnet codec at the share cap:
/// 2.69 MB with int8, what 9 f32 updates took), so a swarm of up to 32 nodes gets every
/// node's update into each block; the count bounds the aggregation's work (a median over
/// 32 x 72 714 values) and how far `sqrt_scaled_median` can stretch a step (by at most
/// `sqrt(32 / n)`, and never past `max_step_norm`).
pub const DEVNET_MAX_UPDATES: u32 = 32;

/// The devnet's bound on an update's `samples` claim: far above what a pipelined worker
/// reports (512 env steps a round, at most 16 rounds an update), and 4096 of them fit a
/// u64 total.
pub const DEVNET_MAX_SAMPLES: u64 = 1 << 20;

/// The devnet's share rule (`limits.shares`): updates weigh their proof-of-work shares.
/// 2^6 shares per block interval across the swarm: an update of a node among 8 carries
/// ~8 (none at all once in ~3 000), among 3 ~21; at most 64 (10.75 KB, 3.7 % of an
/// update's 291 KB). A block weighing under 2^6, an interval of the swarm's shares,
/// takes a proportionally shorter step (`step_weight`): a miner with a fraction `f` of
/// the hashing moves the model at most `2 f` of the bound with a block of its own
/// updates (simulation, f = 0.1 resetting toward genesis: -4.0 success points at a full
/// interval against -10.4 at half of one; results/trust_step_weight.md). Honest blocks'
/// weight follows their memoryless intervals (a 3-node devnet: mean 71, median 58), and
/// so does the training their updates hold, so a short interval's block steps less.
pub const DEVNET_SHARES: ShareRule = ShareRule {
    ratio_log2: 6,
    max_per_update: 64,
    step_weight: Some(64),
};

/// The devnet's update codec: int8 with one f32 scale per 1024 values, 0.25 of f32's
/// payload bytes, and as fast to learn (sim, N = 3, 16 seeds, shares: median 2531 episodes
/// per worker against f32's 2441, geometric means 2452 against 2594; results/codec.md).
/// Top-k at a twentieth of the bytes learned 4-6x slower (each worker's support differs,
/// and the share-weighted median of updates that are zero where the others are not is
/// zero). Rand-k at a twentieth (14 300 values on the base's shared mask) learns as fast
/// as f32 in that setting (median 2444), but under the devnet's share-scaled step bound
/// (`step_weight`) it needed +27 % episodes (2793 against int8's 2197, 16 seeds): error
/// feedback piles about five rounds of progress onto each kept value, so its updates are
/// ~1/sqrt(0.2) longer and the bound cuts more of their step (a bound of 4.5 recovered part of it, not all:
/// results/codec.md).
pub const DEVNET_CODEC: swarm_chain::codec::UpdateCodec =
    swarm_chain::codec::UpdateCodec::Int8 { chunk: 1024 };

/// The devnet's worker clip: rl's lone clip (0.1) times the root of the tip block's update
/// count, at most 0.3 (rl's `SwarmClip`). Over 16 seeds in the sim (results/tuning.md,
/// "A clip that follows the swarm") it cut N = 3's episodes per worker from 1 772 to
/// 1 447 (1/2.00 of the lone 2 896) and N = 4's from 1 376 to 1 275, N = 8 unchanged
/// (its block step sits at `max_step_norm` whatever the clip), and a lone node is exactly
/// rl's PPO (its blocks hold one update).
pub const DEVNET_SWARM_CLIP: SwarmClip = SwarmClip {
    exponent: 0.5,
    max: 0.3,
};

/// The devnet's genesis (what the repo's genesis.json holds): rl's tuned arm and PPO
/// defaults with [`DEVNET_SWARM_CLIP`], and model, `sqrt_scaled_median` + sgd lr 1 (the
/// share-weighted median, which a Sybil with a minority of the hashing cannot move out of the honest values, times the
/// root of the effective update count: a lone node is exactly PPO, and N workers move the
/// model further per block than one, as fast as `sqrt_scaled_mean` honest-only, see
/// results/scaled_median.md), a 1 s block interval (rl's default
/// round trains in ~0.1 s; a shorter interval would grow the store by ~1 MB per block
/// several times a second), a 10 s ASERT half-life, 6 s future drift, a difficulty floor of
/// 2^20 expected hashes (`0x1e100000` = 2^236; ~0.1 s of one core), min 1 update (a lone node progresses), max
/// [`DEVNET_MAX_UPDATES`], staleness 2, the block step and sample claims bounded, updates weighed by shares and
/// sent as int8 with one scale per 1024 values ([`DEVNET_CODEC`]).
#[must_use]
pub fn devnet_spec(timestamp_ms: u64) -> GenesisSpec {
    let model = ModelConfig::default();
    GenesisSpec {
        chain_name: "swarm-rl-devnet".to_owned(),
        timestamp_ms,
        pow_limit: swarm_consensus::CompactTarget(0x1e10_0000),
        target_block_ms: 1_000,
        half_life_ms: 10_000,
        max_future_drift_ms: 6_000,
        min_updates: 1,
        max_updates: DEVNET_MAX_UPDATES,
        max_update_norm: 100.0,
        staleness_blocks: 2,
        max_norm_to_median: None,
        max_step_norm: Some(DEVNET_MAX_STEP_NORM),
        max_samples: Some(DEVNET_MAX_SAMPLES),
        shares: Some(DEVNET_SHARES),
        lag_weights: None,
        hidden: model
            .hidden
            .iter()
            .map(|&h| u32::try_from(h).unwrap_or(u32::MAX))
            .collect(),
        activation: match model.activation {
            Activation::Tanh => ChainActivation::Tanh,
            Activation::Relu => ChainActivation::Relu,
        },
        init_seed: 1,
        shared_layers: None,
        conv_layers: None,
        spatial_softmax: false,
        aggregation: swarm_chain::aggregate::AggregationRule::SqrtScaledMedian,
        codec: DEVNET_CODEC,
        server_optimizer: swarm_chain::state::ServerOptimizer::Sgd { lr: 1.0 },
        arm: ArmConfig::default(),
        ppo: PpoConfig {
            swarm_clip: Some(DEVNET_SWARM_CLIP),
            ..PpoConfig::default()
        },
        bootstrap_peers: Vec::new(),
    }
}
