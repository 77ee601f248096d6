//! The experiment (do more workers make each one learn from fewer episodes?): for each
//! worker count N and seed, one simulated run until the global model reaches the
//! threshold; per-run rows, learning curves, a per-N summary beside the seed paper's
//! figures, and the SVG plot.
//!
//! Files (in the output directory): `experiment.csv` (one row per run, appended as runs
//! finish so a cut-short experiment keeps what it did), `experiment_curves.csv` (every
//! evaluation of every run), `experiment.md` (the summary) and `experiment.svg`.

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use swarm_worker::genesis::NodeGenesis;

use crate::error::SimError;
use crate::run::{RunResult, StopRule, run_until};
use crate::swarm::{ArmSpread, DpNoise, NetworkConfig, Swarm};

/// The grid and how each run stops.
#[derive(Debug, Clone)]
pub struct ExperimentConfig {
    /// Worker counts (1 = a solo node).
    pub workers: Vec<usize>,
    /// Run seeds.
    pub seeds: Vec<u64>,
    /// Evaluation and budget.
    pub stop: StopRule,
    /// Fraction of updates that arrive a block late.
    pub late_fraction: f64,
    /// Rounds each worker trains per block (`NetworkConfig::rounds_per_block`).
    pub rounds_per_block: usize,
    /// What a worker does while a block is mined (`NetworkConfig::pipeline`).
    pub pipeline: crate::swarm::Pipeline,
    /// Train-ahead from the foreseen block (`NetworkConfig::foresight`).
    pub foresight: Option<f64>,
    /// Share of rounds a worker holds its update back (`NetworkConfig::hold_fraction`).
    pub hold_fraction: f64,
    /// Training threads.
    pub threads: usize,
    /// Differential privacy at every worker (`NetworkConfig::dp`).
    pub dp: Option<DpNoise>,
    /// Robots that differ (`NetworkConfig::arm_spread`).
    pub arm_spread: Option<ArmSpread>,
    /// Where the files go.
    pub out: PathBuf,
}

/// One row of `experiment.csv`. The block step's median and 90th percentile norms show
/// whether `limits.max_step_norm` cut the steps of a run; `linkage` is how often the
/// highest cosine tied a worker's update to its next one (`crate::linkage`), then the
/// lowest, beside chance (all three empty when no worker published twice).
pub const CSV_HEADER: &str = "workers,seed,reached,episodes_per_worker,env_steps,blocks,wall_s,train_s,chain_s,eval_s,chain_share,train_s_per_round,updates_per_block,stale_share,final_success,step_p50,step_p90,linkage,anti_linkage,linkage_chance";

/// `r` as a CSV row (no newline).
pub fn csv_row(r: &RunResult) -> String {
    let link = r.linkage.map_or_else(
        || ",,".to_owned(),
        |l| format!("{:.3},{:.3},{:.3}", l.cosine, l.anti_cosine, l.chance),
    );
    format!(
        "{},{},{},{:.1},{},{},{:.2},{:.2},{:.3},{:.2},{:.4},{:.4},{:.2},{:.3},{:.2},{:.3},{:.3},{link}",
        r.workers,
        r.seed,
        r.reached,
        r.episodes_per_worker,
        r.env_steps,
        r.rounds,
        r.wall_s,
        r.train_s,
        r.chain_s,
        r.eval_s,
        r.chain_share(),
        r.train_s_per_round(),
        r.mean_updates,
        r.stale_share,
        r.final_success_rate,
        r.step_norm_p50,
        r.step_norm_p90
    )
}

fn append(path: &Path, line: &str) -> Result<(), SimError> {
    let mut f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| SimError::io(format!("opening {}", path.display()), e))?;
    writeln!(f, "{line}").map_err(|e| SimError::io(format!("writing {}", path.display()), e))
}

fn create(path: &Path, header: &str) -> Result<(), SimError> {
    let mut f =
        File::create(path).map_err(|e| SimError::io(format!("creating {}", path.display()), e))?;
    writeln!(f, "{header}").map_err(|e| SimError::io(format!("writing {}", path.display()), e))
}

/// Runs the grid on `genesis` (N-major order, so every N has its seeds before the next N
/// starts), writing rows as runs finish; `progress` sees each finished run.
///
/// # Errors
/// A run that fails, or a file that cannot be written.
pub fn run_experiment(
    genesis: &NodeGenesis,
    cfg: &ExperimentConfig,
    mut progress: impl FnMut(&RunResult),
) -> Result<Vec<RunResult>, SimError> {
    std::fs::create_dir_all(&cfg.out)
        .map_err(|e| SimError::io(format!("creating {}", cfg.out.display()), e))?;
    let rows = cfg.out.join("experiment.csv");
    let curves = cfg.out.join("experiment_curves.csv");
    create(&rows, CSV_HEADER)?;
    create(
        &curves,
        "workers,seed,round,episodes_per_worker,env_steps,success_rate,mean_return",
    )?;
    let mut results = Vec::new();
    for &n in &cfg.workers {
        for &seed in &cfg.seeds {
            let net = NetworkConfig {
                late_fraction: cfg.late_fraction,
                rounds_per_block: cfg.rounds_per_block,
                pipeline: cfg.pipeline,
                foresight: cfg.foresight,
                hold_fraction: cfg.hold_fraction,
                threads: cfg.threads,
                dp: cfg.dp,
                arm_spread: cfg.arm_spread,
                ..NetworkConfig::honest(n, seed)
            };
            let mut swarm = Swarm::new(genesis.clone(), &net)?;
            let r = run_until(&mut swarm, seed, &cfg.stop, |_| {})?;
            append(&rows, &csv_row(&r))?;
            let mut text = String::new();
            for p in &r.curve {
                let _ = writeln!(
                    text,
                    "{n},{seed},{},{:.1},{},{:.3},{:.3}",
                    p.round, p.episodes_per_worker, p.env_steps, p.success_rate, p.mean_return
                );
            }
            append(&curves, text.trim_end())?;
            progress(&r);
            results.push(r);
        }
    }
    Ok(results)
}

