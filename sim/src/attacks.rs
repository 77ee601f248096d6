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
) -> Result<(f32, f64), SimError> {
    let mut swarm = Swarm::new(genesis.clone(), net)?;
    let mut total = 0u64;
    let mut sum = 0.0f32;
    for round in 1..=rounds {
        total += swarm.round()?.episodes;
        if eval_at.contains(&round) {
            sum += swarm.evaluate(episodes, eval_seed)?.success_rate;
        }
    }
    let n = eval_at
        .iter()
        .filter(|&&r| (1..=rounds).contains(&r))
        .count();
    let mean = if n == 0 { 0.0 } else { sum / n as f32 };
    Ok((mean, total as f64 / net.workers as f64))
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
    // The reference: honest workers alone, to the threshold, then `settle` more rounds.
    let mut reference = Swarm::new(g.clone(), &net(None))?;
    let reached = run_until(&mut reference, grid.seed, &grid.stop, |_| {})?;
    let fixed = StopRule {
        threshold: 2.0,
        max_steps_per_worker: u64::MAX,
        ..grid.stop
    };
    let total_rounds = reached.rounds + grid.settle;
    let settle_from = reached.rounds;
    let extend = |swarm: &mut Swarm, done: u64| -> Result<Vec<crate::run::CurvePoint>, SimError> {
        let mut curve = Vec::new();
        for round in done + 1..=total_rounds {
            swarm.round()?;
            if round % fixed.eval_every.max(1) == 0 || round == total_rounds {
                let e = swarm.evaluate(fixed.eval_episodes, fixed.eval_seed)?;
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
        Ok(curve)
    };
    let mut ref_curve = reached.curve.clone();
    ref_curve.extend(extend(&mut reference, reached.rounds)?);
    let honest_only = window_mean(&ref_curve, settle_from);

    let eval_at: Vec<u64> = (settle_from + 1..=total_rounds)
        .filter(|r| r % fixed.eval_every.max(1) == 0 || *r == total_rounds)
        .collect();
    let mut rows = Vec::new();
    for &attack in &grid.attacks {
        let (attacked, episodes_per_worker) = success_window(
            &g,
            &net(Some((grid.byzantine, attack))),
            total_rounds,
            &eval_at,
            fixed.eval_episodes,
            fixed.eval_seed,
        )?;
        let row = AttackRow {
            rule: rule.to_string(),
            honest: grid.honest,
            byzantine: grid.byzantine,
            attack: attack.name(),
            rounds: total_rounds,
            episodes_per_worker,
            honest_only,
            attacked,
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
