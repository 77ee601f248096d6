//! The Byzantine-worker runs: for each aggregation rule, the honest workers
//! alone (the reference) and the same honest workers (same seeds) with Byzantine workers
//! beside them, compared at the same round count, i.e. the same honest episodes per
//! worker.
//!
//! The reference runs until its global model reaches the threshold (or the budget); the
//! comparison point is that round plus `settle` rounds. Each side's figure is the mean
//! deterministic success over the evaluations in the last `settle` rounds, so a single
//! lucky or unlucky evaluation does not decide. Files: `byzantine.csv`, `byzantine.md`.

use std::fmt::Write as _;
use std::path::PathBuf;

use swarm_chain::aggregate::AggregationRule;

use crate::byzantine::Attack;
use crate::error::SimError;
use crate::genesis::{self, Overrides};
use crate::run::{StopRule, run_until};
use crate::swarm::{NetworkConfig, Swarm};

/// One grid: honest and Byzantine counts, rules, attacks.
#[derive(Debug, Clone)]
pub struct AttackGrid {
    /// Honest workers.
    pub honest: usize,
    /// Byzantine workers.
    pub byzantine: usize,
    /// Rules to compare.
    pub rules: Vec<AggregationRule>,
    /// Attacks.
    pub attacks: Vec<Attack>,
    /// Run seed.
    pub seed: u64,
    /// Evaluation, threshold and budget of the reference run.
    pub stop: StopRule,
    /// Rounds after the reference reaches the threshold; evaluations in this window are
    /// averaged.
    pub settle: u64,
    /// Genesis overrides (the rule is set per row on top of them).
    pub overrides: Overrides,
    /// Training threads.
    pub threads: usize,
}

/// One row: a rule under one attack, beside its honest-only reference.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AttackRow {
    /// The rule (`Display` form).
    pub rule: String,
    /// Honest workers.
    pub honest: usize,
    /// Byzantine workers.
    pub byzantine: usize,
    /// The attack.
    pub attack: &'static str,
    /// Rounds at the comparison point.
    pub rounds: u64,
    /// Honest episodes per honest worker there (attacked run).
    pub episodes_per_worker: f64,
    /// Honest-only mean success over the window.
    pub honest_only: f32,
    /// With the attackers.
    pub attacked: f32,
}

impl AttackRow {
    /// `attacked - honest_only`, in success-rate points (negative: the attack hurt).
    pub fn delta(&self) -> f32 {
        self.attacked - self.honest_only
    }
}

/// Mean success of a run's curve points after `from_round`.
fn window_mean(curve: &[crate::run::CurvePoint], from_round: u64) -> f32 {
    let xs: Vec<f32> = curve
        .iter()
        .filter(|p| p.round > from_round)
        .map(|p| p.success_rate)
        .collect();
    if xs.is_empty() {
        0.0
    } else {
        xs.iter().sum::<f32>() / xs.len() as f32
    }
}

/// What an attacked run did over the comparison window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Mean deterministic success over the window's evaluations.
    pub success: f32,
    /// Honest episodes per honest worker at the end.
    pub episodes_per_worker: f64,
    /// Blocks the Byzantine miner built.
    pub byzantine_blocks: u64,
    /// Aggregation weight of every block, summed.
    pub weight: u64,
    /// Of that, the Byzantine workers' updates'.
    pub byzantine_weight: u64,
    /// Updates in all blocks.
    pub updates: u64,
    /// Of those, the Byzantine workers'.
    pub byzantine_updates: u64,
    /// The largest share of one block's weight the Byzantine workers held (what a robust
    /// rule must keep under its breakdown point).
    pub byzantine_peak: f64,
}

/// Runs `net` on `genesis` for `rounds` rounds and returns the mean deterministic success
/// (`episodes` episodes from `eval_seed`) over the evaluations at `eval_at` (rounds in
/// `1..=rounds`), with the honest episodes per honest worker at the end.
///
/// # Errors
/// As [`Swarm::new`], [`Swarm::round`] and [`Swarm::evaluate`].
pub fn success_window(
    genesis: &swarm_worker::genesis::NodeGenesis,
    net: &NetworkConfig,
    rounds: u64,
    eval_at: &[u64],
    episodes: usize,
    eval_seed: u64,
) -> Result<Window, SimError> {
    let mut swarm = Swarm::new(genesis.clone(), net)?;
    let mut total = 0u64;
    let mut byzantine_blocks = 0u64;
    let (mut weight, mut byzantine_weight, mut updates, mut byzantine_updates) = (0, 0, 0, 0);
    let mut byzantine_peak = 0.0f64;
    let mut sum = 0.0f32;
    for round in 1..=rounds {
        let r = swarm.round()?;
        total += r.episodes;
        byzantine_blocks += u64::from(r.byzantine_block);
        weight += r.weight;
        byzantine_weight += r.byzantine_weight;
        updates += u64::from(r.updates);
        byzantine_updates += u64::from(r.byzantine_updates);
        if r.weight > 0 {
            byzantine_peak = byzantine_peak.max(r.byzantine_weight as f64 / r.weight as f64);
        }
        if eval_at.contains(&round) {
            sum += swarm.evaluate(episodes, eval_seed)?.success_rate;
        }
    }
    let n = eval_at
        .iter()
        .filter(|&&r| (1..=rounds).contains(&r))
        .count();
    Ok(Window {
        success: if n == 0 { 0.0 } else { sum / n as f32 },
        episodes_per_worker: total as f64 / net.workers as f64,
        byzantine_blocks,
        weight,
        byzantine_weight,
        updates,
        byzantine_updates,
        byzantine_peak,
    })
}

