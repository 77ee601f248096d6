//! `eval`: loads the global model after a block and runs rl's deterministic evaluation on
//! a local arm built from genesis' task parameters (never a node's `--env` overrides), so
//! anyone can check that the chain's model really solves the chain's task.
//!
//! Under a genesis that keeps layers private (`model.shared_layers`) the chain holds only
//! the shared ones: the model evaluated is the chain's shared layers with a node's own
//! private layers (`--private-layers`, its data dir's `private_layers.bin`) or, without
//! one, genesis's untrained initial ones, and the result says which.

use std::path::Path;

use serde::{Deserialize, Serialize};
use swarm_chain::BlockHash;
use swarm_rl::arm::ArmEnv;
use swarm_rl::policy::Policy;
use swarm_rl::round::evaluate;

use super::source::Source;
use crate::NodeError;
use swarm_api::view::{BlockId, f32_short};

/// The result of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalView {
    /// The block whose model was evaluated.
    pub block: BlockHash,
    /// Its height.
    pub height: u64,
    /// Episodes run.
    pub episodes: usize,
    /// Seed of the episodes' start states.
    pub seed: u64,
    /// Fraction of episodes that reached the goal.
    #[serde(serialize_with = "f32_short")]
    pub success_rate: f32,
    /// Mean undiscounted return.
    #[serde(serialize_with = "f32_short")]
    pub mean_return: f32,
    /// Mean episode length in steps.
    #[serde(serialize_with = "f32_short")]
    pub mean_length: f32,
    /// What was evaluated when genesis keeps layers private: `"all layers from the
    /// chain"`, or the chain's shared layers with whose private ones.
    pub layers: String,
}

/// Evaluates the model after block `id` over `episodes` deterministic episodes.
///
/// # Errors
/// The block is not found, or rl rejects the model or the arm.
pub fn eval(
    src: &dyn Source,
    id: BlockId,
    episodes: usize,
    seed: u64,
    private: Option<&Path>,
) -> Result<EvalView, NodeError> {
    let header = src.header(id)?;
    let shared = src.params(header.hash)?;
    let g = src.genesis();
    let policy = Policy::new(&g.spec, &g.model)?;
    let (params, layers) = if g.layers.is_all() {
        if private.is_some() {
            return Err(NodeError::Usage(
                "--private-layers: this genesis shares every layer".to_owned(),
            ));
        }
        (shared, "all layers from the chain".to_owned())
    } else {
        let (mut full, from) = match private {
            Some(path) => {
                let (full, found) = crate::own_layers::full_with(path, g)?;
                if !found {
                    return Err(NodeError::Usage(format!(
                        "--private-layers {}: no such file",
                        path.display()
                    )));
                }
                (full, format!("private layers from {}", path.display()))
            }
            None => (
                g.initial_full()
                    .map_err(|e| NodeError::Usage(e.to_string()))?,
                "genesis's untrained private layers (a node's own: --private-layers \
                 DATA_DIR/private_layers.bin)"
                    .to_owned(),
            ),
        };
        g.layers.scatter(&shared, &mut full);
        let shared_list = g
            .genesis
            .config()
            .model
            .shared_layers
            .clone()
            .unwrap_or_default();
        (
            full,
            format!("shared layers {shared_list:?} from the chain, {from}"),
        )
    };
    let mut env = ArmEnv::new(g.arm.clone())?;
    let stats = evaluate(&policy, &params, &mut env, episodes, seed)?;
    Ok(EvalView {
        block: header.hash,
        height: header.height,
        episodes: stats.episodes,
        seed,
        success_rate: stats.success_rate,
        mean_return: stats.mean_return,
        mean_length: stats.mean_length,
        layers,
    })
}
