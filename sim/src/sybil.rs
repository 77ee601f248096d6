//! The Sybil grid: an attacker with a share `beta` of the swarm's compute, signing with `K`
//! pseudonyms a round and publishing before the honest workers, against each genesis
//! configuration and seed: how much aggregation weight it gets in honest blocks and what
//! that costs the honest workers.
//!
//! Pseudonyms are free, so without a share rule each of the `K` updates weighs as much as
//! an honest worker's and `beta` does not matter (those configurations run one `beta`).
//! With one, every simulated worker hashes for its update's shares through the consensus
//! share rule (`swarm_chain::share::mine`, checked by the template as validators check
//! it): an honest worker `share_nonces` nonces a round, the attacker `beta / (1 - beta)`
//! times all honest hashing, split evenly over its pseudonyms, and the miner offers the
//! template the heaviest updates first, as the node's does. Measured as the trust grid
//! is (`crate::attacks::reference_run`: the honest-only run to the threshold and `settle`
//! rounds beyond; the attacked run at the same rounds); a row also gives the attacker's
//! share of all block weight and of all block slots. Under a share rule the attacker also
//! runs in bursts: every other round, with both rounds' hashing in one block, the most
//! the consensus weight window (shares on the block's parent and grandparent) allows. Files: `sybil.csv`, `sybil.md`,
//! `sybil.svg`.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use crate::attacks::{reference_run, success_window};
use crate::byzantine::Attack;
use crate::error::SimError;
use crate::experiment::median;
use crate::genesis;
use crate::run::StopRule;
use crate::swarm::NetworkConfig;
use crate::trust::TrustConfig;

