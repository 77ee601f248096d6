//! The genesis a simulation runs on: the devnet's (`swarm_worker::genesis::devnet_spec`,
//! what genesis.json holds) or a file, with optional overrides of the learning values
//! for tuning runs. Built through swarm-worker's `build_config` and `NodeGenesis`, which
//! the node loads genesis with, so the model, its initial state and every limit are
//! exactly what a node would load.

use std::path::Path;

use serde_json::Value;
use swarm_chain::aggregate::AggregationRule;
use swarm_chain::codec::UpdateCodec;
use swarm_chain::share::ShareRule;
use swarm_chain::state::ServerOptimizer;
use swarm_rl::config::PpoConfig;
use swarm_worker::genesis::{GenesisSpec, NodeGenesis, build_config, devnet_spec};

use crate::error::SimError;

/// A fixed genesis timestamp, so simulated chains (and their ids) are reproducible.
pub const SIM_GENESIS_MS: u64 = 1_800_000_000_000;

/// Changes to the devnet spec's learning values (all optional).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `aggregation`.
    pub aggregation: Option<AggregationRule>,
    /// `codec` (how updates travel).
    pub codec: Option<UpdateCodec>,
    /// `server_optimizer`.
    pub server_optimizer: Option<ServerOptimizer>,
    /// Fields merged into the `ppo` object (unknown names are errors).
    pub ppo: Option<serde_json::Map<String, Value>>,
    /// `model.hidden`.
    pub hidden: Option<Vec<u32>>,
    /// `model.shared_layers` (the rest stay private to each worker).
    pub shared_layers: Option<Vec<u32>>,
    /// `model.activation`.
    pub activation: Option<swarm_chain::genesis::Activation>,
    /// `arm.pixels`: observe an image of this side; `model.conv` becomes `conv_layers`,
    /// or [`swarm_worker::genesis::pixel_conv_layers`] without them.
    pub pixels: Option<u32>,
    /// `model.conv.layers` (with `pixels`).
    pub conv_layers: Option<Vec<swarm_rl::conv::ConvSpec>>,
    /// `model.conv.spatial_softmax` (with `pixels`).
    pub spatial_softmax: bool,
    /// `limits.min_updates`.
    pub min_updates: Option<u32>,
    /// `limits.max_updates`.
    pub max_updates: Option<u32>,
    /// `limits.staleness_blocks`.
    pub staleness_blocks: Option<u32>,
    /// `limits.lag_weights`.
    pub lag_weights: Option<Vec<u32>>,
    /// `limits.max_update_norm`.
    pub max_update_norm: Option<f64>,
    /// `limits.max_norm_to_median` (rule 6c).
    pub max_norm_to_median: Option<f64>,
    /// `limits.max_step_norm` (the bounded block step): `Some(None)` removes the
    /// devnet's bound, `Some(Some(s))` sets it to `s`.
    pub max_step_norm: Option<Option<f64>>,
    /// `limits.shares` (updates weighed by proof-of-work shares): `Some(None)` as the
    /// simulation's default (every update weighs 1), `Some(Some(rule))` to weigh by shares
    /// (the simulated workers then hash, see `NetworkConfig::share_nonces`).
    pub shares: Option<Option<ShareRule>>,
    /// `limits.shares.step_weight` (a block's step bound scaled by its weight), applied
    /// to the share rule when there is one.
    pub step_weight: Option<u32>,
}

