//! Running a network until its global model reaches a success threshold: the loop the
//! experiment, the Byzantine runs and the tests share.
//!
//! Every `eval_every` rounds the tip's model is evaluated with rl's deterministic
//! `evaluate` over `eval_episodes` episodes from a fixed seed (the same episodes for
//! every run), and a [`CurvePoint`] is recorded. The run stops at the first evaluation at
//! or above `threshold`, or when the honest workers' env steps per worker reach the
//! budget. "Episodes per worker" counts the training episodes the honest workers finished
//! (the seed paper's measure), divided by their number.

use std::time::Instant;

use serde::Serialize;

use crate::error::SimError;
use crate::swarm::Swarm;

/// When to evaluate and when to stop.
#[derive(Debug, Clone, Copy)]
pub struct StopRule {
    /// Evaluate every this many rounds (>= 1).
    pub eval_every: u64,
    /// Deterministic evaluation episodes.
    pub eval_episodes: usize,
    /// Evaluation episode seed (fixed across runs: every run faces the same targets).
    pub eval_seed: u64,
    /// Stop at an evaluation success rate at or above this (> 1: never).
    pub threshold: f32,
    /// Stop when the honest env steps per worker reach this.
    pub max_steps_per_worker: u64,
}

impl Default for StopRule {
    /// The experiment's measure: 100 episodes, 90 %, every 5 rounds, 400 k steps per worker.
    fn default() -> Self {
        Self {
            eval_every: 5,
            eval_episodes: 100,
            eval_seed: 0x5eed_e7a1,
            threshold: 0.9,
            max_steps_per_worker: 400_000,
        }
    }
}

/// One evaluation of the global model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Rounds (blocks) so far.
    pub round: u64,
    /// Honest training episodes per honest worker so far.
    pub episodes_per_worker: f64,
    /// Honest env steps so far, all workers.
    pub env_steps: u64,
    /// Deterministic success rate of the global model.
    pub success_rate: f32,
    /// Its mean return.
    pub mean_return: f32,
    /// Success rate of the honest workers' training episodes in this round.
    pub train_success_rate: f32,
}

/// A finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// Honest workers.
    pub workers: usize,
    /// Run seed.
    pub seed: u64,
    /// Whether the threshold was reached.
    pub reached: bool,
    /// Rounds (blocks) run.
    pub rounds: u64,
    /// Honest training episodes per honest worker at the stop.
    pub episodes_per_worker: f64,
    /// Honest env steps, all workers, at the stop.
    pub env_steps: u64,
    /// Final evaluation.
    pub final_success_rate: f32,
    /// Whole run, wall seconds (training, chain and evaluation).
    pub wall_s: f64,
    /// Of which training.
    pub train_s: f64,
    /// Of which signing and block templates.
    pub chain_s: f64,
    /// Of which evaluation.
    pub eval_s: f64,
    /// Updates per block, averaged.
    pub mean_updates: f64,
    /// Fraction of included updates that were stale (base older than the parent).
    pub stale_share: f64,
    /// How often the highest (and the lowest) cosine linked an honest worker's update to
    /// its next one (`crate::linkage`), and chance; `None` when no worker published twice.
    pub linkage: Option<crate::linkage::LinkScore>,
    /// L2 norms of the honest blocks' model steps: median and 90th percentile (nearest
    /// rank), the distribution `limits.max_step_norm` is chosen from.
    pub step_norm_p50: f64,
    /// See `step_norm_p50`.
    pub step_norm_p90: f64,
    /// Largest honest block step.
    pub step_norm_max: f64,
    /// Blocks the Byzantine miner built.
    pub byzantine_blocks: u64,
    /// The learning curve.
    pub curve: Vec<CurvePoint>,
}

impl RunResult {
    /// Chain seconds as a share of training + chain seconds (evaluation is the
    /// experiment's, not the network's).
    pub fn chain_share(&self) -> f64 {
        let busy = self.train_s + self.chain_s;
        if busy > 0.0 { self.chain_s / busy } else { 0.0 }
    }

    /// Training seconds per round.
    pub fn train_s_per_round(&self) -> f64 {
        if self.rounds == 0 {
            0.0
        } else {
            self.train_s / self.rounds as f64
        }
    }
}

/// Runs `swarm` until `stop` says so; `seed` only labels the result. `on_eval` sees each
/// curve point as it is made (progress output).
///
/// # Errors
/// As [`Swarm::round`] and [`Swarm::evaluate`].
pub fn run_until(
    swarm: &mut Swarm,
    seed: u64,
    stop: &StopRule,
    mut on_eval: impl FnMut(&CurvePoint),
) -> Result<RunResult, SimError> {
    let started = Instant::now();
    let n = swarm.honest_workers();
    let every = stop.eval_every.max(1);
    let (mut train_s, mut chain_s, mut eval_s) = (0.0, 0.0, 0.0);
    let (mut episodes, mut env_steps, mut rounds) = (0u64, 0u64, 0u64);
    let (mut updates, mut stale) = (0u64, 0u64);
    let mut steps = Vec::new();
    let mut byzantine_blocks = 0u64;
    let mut curve = Vec::new();
    let mut reached = false;
    let mut final_success;
    loop {
        let r = swarm.round()?;
        rounds += 1;
        train_s += r.train_s;
        chain_s += r.chain_s;
        episodes += r.episodes;
        env_steps += r.env_steps;
        updates += u64::from(r.updates);
        stale += u64::from(r.stale);
        if r.byzantine_block {
            byzantine_blocks += 1;
        } else if r.updates > 0 {
            steps.push(r.step_norm);
        }
        let out_of_budget = env_steps / n as u64 >= stop.max_steps_per_worker;
        if rounds % every != 0 && !out_of_budget {
            continue;
        }
        let t = Instant::now();
        let eval = swarm.evaluate(stop.eval_episodes, stop.eval_seed)?;
        eval_s += t.elapsed().as_secs_f64();
        let point = CurvePoint {
            round: rounds,
            episodes_per_worker: episodes as f64 / n as f64,
            env_steps,
            success_rate: eval.success_rate,
            mean_return: eval.mean_return,
            train_success_rate: r.success_rate,
        };
        on_eval(&point);
        curve.push(point);
        final_success = eval.success_rate;
        if eval.success_rate >= stop.threshold {
            reached = true;
            break;
        }
        if out_of_budget {
            break;
        }
    }
    steps.sort_by(f64::total_cmp);
    let rank = |q: f64| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // a small index
        let i = ((steps.len() as f64 * q).ceil() as usize).saturating_sub(1);
        steps.get(i).copied().unwrap_or(0.0)
    };
    Ok(RunResult {
        step_norm_p50: rank(0.5),
        step_norm_p90: rank(0.9),
        step_norm_max: steps.last().copied().unwrap_or(0.0),
        byzantine_blocks,
        workers: n,
        seed,
        reached,
        rounds,
        episodes_per_worker: episodes as f64 / n as f64,
        env_steps,
        final_success_rate: final_success,
        wall_s: started.elapsed().as_secs_f64(),
        train_s,
        chain_s,
        eval_s,
        mean_updates: updates as f64 / rounds.max(1) as f64,
        stale_share: if updates == 0 {
            0.0
        } else {
            stale as f64 / updates as f64
        },
        linkage: swarm.linkage(),
        curve,
    })
}