/// The grid.
#[derive(Debug, Clone)]
pub struct SybilGrid {
    /// Honest workers.
    pub honest: usize,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// The attacker's shares of all compute (`beta`, each in (0, 1)).
    pub computes: Vec<f64>,
    /// Pseudonyms it signs with a round (`K`).
    pub pseudonyms: Vec<usize>,
    /// What its updates carry.
    pub attacks: Vec<Attack>,
    /// Its timings: steady (every round) and burst (every other round, with both rounds'
    /// hashing; `NetworkConfig::byzantine_burst`).
    pub bursts: Vec<bool>,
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
pub struct SybilRow {
    /// Configuration name.
    pub config: String,
    /// Run seed.
    pub seed: u64,
    /// The attack.
    pub attack: &'static str,
    /// The attacker's share of all compute; `None` where nothing weighs compute.
    pub compute: Option<f64>,
    /// Its pseudonyms a round.
    pub pseudonyms: usize,
    /// It published every other round with two rounds' hashing.
    pub burst: bool,
    /// Rounds run.
    pub rounds: u64,
    /// Honest episodes per worker the reference needed to reach the threshold.
    pub reference_episodes: f64,
    /// Honest-only mean success over the window.
    pub honest_only: f32,
    /// With the attacker.
    pub attacked: f32,
    /// Its share of the aggregation weight of all blocks.
    pub weight_share: f64,
    /// Its share of the updates in all blocks.
    pub slot_share: f64,
    /// The largest share of one block's weight it held.
    pub peak_share: f64,
}

impl SybilRow {
    /// `attacked - honest_only` in success-rate points (negative: the attacker hurt).
    pub fn delta(&self) -> f32 {
        self.attacked - self.honest_only
    }
}

/// `part / whole`, 0 for an empty whole.
fn ratio(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

/// Runs the grid; `progress` sees each row as it is made.
///
/// # Errors
/// A compute outside (0, 1), a configuration genesis cannot have, or a failed run.
pub fn run_sybil(
    grid: &SybilGrid,
    mut progress: impl FnMut(&SybilRow),
) -> Result<Vec<SybilRow>, SimError> {
    if let Some(b) = grid.computes.iter().find(|b| !(**b > 0.0 && **b < 1.0)) {
        return Err(SimError::config("computes", format!("{b} not in (0, 1)")));
    }
    let mut rows = Vec::new();
    for config in &grid.configs {
        let g = genesis::devnet(&config.overrides)?;
        let weighed = g.genesis.limits().shares.is_some();
        let computes: Vec<Option<f64>> = if weighed {
            grid.computes.iter().copied().map(Some).collect()
        } else {
            vec![grid.computes.first().copied()]
        };
        // Timing only matters where hashing does.
        let bursts: Vec<bool> = if weighed {
            grid.bursts.clone()
        } else {
            vec![false]
        };
        for &seed in &grid.seeds {
            let base = NetworkConfig {
                threads: grid.threads,
                ..NetworkConfig::honest(grid.honest, seed)
            };
            let r = reference_run(&g, &base, &grid.stop, grid.settle)?;
            for &attack in &grid.attacks {
                for (&compute, &k, &burst) in grid_points(&computes, &grid.pseudonyms, &bursts) {
                    let net = NetworkConfig {
                        byzantine: Some((k, attack)),
                        byzantine_compute: compute,
                        byzantine_burst: burst,
                        ..base.clone()
                    };
                    let w = success_window(
                        &g,
                        &net,
                        r.total_rounds,
                        &r.eval_at,
                        r.fixed.eval_episodes,
                        r.fixed.eval_seed,
                    )?;
                    let row = SybilRow {
                        config: config.name.clone(),
                        seed,
                        attack: attack.name(),
                        compute: compute.filter(|_| weighed),
                        pseudonyms: k,
                        burst,
                        rounds: r.total_rounds,
                        reference_episodes: r.reached.episodes_per_worker,
                        honest_only: r.honest_only,
                        attacked: w.success,
                        weight_share: ratio(w.byzantine_weight, w.weight),
                        slot_share: ratio(w.byzantine_updates, w.updates),
                        peak_share: w.byzantine_peak,
                    };
                    progress(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

/// The CSV header of [`csv`].
pub const CSV_HEADER: &str = "config,seed,attack,compute,pseudonyms,timing,rounds,reference_episodes,honest_only,attacked,delta,weight_share,slot_share,peak_share";

/// A timing as the reports print it.
#[must_use]
pub fn timing(burst: bool) -> &'static str {
    if burst { "burst" } else { "steady" }
}

/// Every (compute, pseudonyms, timing) of the grid, in that nesting order.
fn grid_points<'a>(
    computes: &'a [Option<f64>],
    pseudonyms: &'a [usize],
    bursts: &'a [bool],
) -> impl Iterator<Item = (&'a Option<f64>, &'a usize, &'a bool)> {
    computes.iter().flat_map(move |c| {
        pseudonyms
            .iter()
            .flat_map(move |k| bursts.iter().map(move |b| (c, k, b)))
    })
}

/// `beta` as the reports print it (`-` where compute does not count).
#[must_use]
pub fn compute_label(c: Option<f64>) -> String {
    c.map_or_else(|| "-".to_owned(), |b| b.to_string())
}

/// Every row as CSV (with header).
pub fn csv(rows: &[SybilRow]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{:.1},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4}",
            r.config,
            r.seed,
            r.attack,
            compute_label(r.compute),
            r.pseudonyms,
            timing(r.burst),
            r.rounds,
            r.reference_episodes,
            r.honest_only,
            r.attacked,
            r.delta(),
            r.weight_share,
            r.slot_share,
            r.peak_share
        );
    }
    s
}

/// Medians over seeds of one (config, attack, compute, pseudonyms) cell.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Configuration name.
    pub config: String,
    /// Attack.
    pub attack: &'static str,
    /// The attacker's compute share.
    pub compute: Option<f64>,
    /// Its pseudonyms a round.
    pub pseudonyms: usize,
    /// Its timing.
    pub burst: bool,
    /// Median delta (points, negative: harm).
    pub delta: f64,
    /// Worst seed's delta.
    pub worst: f64,
    /// Median share of the block weight it got.
    pub weight_share: f64,
    /// Largest share of the block weight it got on any seed.
    pub weight_max: f64,
    /// Median share of the block slots.
    pub slot_share: f64,
    /// Largest share of one block's weight on any seed.
    pub peak_share: f64,
    /// Seeds.
    pub seeds: usize,
}

/// The medians of `rows`, in grid order.
pub fn cells(rows: &[SybilRow]) -> Vec<Cell> {
    let key = |r: &SybilRow| {
        (
            r.config.clone(),
            r.attack,
            r.compute.map(f64::to_bits),
            r.pseudonyms,
            r.burst,
        )
    };
    let mut out: Vec<Cell> = Vec::new();
    let mut seen = Vec::new();
    for r in rows {
        if seen.contains(&key(r)) {
            continue;
        }
        seen.push(key(r));
        let same: Vec<&SybilRow> = rows.iter().filter(|x| key(x) == key(r)).collect();
        let of = |f: fn(&SybilRow) -> f64| same.iter().map(|x| f(x)).collect::<Vec<f64>>();
        let deltas = of(|x| f64::from(x.delta()));
        let weights = of(|x| x.weight_share);
        out.push(Cell {
            config: r.config.clone(),
            attack: r.attack,
            compute: r.compute,
            pseudonyms: r.pseudonyms,
            burst: r.burst,
            delta: median(&deltas),
            worst: deltas.iter().copied().fold(f64::INFINITY, f64::min),
            weight_share: median(&weights),
            weight_max: weights.iter().copied().fold(0.0, f64::max),
            slot_share: median(&of(|x| x.slot_share)),
            peak_share: of(|x| x.peak_share).into_iter().fold(0.0, f64::max),
            seeds: same.len(),
        });
    }
    out
}

/// The medians as a markdown report.
pub fn markdown(rows: &[SybilRow], note: &str) -> String {
    let mut s = String::from("# Sybil attackers\n\n");
    let _ = writeln!(s, "{note}\n");
    let _ = writeln!(
        s,
        "| config | attack | compute beta | pseudonyms K | timing | weight share (median, max) | most of one block | slot share | median delta (points) | worst seed |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
    for c in cells(rows) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.3}, {:.3} | {:.3} | {:.3} | {:+.1} | {:+.1} |",
            c.config,
            c.attack,
            compute_label(c.compute),
            c.pseudonyms,
            timing(c.burst),
            c.weight_share,
            c.weight_max,
            c.peak_share,
            c.slot_share,
            c.delta * 100.0,
            c.worst * 100.0
        );
    }
    s
}

