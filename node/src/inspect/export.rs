//! `model`: writes the global parameters after a block as raw little-endian f32 (the
//! layout rl's policy reads: actor then critic) and, beside them, `FILE.json` describing
//! that layout and which block the model belongs to.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use swarm_chain::genesis::{ActionSpace, Activation};
use swarm_chain::{BlockHash, ChainId, ModelRoot};

use super::source::Source;
use crate::NodeError;
use swarm_api::view::BlockId;

/// `FILE.json`: the parameter file's layout and provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelLayout {
    /// Always `"f32-le"`: `param_count` IEEE-754 singles, little-endian, no header.
    pub format: String,
    /// The parameter file.
    pub file: PathBuf,
    /// Its length in bytes (`param_count * 4`).
    pub bytes: u64,
    /// Values in the file.
    pub param_count: u32,
    /// The first `actor_params` are the actor's (MLP, then log-std if continuous).
    pub actor_params: u32,
    /// The rest are the critic's.
    pub critic_params: u32,
    /// Observation length.
    pub obs_dim: u32,
    /// Action space.
    pub action: ActionSpace,
    /// Hidden layer widths (actor and critic alike).
    pub hidden: Vec<u32>,
    /// The layers the file holds when genesis keeps the others private (DESIGN.md §3.9:
    /// the listed layers of the actor, then of the critic, concatenated); absent: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_layers: Option<Vec<u32>>,
    /// Hidden activation.
    pub activation: Activation,
    /// The convolutions before the hidden layers (image observations only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conv: Option<swarm_chain::genesis::ConvModel>,
    /// The chain.
    pub chain_id: ChainId,
    /// The block whose model this is.
    pub block: BlockHash,
    /// Its height.
    pub height: u64,
    /// The block header's model root (params and optimizer state).
    pub model_root: ModelRoot,
}

/// `FILE.json` beside `FILE`.
#[must_use]
pub fn layout_path(out: &Path) -> PathBuf {
    let mut p = OsString::from(out.as_os_str());
    p.push(".json");
    PathBuf::from(p)
}

/// Writes the model after block `id` to `out` and its layout to `out.json`.
///
/// # Errors
/// The block is not found, the source returns a vector of the wrong length, or a file
/// cannot be written.
pub fn export(src: &dyn Source, id: BlockId, out: &Path) -> Result<ModelLayout, NodeError> {
    let header = src.header(id)?;
    let params = src.params(header.hash)?;
    let model = &src.genesis().genesis.config().model;
    if usize::try_from(model.param_count).ok() != Some(params.len()) {
        return Err(NodeError::Internal(format!(
            "model of {} values, genesis says {}",
            params.len(),
            model.param_count
        )));
    }
    let mut bytes = Vec::with_capacity(params.len().saturating_mul(4));
    swarm_chain::encode::put_f32_slice(&mut bytes, &params);
    write(out, &bytes)?;
    let layout = ModelLayout {
        format: "f32-le".to_owned(),
        file: out.to_owned(),
        bytes: bytes.len() as u64,
        param_count: model.param_count,
        actor_params: model.actor_params,
        critic_params: model.param_count.saturating_sub(model.actor_params),
        obs_dim: model.obs_dim,
        action: model.action.clone(),
        hidden: model.hidden.clone(),
        shared_layers: model.shared_layers.clone(),
        activation: model.activation,
        conv: model.conv.clone(),
        chain_id: src.genesis().genesis.chain_id(),
        block: header.hash,
        height: header.height,
        model_root: header.model_root,
    };
    let json =
        serde_json::to_vec_pretty(&layout).map_err(|e| NodeError::Internal(e.to_string()))?;
    write(&layout_path(out), &json)?;
    Ok(layout)
}

/// Writes `bytes` to `path`, naming the file on failure.
///
/// # Errors
/// `Io` naming the file.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), NodeError> {
    std::fs::write(path, bytes).map_err(|source| NodeError::Io {
        context: format!("writing {}", path.display()),
        source,
    })
}