/// The honest-only reference of a comparison: run to the threshold, then `settle` rounds.
#[derive(Debug, Clone)]
pub struct Reference {
    /// The run up to the threshold (or the budget).
    pub reached: crate::run::RunResult,
    /// Rounds in all (threshold round + settle).
    pub total_rounds: u64,
    /// Mean success over the evaluations after the threshold round.
    pub honest_only: f32,
    /// The rounds evaluated in that window (the attacked runs evaluate the same ones).
    pub eval_at: Vec<u64>,
    /// The stop rule's evaluation, with the threshold switched off.
    pub fixed: StopRule,
}

/// Runs the honest-only reference of `net` on `g` (module docs).
///
/// # Errors
/// As [`run_until`].
pub fn reference_run(
    g: &swarm_worker::genesis::NodeGenesis,
    net: &NetworkConfig,
    stop: &StopRule,
    settle: u64,
) -> Result<Reference, SimError> {
    let mut reference = Swarm::new(g.clone(), net)?;
    let reached = run_until(&mut reference, net.seed, stop, |_| {})?;
    let fixed = StopRule {
        threshold: 2.0,
        max_steps_per_worker: u64::MAX,
        ..*stop
    };
    let total_rounds = reached.rounds + settle;
    let settle_from = reached.rounds;
    let every = fixed.eval_every.max(1);
    let mut curve = reached.curve.clone();
    for round in settle_from + 1..=total_rounds {
        reference.round()?;
        if round % every == 0 || round == total_rounds {
            let e = reference.evaluate(fixed.eval_episodes, fixed.eval_seed)?;
            curve.push(crate::run::CurvePoint {
                round,
                episodes_per_worker: 0.0,
                env_steps: 0,
                success_rate: e.success_rate,
                mean_return: e.mean_return,
                train_success_rate: 0.0,
            });
        }
    }
    let eval_at = (settle_from + 1..=total_rounds)
        .filter(|r| r % every == 0 || *r == total_rounds)
        .collect();
    Ok(Reference {
        honest_only: window_mean(&curve, settle_from),
        reached,
        total_rounds,
        eval_at,
        fixed,
    })
}

/// Runs `grid` for one rule: the reference, then each attack. `progress` sees each row.
///
/// # Errors
/// A genesis the rule cannot have (too few updates for it), or a failed run.
pub fn run_rule(
    grid: &AttackGrid,
    rule: AggregationRule,
    mut progress: impl FnMut(&AttackRow),
) -> Result<Vec<AttackRow>, SimError> {
    let overrides = Overrides {
        aggregation: Some(rule),
        ..grid.overrides.clone()
    };
    let g = genesis::devnet(&overrides)?;
    let net = |byzantine| NetworkConfig {
        byzantine,
        threads: grid.threads,
        ..NetworkConfig::honest(grid.honest, grid.seed)
    };
    let r = reference_run(&g, &net(None), &grid.stop, grid.settle)?;
    let mut rows = Vec::new();
    for &attack in &grid.attacks {
        let w = success_window(
            &g,
            &net(Some((grid.byzantine, attack))),
            r.total_rounds,
            &r.eval_at,
            r.fixed.eval_episodes,
            r.fixed.eval_seed,
        )?;
        let row = AttackRow {
            rule: rule.to_string(),
            honest: grid.honest,
            byzantine: grid.byzantine,
            attack: attack.name(),
            rounds: r.total_rounds,
            episodes_per_worker: w.episodes_per_worker,
            honest_only: r.honest_only,
            attacked: w.success,
        };
        progress(&row);
        rows.push(row);
    }
    Ok(rows)
}

/// Runs every rule of `grid`.
///
/// # Errors
/// As [`run_rule`].
pub fn run_grid(
    grid: &AttackGrid,
    mut progress: impl FnMut(&AttackRow),
) -> Result<Vec<AttackRow>, SimError> {
    let mut rows = Vec::new();
    for &rule in &grid.rules {
        rows.extend(run_rule(grid, rule, &mut progress)?);
    }
    Ok(rows)
}

/// The CSV header of [`csv`].
pub const CSV_HEADER: &str =
    "rule,honest,byzantine,attack,rounds,episodes_per_worker,honest_only,attacked,delta";

/// Rows as CSV (with header).
pub fn csv(rows: &[AttackRow]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.1},{:.3},{:.3},{:.3}",
            r.rule.replace(',', ";"),
            r.honest,
            r.byzantine,
            r.attack,
            r.rounds,
            r.episodes_per_worker,
            r.honest_only,
            r.attacked,
            r.delta()
        );
    }
    s
}

/// Rows as a markdown table; a robust rule passes when `|delta| <= 0.10`.
pub fn markdown(rows: &[AttackRow], note: &str) -> String {
    let mut s = String::from("# Byzantine workers\n\n");
    let _ = writeln!(s, "{note}\n");
    let _ = writeln!(
        s,
        "| rule | honest + byzantine | attack | rounds | honest episodes/worker (attacked run) | honest-only success | attacked success | delta (points) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} + {} | {} | {} | {:.0} | {:.1} % | {:.1} % | {:+.1} |",
            r.rule,
            r.honest,
            r.byzantine,
            r.attack,
            r.rounds,
            r.episodes_per_worker,
            r.honest_only * 100.0,
            r.attacked * 100.0,
            r.delta() * 100.0
        );
    }
    s
}

/// Where the full-size grid writes (`results/`).
pub fn default_out() -> PathBuf {
    PathBuf::from("results")
}
