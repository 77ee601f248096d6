//! The Byzantine-miner grid: how much a miner that builds a share `f` of the blocks from
//! its own updates (through the real template, so every block is valid) costs the honest
//! workers, for each genesis configuration, attack and seed.
//!
//! Per configuration and seed, the honest-only reference runs to the threshold and
//! `settle` rounds beyond ([`reference_run`]); each attacked run (same seeds, the
//! miner's blocks decided by a stream of its own) is measured at the same rounds, so at
//! the same honest episodes per worker. A row's figure is the mean deterministic success
//! over the window's evaluations. The report gives medians over seeds; the reference's
//! episodes to the threshold show what a defence costs when nobody attacks. Files:
//! `trust.csv` (every run), `trust.md` (medians), `trust.svg` (damage against `f`).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use crate::attacks::{reference_run, success_window};
use crate::error::SimError;
use crate::experiment::median;
use crate::genesis::{self, Overrides};
use crate::miner::MinerAttack;
use crate::run::StopRule;
use crate::swarm::NetworkConfig;

/// A genesis configuration of the grid, by name.
#[derive(Debug, Clone)]
pub struct TrustConfig {
    /// Its name in the report.
    pub name: String,
    /// Its changes to the devnet genesis.
    pub overrides: Overrides,
}

/// The grid.
#[derive(Debug, Clone)]
pub struct TrustGrid {
    /// Honest workers.
    pub honest: usize,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Shares of the blocks the miner builds (0 is the reference itself).
    pub shares: Vec<f64>,
    /// What its blocks aim at.
    pub attacks: Vec<MinerAttack>,
    /// Genesis configurations.
    pub configs: Vec<TrustConfig>,
    /// The reference's stop rule.
    pub stop: StopRule,
    /// Rounds after the reference's threshold round; the window's evaluations are averaged.
    pub settle: u64,
    /// Training threads.
    pub threads: usize,
}

/// One attacked run beside its reference.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TrustRow {
    /// Configuration name.
    pub config: String,
    /// Run seed.
    pub seed: u64,
    /// The attack.
    pub attack: &'static str,
    /// The miner's share of the blocks (asked for).
    pub share: f64,
    /// Rounds run.
    pub rounds: u64,
    /// Blocks the miner built (the share it got).
    pub byzantine_blocks: u64,
    /// Honest episodes per worker the reference needed to reach the threshold.
    pub reference_episodes: f64,
    /// Honest-only mean success over the window.
    pub honest_only: f32,
    /// With the miner.
    pub attacked: f32,
}

impl TrustRow {
    /// `attacked - honest_only` in success-rate points (negative: the miner hurt).
    pub fn delta(&self) -> f32 {
        self.attacked - self.honest_only
    }
}

/// Runs the grid; `progress` sees each row as it is made.
///
/// # Errors
/// A configuration genesis cannot have, or a failed run.
pub fn run_trust(
    grid: &TrustGrid,
    mut progress: impl FnMut(&TrustRow),
) -> Result<Vec<TrustRow>, SimError> {
    let mut rows = Vec::new();
    for config in &grid.configs {
        let g = genesis::devnet(&config.overrides)?;
        for &seed in &grid.seeds {
            let net = |miner| NetworkConfig {
                threads: grid.threads,
                byzantine_miner: miner,
                ..NetworkConfig::honest(grid.honest, seed)
            };
            let r = reference_run(&g, &net(None), &grid.stop, grid.settle)?;
            let row = |attack: MinerAttack, share, rounds, blocks, attacked| TrustRow {
                config: config.name.clone(),
                seed,
                attack: attack.name(),
                share,
                rounds,
                byzantine_blocks: blocks,
                reference_episodes: r.reached.episodes_per_worker,
                honest_only: r.honest_only,
                attacked,
            };
            for &attack in &grid.attacks {
                for &share in &grid.shares {
                    let out = if share > 0.0 {
                        let w = success_window(
                            &g,
                            &net(Some((share, attack))),
                            r.total_rounds,
                            &r.eval_at,
                            r.fixed.eval_episodes,
                            r.fixed.eval_seed,
                        )?;
                        row(attack, share, r.total_rounds, w.byzantine_blocks, w.success)
                    } else {
                        row(attack, 0.0, r.total_rounds, 0, r.honest_only)
                    };
                    progress(&out);
                    rows.push(out);
                }
            }
        }
    }
    Ok(rows)
}

/// The CSV header of [`csv`].
pub const CSV_HEADER: &str = "config,seed,attack,share,rounds,byzantine_blocks,reference_episodes,honest_only,attacked,delta";

/// Every row as CSV (with header).
pub fn csv(rows: &[TrustRow]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{:.1},{:.3},{:.3},{:.3}",
            r.config,
            r.seed,
            r.attack,
            r.share,
            r.rounds,
            r.byzantine_blocks,
            r.reference_episodes,
            r.honest_only,
            r.attacked,
            r.delta()
        );
    }
    s
}