impl Overrides {
    /// Applies the overrides to `spec`.
    ///
    /// # Errors
    /// `Config` when the merged `ppo` object does not parse as rl's `PpoConfig`.
    pub fn apply(&self, spec: &mut GenesisSpec) -> Result<(), SimError> {
        if let Some(a) = self.aggregation {
            spec.aggregation = a;
        }
        if let Some(c) = self.codec {
            spec.codec = c;
        }
        if let Some(o) = self.server_optimizer {
            spec.server_optimizer = o;
        }
        if let Some(fields) = &self.ppo {
            spec.ppo = merge_ppo(&spec.ppo, fields)?;
        }
        if let Some(h) = &self.hidden {
            spec.hidden.clone_from(h);
        }
        if let Some(l) = &self.shared_layers {
            spec.shared_layers = Some(l.clone());
        }
        if let Some(a) = self.activation {
            spec.activation = a;
        }
        if let Some(side) = self.pixels {
            spec.arm.pixels = side;
            spec.conv_layers = Some(
                self.conv_layers
                    .clone()
                    .unwrap_or_else(swarm_worker::genesis::pixel_conv_layers),
            );
            spec.spatial_softmax = self.spatial_softmax;
        }
        if let Some(n) = self.min_updates {
            spec.min_updates = n;
        }
        if let Some(n) = self.max_updates {
            spec.max_updates = n;
        }
        if let Some(n) = self.staleness_blocks {
            spec.staleness_blocks = n;
        }
        if let Some(w) = &self.lag_weights {
            spec.lag_weights = Some(w.clone());
        }
        if let Some(n) = self.max_update_norm {
            spec.max_update_norm = n;
        }
        if let Some(r) = self.max_norm_to_median {
            spec.max_norm_to_median = Some(r);
        }
        if let Some(s) = self.max_step_norm {
            spec.max_step_norm = s;
        }
        if let Some(r) = self.shares {
            spec.shares = r;
        }
        if let (Some(w), Some(rule)) = (self.step_weight, spec.shares.as_mut()) {
            rule.step_weight = Some(w);
        }
        Ok(())
    }

    /// The `min_updates` a rule needs, raised if the override asks for less (so e.g.
    /// `trimmed_mean(k=1)` is accepted without also spelling `min_updates`).
    fn fit_min_updates(spec: &mut GenesisSpec) {
        let need = u32::try_from(spec.aggregation.min_updates()).unwrap_or(u32::MAX);
        spec.min_updates = spec.min_updates.max(need);
        spec.max_updates = spec.max_updates.max(spec.min_updates);
    }
}

fn merge_ppo(
    base: &PpoConfig,
    fields: &serde_json::Map<String, Value>,
) -> Result<PpoConfig, SimError> {
    let mut v = serde_json::to_value(base).map_err(|e| SimError::config("ppo", e.to_string()))?;
    if let Value::Object(map) = &mut v {
        for (k, x) in fields {
            map.insert(k.clone(), x.clone());
        }
    }
    serde_json::from_value(v).map_err(|e| SimError::config("ppo", e.to_string()))
}

/// The share rule simulated chains weigh by when asked to: at the devnet's initial target
/// (a block per 2^20 hashes, which simulated timestamps keep) a share costs 2^4 hashes, so
/// an honest worker's [`crate::swarm::DEFAULT_SHARE_NONCES`] find about 32 shares, half the
/// devnet's cap: cheap to simulate, and each weight a count with little noise.
pub const SIM_SHARES: ShareRule = ShareRule {
    ratio_log2: 16,
    max_per_update: 64,
    step_weight: None,
};

/// The devnet genesis with `overrides` applied, at [`SIM_GENESIS_MS`], without its share
/// rule unless the overrides set one (every update then weighs 1, as before the rule
/// existed), with f32 updates unless the overrides set a codec, and with at most 8 updates
/// a block unless the overrides set `max_updates` (N = 16 and 32 ask for 32), so the
/// simulated chain ids, block orders and trajectories of earlier results still hold.
///
/// # Errors
/// An override that does not parse, or a genesis the node's checks reject.
pub fn devnet(overrides: &Overrides) -> Result<NodeGenesis, SimError> {
    let mut spec = devnet_spec(SIM_GENESIS_MS);
    spec.shares = None;
    spec.codec = swarm_chain::codec::UpdateCodec::F32;
    spec.max_updates = 8;
    overrides.apply(&mut spec)?;
    Overrides::fit_min_updates(&mut spec);
    Ok(NodeGenesis::from_config(build_config(&spec)?)?)
}

/// A genesis file, exactly as a node loads it.
///
/// # Errors
/// As `NodeGenesis::load`.
pub fn from_file(path: &Path) -> Result<NodeGenesis, SimError> {
    Ok(NodeGenesis::load(path)?)
}