fn plot_err(e: impl std::fmt::Display) -> SimError {
    SimError::Plot(e.to_string())
}

/// The attacker's weight share against its compute share, one line per configuration,
/// attack and pseudonym count, beside the line `weight = compute` the design aims at.
///
/// # Errors
/// `Plot` if drawing or writing fails.
pub fn svg(path: &Path, rows: &[SybilRow]) -> Result<(), SimError> {
    let cells: Vec<Cell> = cells(rows)
        .into_iter()
        .filter(|c| c.compute.is_some())
        .collect();
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Sybil: aggregation weight against compute, by pseudonyms a round",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..0.5f64, 0.0..0.6f64)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("attacker's share of all compute (beta)")
        .y_desc("its share of block weight (median over seeds)")
        .draw()
        .map_err(plot_err)?;
    chart
        .draw_series(LineSeries::new(
            vec![(0.0, 0.0), (0.5, 0.5)],
            BLACK.mix(0.4).stroke_width(1),
        ))
        .map_err(plot_err)?
        .label("weight = compute")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.4)));
    let mut lines: Vec<(String, &'static str, usize, bool)> = Vec::new();
    for c in &cells {
        let line = (c.config.clone(), c.attack, c.pseudonyms, c.burst);
        if !lines.contains(&line) {
            lines.push(line);
        }
    }
    for (i, (config, attack, k, burst)) in lines.iter().enumerate() {
        let color = crate::plot::palette(i);
        let pts: Vec<(f64, f64)> = cells
            .iter()
            .filter(|c| {
                c.config == *config
                    && c.attack == *attack
                    && c.pseudonyms == *k
                    && c.burst == *burst
            })
            .filter_map(|c| c.compute.map(|b| (b, c.weight_share)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(plot_err)?
            .label(format!("{config} / {attack} / K={k} / {}", timing(*burst)))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(plot_err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}