/// Median over seeds of one (config, attack, share) cell.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Configuration name.
    pub config: String,
    /// Attack.
    pub attack: &'static str,
    /// Asked share.
    pub share: f64,
    /// Median delta (points, negative: harm).
    pub delta: f64,
    /// Worst seed's delta.
    pub worst: f64,
    /// Share of the blocks the miner actually built, over all seeds.
    pub built: f64,
    /// Seeds.
    pub seeds: usize,
}

/// The medians of `rows`, in grid order.
pub fn cells(rows: &[TrustRow]) -> Vec<Cell> {
    let mut out: Vec<Cell> = Vec::new();
    for r in rows {
        if out
            .iter()
            .any(|c| c.config == r.config && c.attack == r.attack && c.share == r.share)
        {
            continue;
        }
        let same: Vec<&TrustRow> = rows
            .iter()
            .filter(|x| x.config == r.config && x.attack == r.attack && x.share == r.share)
            .collect();
        let deltas: Vec<f64> = same.iter().map(|x| f64::from(x.delta())).collect();
        let blocks: u64 = same.iter().map(|x| x.byzantine_blocks).sum();
        let rounds: u64 = same.iter().map(|x| x.rounds).sum();
        out.push(Cell {
            config: r.config.clone(),
            attack: r.attack,
            share: r.share,
            delta: median(&deltas),
            worst: deltas.iter().copied().fold(f64::INFINITY, f64::min),
            built: blocks as f64 / rounds.max(1) as f64,
            seeds: same.len(),
        });
    }
    out
}

/// The medians as a markdown report: a reference table per configuration, then the
/// damage table.
pub fn markdown(rows: &[TrustRow], note: &str) -> String {
    let mut s = String::from("# Byzantine miners\n\n");
    let _ = writeln!(s, "{note}\n");
    let _ = writeln!(s, "## Honest-only cost of each configuration\n");
    let _ = writeln!(
        s,
        "| config | seeds | median episodes per worker to the threshold | median window success |"
    );
    let _ = writeln!(s, "|---|---|---|---|");
    let mut seen: Vec<&str> = Vec::new();
    for r in rows {
        if seen.contains(&r.config.as_str()) {
            continue;
        }
        seen.push(&r.config);
        let mut per_seed: Vec<&TrustRow> = rows.iter().filter(|x| x.config == r.config).collect();
        per_seed.dedup_by_key(|x| x.seed);
        let eps: Vec<f64> = per_seed.iter().map(|x| x.reference_episodes).collect();
        let ok: Vec<f64> = per_seed.iter().map(|x| f64::from(x.honest_only)).collect();
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} | {:.1} % |",
            r.config,
            per_seed.len(),
            median(&eps),
            median(&ok) * 100.0
        );
    }
    let _ = writeln!(
        s,
        "\n## Damage (median over seeds of attacked minus honest-only success)\n"
    );
    let _ = writeln!(
        s,
        "| config | attack | f asked | f built | median delta (points) | worst seed |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for c in cells(rows).iter().filter(|c| c.share > 0.0) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:+.1} | {:+.1} |",
            c.config,
            c.attack,
            c.share,
            c.built,
            c.delta * 100.0,
            c.worst * 100.0
        );
    }
    s
}

fn plot_err(e: impl std::fmt::Display) -> SimError {
    SimError::Plot(e.to_string())
}

/// Damage curves: median delta (points) against the miner's share, one line per
/// configuration and attack.
///
/// # Errors
/// `Plot` if drawing or writing fails.
pub fn svg(path: &Path, rows: &[TrustRow]) -> Result<(), SimError> {
    let cells = cells(rows);
    let max_f = cells
        .iter()
        .map(|c| c.share)
        .fold(0.0f64, f64::max)
        .max(0.01);
    let min_d = cells
        .iter()
        .map(|c| c.delta * 100.0)
        .fold(0.0f64, f64::min)
        .min(-10.0);
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Byzantine miner: success lost against its share of blocks",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max_f * 1.05, (min_d - 5.0)..10.0)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("share of blocks the attacker mines (f)")
        .y_desc("success change (points, median over seeds)")
        .draw()
        .map_err(plot_err)?;
    let mut lines: Vec<(String, &'static str)> = Vec::new();
    for c in &cells {
        if !lines.iter().any(|(n, a)| *n == c.config && *a == c.attack) {
            lines.push((c.config.clone(), c.attack));
        }
    }
    for (i, (config, attack)) in lines.iter().enumerate() {
        let color = crate::plot::palette(i);
        let pts: Vec<(f64, f64)> = cells
            .iter()
            .filter(|c| c.config == *config && c.attack == *attack)
            .map(|c| (c.share, c.delta * 100.0))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(plot_err)?
            .label(format!("{config} / {attack}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}