/// Per-N figures over the seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Worker count.
    pub workers: usize,
    /// Runs.
    pub runs: usize,
    /// Runs that reached the threshold.
    pub reached: usize,
    /// Episodes per worker to the threshold (budget for runs that did not reach it):
    /// median, min, max.
    pub episodes: (f64, f64, f64),
    /// Median total env steps.
    pub env_steps: f64,
    /// Median blocks.
    pub blocks: f64,
    /// Median wall seconds.
    pub wall_s: f64,
    /// Median chain share of training + chain time.
    pub chain_share: f64,
    /// Median training seconds per round.
    pub train_s_per_round: f64,
}

/// The median of `xs` (mean of the middle two for an even count; 0 for none).
pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => v[n / 2],
        _ => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// Summaries per worker count, in ascending N.
pub fn summarise(results: &[RunResult]) -> Vec<Summary> {
    let mut ns: Vec<usize> = results.iter().map(|r| r.workers).collect();
    ns.sort_unstable();
    ns.dedup();
    ns.into_iter()
        .map(|n| {
            let rs: Vec<&RunResult> = results.iter().filter(|r| r.workers == n).collect();
            let col = |f: fn(&RunResult) -> f64| rs.iter().map(|r| f(r)).collect::<Vec<_>>();
            let eps = col(|r| r.episodes_per_worker);
            let min = eps.iter().copied().fold(f64::INFINITY, f64::min);
            let max = eps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            Summary {
                workers: n,
                runs: rs.len(),
                reached: rs.iter().filter(|r| r.reached).count(),
                episodes: (median(&eps), min, max),
                env_steps: median(&col(|r| r.env_steps as f64)),
                blocks: median(&col(|r| r.rounds as f64)),
                wall_s: median(&col(|r| r.wall_s)),
                chain_share: median(&col(RunResult::chain_share)),
                train_s_per_round: median(&col(RunResult::train_s_per_round)),
            }
        })
        .collect()
}

/// The markdown summary: the table, the ratios against the target (3 workers <= 1/2.5 of a
/// lone worker's episodes), and the paper's figures.
pub fn markdown(summaries: &[Summary], genesis_note: &str, stop: &StopRule) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Experiment: more workers, fewer episodes per worker\n");
    let _ = writeln!(
        s,
        "Simulated swarms (`swarm-sim experiment`): every global step is the chain's own \
         block template (signed updates, the genesis rules, aggregation and server optimizer). \
         Genesis: {genesis_note}. A run stops at the first evaluation (every {} rounds, {} \
         deterministic episodes) with success >= {:.0} %, or at {} env steps per worker.\n",
        stop.eval_every,
        stop.eval_episodes,
        stop.threshold * 100.0,
        stop.max_steps_per_worker
    );
    let _ = writeln!(
        s,
        "| N | runs (reached) | episodes/worker median [min, max] | vs N=1 | total env steps | blocks | wall s | chain share | train s/round |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    let lone = summaries
        .iter()
        .find(|x| x.workers == 1)
        .map(|x| x.episodes.0);
    for x in summaries {
        let ratio = lone.map_or(String::from("-"), |l| {
            if x.episodes.0 > 0.0 {
                format!("1/{:.2}", l / x.episodes.0)
            } else {
                "-".into()
            }
        });
        let _ = writeln!(
            s,
            "| {} | {} ({}) | {:.0} [{:.0}, {:.0}] | {} | {:.0} | {:.0} | {:.1} | {:.2} % | {:.3} |",
            x.workers,
            x.runs,
            x.reached,
            x.episodes.0,
            x.episodes.1,
            x.episodes.2,
            ratio,
            x.env_steps,
            x.blocks,
            x.wall_s,
            x.chain_share * 100.0,
            x.train_s_per_round
        );
    }
    let get = |n: usize| {
        summaries
            .iter()
            .find(|x| x.workers == n)
            .map(|x| x.episodes.0)
    };
    let _ = writeln!(s, "\n## Beside the seed paper\n");
    let _ = writeln!(
        s,
        "| | paper | here |\n|---|---|---|\n| lone worker, episodes to the task | 570-820 | {} |\n| 3 swarm workers, episodes each | ~300 | {} |\n| 3 workers vs 2 | ~32 % faster | {} |\n| 3 workers vs lone | ~1/1.9-1/2.7 | {} |",
        get(1).map_or("-".into(), |v| format!("{v:.0}")),
        get(3).map_or("-".into(), |v| format!("{v:.0}")),
        match (get(2), get(3)) {
            (Some(a), Some(b)) if b > 0.0 =>
                format!("{:.0} % fewer episodes per worker", (1.0 - b / a) * 100.0),
            _ => "-".into(),
        },
        match (get(1), get(3)) {
            (Some(a), Some(b)) if b > 0.0 => format!("1/{:.2}", a / b),
            _ => "-".into(),
        }
    );
    let _ = writeln!(
        s,
        "\nOur episodes are not the paper's (our arm ends an episode on success, so early \
         episodes are short and numerous); compare ratios, not absolute counts. On this \
         2-core machine all workers share 2 cores, so wall-clock speed-up is not the claim: \
         episodes per worker is. \"Chain share\" is signing + block template (signature and \
         norm checks, aggregation, the server step, model_root) over training + chain time."
    );
    s
}
