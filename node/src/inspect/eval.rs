//! `eval`: loads the global model after a block and runs rl's deterministic evaluation on
//! a local arm built from genesis' task parameters (never a node's `--env` overrides), so
//! anyone can check that the chain's model really solves the chain's task.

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
) -> Result<EvalView, NodeError> {
    let header = src.header(id)?;
    let params = src.params(header.hash)?;
    let g = src.genesis();
    let policy = Policy::new(&g.spec, &g.model)?;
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
    })
}
