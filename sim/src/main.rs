//! `swarm-sim`: runs simulated swarms through the chain's consensus code.
//!
//! ```text
//! swarm-sim run --workers 3 --seed 1                 one run, curve on stdout
//! swarm-sim experiment --out results                 N in 1,2,3,4,8 x seeds -> csv/svg/md
//! swarm-sim byzantine --out results                  rules x attacks -> csv/md
//! swarm-sim trust --out results                      Byzantine miner: f x attacks x seeds
//! swarm-sim sybil --out results                      Sybil: compute x pseudonyms x seeds
//! ```
//! Learning-value overrides (`--aggregation`, `--optimizer`, `--ppo`, ...) take JSON in
//! genesis.json's own forms; without them the devnet genesis (`devnet_spec`) is used.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use swarm_sim::byzantine::Attack;
use swarm_sim::genesis::{self, Overrides};
use swarm_sim::miner::MinerAttack;
use swarm_sim::swarm::{ArmSpread, Pipeline};
use swarm_sim::{NetworkConfig, SimError, StopRule, Swarm, run_until};

#[derive(Debug, Parser)]
#[command(
    name = "swarm-sim",
    about = "Simulated swarms through the chain's consensus code"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One run until the threshold or the budget.
    Run(RunArgs),
    /// The experiment's grid: N workers x seeds -> experiment.csv, .svg, .md.
    Experiment(ExperimentArgs),
    /// Byzantine workers: rules x attacks -> byzantine.csv, .md.
    Byzantine(ByzantineArgs),
    /// A Byzantine miner: its share of blocks x attacks x seeds -> trust.csv, .md, .svg.
    Trust(TrustArgs),
    /// A Sybil: its compute x pseudonyms x configurations x seeds -> sybil.csv, .md, .svg.
    Sybil(SybilArgs),
    /// Confirms a simulated figure with real swarm-node processes on 127.0.0.1.
    Nodes(NodesArgs),
    /// What one update reveals: an attacker's shadow workers learn to tell a robot's
    /// build (links shorter or longer) from its update; accuracy with and without DP.
    Leakage(LeakageArgs),
}

#[derive(Debug, Args)]
struct LeakageArgs {
    /// Shadow workers the attacker trains.
    #[arg(long, default_value_t = 40)]
    shadows: usize,
    /// Victims whose build is guessed.
    #[arg(long, default_value_t = 60)]
    victims: usize,
    /// The two builds' links are x(1 - SPREAD) and x(1 + SPREAD) of genesis's.
    #[arg(long, default_value_t = 0.3)]
    spread: f32,
    /// Run seeds (one attack each).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    seeds: Vec<u64>,
    /// DP: clip every update to this L2 norm (both sides), with --dp-noise.
    #[arg(long, value_name = "C", requires = "dp_noise")]
    dp_clip: Option<f64>,
    /// DP: noise multiplier (standard deviation over the clip).
    #[arg(long, value_name = "SIGMA", requires = "dp_clip")]
    dp_noise: Option<f64>,
    /// The delta the DP bound is stated at.
    #[arg(long, default_value_t = 1e-5)]
    dp_delta: f64,
    #[command(flatten)]
    genesis: GenesisArgs,
}

fn leakage(args: &LeakageArgs) -> Result<(), SimError> {
    use swarm_sim::leakage::{LeakageConfig, run_leakage};
    let g = args.genesis.load()?;
    println!("genesis {}", genesis_note(&g));
    let dp = args
        .dp_clip
        .zip(args.dp_noise)
        .map(|(clip, noise_multiplier)| swarm_sim::swarm::DpNoise {
            clip,
            noise_multiplier,
        });
    println!("seed,victims,accuracy,epsilon_one_release,accuracy_bound");
    for &seed in &args.seeds {
        let r = run_leakage(
            &g,
            &LeakageConfig {
                shadows: args.shadows,
                victims: args.victims,
                spread: args.spread,
                dp,
                delta: args.dp_delta,
                seed,
            },
        )?;
        let (eps, bound) = r
            .dp_bound
            .map_or((String::from("inf"), String::from("1")), |(e, b)| {
                (format!("{e:.3}"), format!("{b:.3}"))
            });
        println!("{seed},{},{:.3},{eps},{bound}", r.victims, r.accuracy);
    }
    Ok(())
}

#[derive(Debug, Args)]
struct ExperimentArgs {
    /// Worker counts.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,8")]
    workers: Vec<usize>,
    /// Seeds (16: single runs spread 4x, and 3 seeds misled).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16"
    )]
    seeds: Vec<u64>,
    /// Fraction of updates that arrive a block late.
    #[arg(long, default_value_t = 0.0)]
    late: f64,
    /// Rounds each worker trains per block (the node pipelines: the first feeds the
    /// block, the rest are trained while it is mined).
    #[arg(long, default_value_t = 1)]
    rounds_per_block: usize,
    /// What a worker does while a block is mined: lockstep (train from the tip first) or
    /// train-ahead (the node's worker: each update is the rounds trained during the last
    /// block, from its own model).
    #[arg(long, value_enum, default_value_t = Pipeline::Lockstep)]
    pipeline: Pipeline,
    /// Train-ahead only: the worker trains its next rounds from the template of its own
    /// update and the peers' updates it has seen, each seen with this probability.
    #[arg(long)]
    foresight: Option<f64>,
    /// Probability that a worker publishes nothing in a round and keeps its progress for
    /// its next update (random publication times).
    #[arg(long, default_value_t = 0.0)]
    hold: f64,
    /// Training threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Differential privacy: clip every update to this L2 norm and add Gaussian noise
    /// (as the node's --dp-clip).
    #[arg(long, value_name = "C")]
    dp_clip: Option<f64>,
    /// With --dp-clip: the noise that keeps a worker within this epsilon over every update
    /// it can send before --max-steps (one a round).
    #[arg(long, requires = "dp_clip", value_name = "EPSILON")]
    dp_epsilon: Option<f64>,
    /// The delta --dp-epsilon is at.
    #[arg(long, default_value_t = 1e-5)]
    dp_delta: f64,
    /// Robots that differ: LENGTH,MASS draws each worker's link lengths from x(1 +- LENGTH)
    /// and masses from x[1/MASS, MASS] of genesis's arm (e.g. 0.3,2), and measures success
    /// on each worker's own arm.
    #[arg(long, value_name = "LENGTH,MASS", value_parser = parse_spread)]
    arm_spread: Option<[f32; 2]>,
    #[command(flatten)]
    genesis: GenesisArgs,
    #[command(flatten)]
    stop: StopArgs,
}

fn parse_spread(s: &str) -> Result<[f32; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [l, m] = parts.as_slice() else {
        return Err(format!("`{s}`: expected LENGTH,MASS, e.g. 0.3,2"));
    };
    let l: f32 = l.trim().parse().map_err(|e| format!("LENGTH `{l}`: {e}"))?;
    let m: f32 = m.trim().parse().map_err(|e| format!("MASS `{m}`: {e}"))?;
    if !((0.0..1.0).contains(&l) && m >= 1.0 && m.is_finite()) {
        return Err(format!("`{s}`: LENGTH must be in [0, 1) and MASS >= 1"));
    }
    Ok([l, m])
}

#[derive(Debug, Args)]
struct ByzantineArgs {
    /// Run seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Rounds after the honest-only run reaches the threshold (the averaging window).
    #[arg(long, default_value_t = 20)]
    settle: u64,
    /// Training threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Only the 1-of-4 grid (skip 2 of 7).
    #[arg(long)]
    small_only: bool,
    #[command(flatten)]
    genesis: GenesisArgs,
    #[command(flatten)]
    stop: StopArgs,
}

#[derive(Debug, Args)]
struct TrustArgs {
    /// Honest workers.
    #[arg(long, default_value_t = 3)]
    workers: usize,
    /// Run seeds.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8")]
    seeds: Vec<u64>,
    /// Shares of the blocks the attacker mines.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0,0.01,0.05,0.1,0.2,0.33"
    )]
    shares: Vec<f64>,
    /// What its blocks aim at: sign_flip, sign_flip_edge, reset.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "sign_flip,sign_flip_edge,reset"
    )]
    attacks: Vec<String>,
    /// `limits.max_step_norm` of each bounded configuration (run beside the unbounded one).
    #[arg(long, value_delimiter = ',', default_value = "3")]
    step_norm: Vec<f64>,
    /// Leave out the unbounded (devnet) configuration.
    #[arg(long)]
    bounded_only: bool,
    /// Rounds after the honest-only run reaches the threshold (the averaging window).
    #[arg(long, default_value_t = 20)]
    settle: u64,
    /// Training threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    #[command(flatten)]
    genesis: GenesisArgs,
    #[command(flatten)]
    stop: StopArgs,
}

#[derive(Debug, Args)]
struct SybilArgs {
    /// Honest workers.
    #[arg(long, default_value_t = 3)]
    workers: usize,
    /// Run seeds.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6,7,8")]
    seeds: Vec<u64>,
    /// The attacker's shares of all compute (beta).
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.25,0.4")]
    computes: Vec<f64>,
    /// Pseudonyms it signs with a round (K).
    #[arg(long, value_delimiter = ',', default_value = "1,16,64")]
    pseudonyms: Vec<usize>,
    /// What its updates carry: sign_flip, noise, copy, sign_flip_edge.
    #[arg(long, value_delimiter = ',', default_value = "sign_flip")]
    attacks: Vec<String>,
    /// Attacker timings: steady (every round), burst (every other round with both
    /// rounds' hashing; only where a share rule weighs hashing).
    #[arg(long, value_delimiter = ',', default_value = "steady,burst")]
    timings: Vec<String>,
    /// Configurations: per_update (every update weighs 1), shares (the genesis rule
    /// weighed by proof-of-work shares), shares_median (the same with the weighted median),
    /// shares_scaled_median (with sqrt_scaled_median).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "per_update,shares,shares_median"
    )]
    configs: Vec<String>,
    /// Rounds after the honest-only run reaches the threshold (the averaging window).
    #[arg(long, default_value_t = 20)]
    settle: u64,
    /// Training threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    #[command(flatten)]
    genesis: GenesisArgs,
    #[command(flatten)]
    stop: StopArgs,
}

#[derive(Debug, Args)]
struct NodesArgs {
    /// Worker nodes (1 = --solo).
    #[arg(long, default_value_t = 3)]
    workers: usize,
    /// Seed (node i gets --seed seed*1000+i, as the simulation's workers).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The swarm-node binary.
    #[arg(long, default_value = "target/release/swarm-node")]
    node_bin: PathBuf,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 900)]
    timeout_s: u64,
    /// Evaluate the tip every this many blocks.
    #[arg(long, default_value_t = 5)]
    eval_every: u64,
    /// Deterministic evaluation episodes.
    #[arg(long, default_value_t = 100)]
    eval_episodes: usize,
    /// Success threshold.
    #[arg(long, default_value_t = 0.9)]
    threshold: f32,
    /// Append the result row here.
    #[arg(long)]
    csv: Option<PathBuf>,
}

/// Which genesis, and overrides of its learning values.
#[derive(Debug, Clone, Args)]
struct GenesisArgs {
    /// A genesis file to use as is (default: the devnet spec, as genesis.json).
    #[arg(long)]
    genesis: Option<PathBuf>,
    /// `aggregation` JSON, e.g. '{"rule":"median"}'.
    #[arg(long)]
    aggregation: Option<String>,
    /// `server_optimizer` JSON, e.g. '{"kind":"sgd","lr":2.0}'.
    #[arg(long)]
    optimizer: Option<String>,
    /// `codec` JSON, e.g. '{"kind":"int8","chunk":1024}'.
    #[arg(long)]
    codec: Option<String>,
    /// Fields merged into `ppo`, e.g. '{"epochs":4}'.
    #[arg(long)]
    ppo: Option<String>,
    /// `model.hidden`, e.g. 64,64.
    #[arg(long, value_delimiter = ',')]
    hidden: Option<Vec<u32>>,
    /// `model.shared_layers`: the layers the chain carries, e.g. 1,2 (of 0..=3 with three
    /// hidden layers); the rest stay private to each worker.
    #[arg(long, value_delimiter = ',')]
    shared_layers: Option<Vec<u32>>,
    /// `model.activation`: tanh or relu.
    #[arg(long)]
    activation: Option<String>,
    /// `arm.pixels`: observe an S x S x 3 rendering (arm, last arm, target) through convolutions.
    #[arg(long)]
    pixels: Option<u32>,
    /// `model.conv.layers` JSON with --pixels, e.g. '[{"channels":16,"kernel":8,"stride":4}]'.
    #[arg(long, requires = "pixels")]
    conv: Option<String>,
    /// `model.conv.spatial_softmax` with --pixels: the last maps become feature points.
    #[arg(long, requires = "pixels")]
    spatial_softmax: bool,
    /// `limits.max_updates`.
    #[arg(long)]
    max_updates: Option<u32>,
    /// `limits.staleness_blocks`.
    #[arg(long)]
    staleness_blocks: Option<u32>,
    /// `limits.lag_weights`: an update's weight by how many blocks behind the parent its
    /// base is, one entry per lag 0..=staleness_blocks, e.g. 16,11,9.
    #[arg(long, value_delimiter = ',')]
    lag_weights: Option<Vec<u32>>,
    /// `limits.max_norm_to_median` (rule 6c), e.g. 2.
    #[arg(long)]
    max_norm_to_median: Option<f64>,
    /// `limits.max_step_norm` (the bounded block step), e.g. 5.
    #[arg(long)]
    max_step_norm: Option<f64>,
    /// Weigh updates by proof-of-work shares (the simulation's share rule; the workers
    /// then hash for their updates).
    #[arg(long)]
    weigh_by_shares: bool,
    /// `limits.shares.step_weight` with --weigh-by-shares: the block weight that takes the
    /// whole step bound (a lighter block's bound is scaled down by its weight), e.g. 96,
    /// the shares three simulated workers find a round.
    #[arg(long, requires = "weigh_by_shares")]
    step_weight: Option<u32>,
}

impl GenesisArgs {
    fn overrides(&self) -> Result<Overrides, SimError> {
        fn json<T: serde::de::DeserializeOwned>(
            field: &str,
            s: Option<&String>,
        ) -> Result<Option<T>, SimError> {
            s.map(|s| serde_json::from_str(s).map_err(|e| SimError::config(field, e.to_string())))
                .transpose()
        }
        Ok(Overrides {
            aggregation: json("--aggregation", self.aggregation.as_ref())?,
            server_optimizer: json("--optimizer", self.optimizer.as_ref())?,
            codec: json("--codec", self.codec.as_ref())?,
            ppo: json("--ppo", self.ppo.as_ref())?,
            hidden: self.hidden.clone(),
            shared_layers: self.shared_layers.clone(),
            activation: self
                .activation
                .as_ref()
                .map(|a| json("--activation", Some(&format!("\"{a}\""))))
                .transpose()?
                .flatten(),
            pixels: self.pixels,
            conv_layers: json("--conv", self.conv.as_ref())?,
            spatial_softmax: self.spatial_softmax,
            max_updates: self.max_updates,
            staleness_blocks: self.staleness_blocks,
            lag_weights: self.lag_weights.clone(),
            max_norm_to_median: self.max_norm_to_median,
            max_step_norm: self.max_step_norm.map(Some),
            shares: self.weigh_by_shares.then_some(Some(genesis::SIM_SHARES)),
            step_weight: self.step_weight,
            ..Overrides::default()
        })
    }

    fn load(&self) -> Result<swarm_worker::genesis::NodeGenesis, SimError> {
        match &self.genesis {
            Some(path) => genesis::from_file(path),
            None => genesis::devnet(&self.overrides()?),
        }
    }
}

/// The stop rule's knobs.
#[derive(Debug, Clone, Args)]
struct StopArgs {
    /// Evaluate every this many rounds.
    #[arg(long, default_value_t = 5)]
    eval_every: u64,
    /// Deterministic evaluation episodes.
    #[arg(long, default_value_t = 100)]
    eval_episodes: usize,
    /// Success threshold.
    #[arg(long, default_value_t = 0.9)]
    threshold: f32,
    /// Env-step budget per worker.
    #[arg(long, default_value_t = 400_000)]
    max_steps: u64,
}

impl StopArgs {
    fn rule(&self) -> StopRule {
        StopRule {
            eval_every: self.eval_every,
            eval_episodes: self.eval_episodes,
            threshold: self.threshold,
            max_steps_per_worker: self.max_steps,
            ..StopRule::default()
        }
    }
}

#[derive(Debug, Args)]
struct RunArgs {
    /// Honest workers (1 = a solo node).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Run seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Fraction of honest updates that arrive one block late.
    #[arg(long, default_value_t = 0.0)]
    late: f64,
    /// Rounds each worker trains per block (the node pipelines: the first feeds the
    /// block, the rest are trained while it is mined).
    #[arg(long, default_value_t = 1)]
    rounds_per_block: usize,
    /// What a worker does while a block is mined: lockstep (train from the tip first) or
    /// train-ahead (the node's worker: each update is the rounds trained during the last
    /// block, from its own model).
    #[arg(long, value_enum, default_value_t = Pipeline::Lockstep)]
    pipeline: Pipeline,
    /// Train-ahead only: the worker trains its next rounds from the template of its own
    /// update and the peers' updates it has seen, each seen with this probability.
    #[arg(long)]
    foresight: Option<f64>,
    /// Probability that a worker publishes nothing in a round and keeps its progress for
    /// its next update (random publication times).
    #[arg(long, default_value_t = 0.0)]
    hold: f64,
    /// Byzantine workers.
    #[arg(long, default_value_t = 0)]
    byzantine: usize,
    /// Their attack: sign_flip, noise, copy, sign_flip_edge.
    #[arg(long, default_value = "sign_flip")]
    attack: String,
    /// Their share of all hashing under a share rule (a Sybil's compute, beta); without
    /// it each hashes as an honest worker does.
    #[arg(long)]
    byzantine_compute: Option<f64>,
    /// Share of the blocks a Byzantine miner builds from its own updates (0: none).
    #[arg(long, default_value_t = 0.0)]
    miner_share: f64,
    /// What its blocks aim at: sign_flip, sign_flip_edge, reset.
    #[arg(long, default_value = "sign_flip")]
    miner_attack: String,
    /// Training threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[command(flatten)]
    genesis: GenesisArgs,
    #[command(flatten)]
    stop: StopArgs,
    /// Print only the summary line.
    #[arg(long)]
    quiet: bool,
}

/// The Byzantine miner of `--miner-share` and `--miner-attack` (none at share 0).
fn miner_config(share: f64, attack: &str) -> Result<Option<(f64, MinerAttack)>, SimError> {
    if !(0.0..=1.0).contains(&share) {
        return Err(SimError::config(
            "--miner-share",
            format!("{share} not in [0, 1]"),
        ));
    }
    let attack = MinerAttack::parse(attack)
        .ok_or_else(|| SimError::config("--miner-attack", "sign_flip, sign_flip_edge or reset"))?;
    Ok((share > 0.0).then_some((share, attack)))
}

fn run(args: &RunArgs) -> Result<(), SimError> {
    let g = args.genesis.load()?;
    let attack = Attack::parse(&args.attack)
        .ok_or_else(|| SimError::config("--attack", "sign_flip, noise, copy or sign_flip_edge"))?;
    let cfg = NetworkConfig {
        workers: args.workers,
        seed: args.seed,
        late_fraction: args.late,
        byzantine: (args.byzantine > 0).then_some((args.byzantine, attack)),
        threads: args.threads,
        rounds_per_block: args.rounds_per_block,
        pipeline: args.pipeline,
        foresight: args.foresight,
        hold_fraction: args.hold,
        byzantine_miner: miner_config(args.miner_share, &args.miner_attack)?,
        byzantine_compute: args.byzantine_compute,
        ..NetworkConfig::honest(args.workers, args.seed)
    };
    let c = g.genesis.config();
    println!(
        "genesis aggregation={} codec={} optimizer={} ppo={}",
        c.aggregation,
        c.codec,
        serde_json::to_string(&c.server_optimizer).unwrap_or_default(),
        serde_json::to_string(&g.ppo).unwrap_or_default()
    );
    let mut swarm = Swarm::new(g, &cfg)?;
    let quiet = args.quiet;
    let r = run_until(&mut swarm, args.seed, &args.stop.rule(), |p| {
        if !quiet {
            println!(
                "round {:5} episodes/worker {:7.1} steps {:8} success {:.2} return {:7.2} train_success {:.2}",
                p.round,
                p.episodes_per_worker,
                p.env_steps,
                p.success_rate,
                p.mean_return,
                p.train_success_rate
            );
        }
    })?;
    println!(
        "result workers={} seed={} reached={} rounds={} episodes_per_worker={:.1} env_steps={} final={:.2} wall_s={:.1} train_s_per_round={:.3} chain_share={:.4} updates/block={:.2} stale={:.3} step_p50={:.3} step_p90={:.3} step_max={:.3} byzantine_blocks={} linkage(cos/anti)={}",
        r.workers,
        r.seed,
        r.reached,
        r.rounds,
        r.episodes_per_worker,
        r.env_steps,
        r.final_success_rate,
        r.wall_s,
        r.train_s_per_round(),
        r.chain_share(),
        r.mean_updates,
        r.stale_share,
        r.step_norm_p50,
        r.step_norm_p90,
        r.step_norm_max,
        r.byzantine_blocks,
        r.linkage.map_or_else(
            || "-".to_owned(),
            |l| format!(
                "{:.3}/{:.3} (chance {:.3})",
                l.cosine, l.anti_cosine, l.chance
            )
        )
    );
    Ok(())
}

/// The DP mechanism for `--dp-clip` / `--dp-epsilon`: the noise multiplier that keeps
/// every update a worker can send within the budget (one a round until `--max-steps`)
/// within epsilon, printed with the horizon it assumes.
fn dp_noise(
    args: &ExperimentArgs,
    g: &swarm_worker::genesis::NodeGenesis,
) -> Result<Option<swarm_sim::swarm::DpNoise>, SimError> {
    let Some(clip) = args.dp_clip else {
        return Ok(None);
    };
    let per_round = (g.ppo.num_envs * g.ppo.rollout_steps) as u64;
    let releases = args.stop.max_steps.div_ceil(per_round.max(1));
    let noise_multiplier = match args.dp_epsilon {
        None => 0.0,
        Some(eps) => swarm_worker::privacy::noise_for_epsilon(eps, args.dp_delta, releases)
            .ok_or_else(|| SimError::config("--dp-epsilon", format!("{eps} out of range")))?,
    };
    println!(
        "dp clip {clip}, noise multiplier {noise_multiplier:.4} (epsilon {:?} at delta {} over {releases} updates)",
        args.dp_epsilon, args.dp_delta
    );
    Ok(Some(swarm_sim::swarm::DpNoise {
        clip,
        noise_multiplier,
    }))
}

fn experiment(args: &ExperimentArgs) -> Result<(), SimError> {
    use swarm_sim::experiment::{ExperimentConfig, markdown, run_experiment, summarise};
    let g = args.genesis.load()?;
    let note = genesis_note(&g);
    println!("genesis {note}");
    let cfg = ExperimentConfig {
        workers: args.workers.clone(),
        seeds: args.seeds.clone(),
        stop: args.stop.rule(),
        late_fraction: args.late,
        rounds_per_block: args.rounds_per_block,
        pipeline: args.pipeline,
        foresight: args.foresight,
        hold_fraction: args.hold,
        threads: args.threads,
        dp: dp_noise(args, &g)?,
        arm_spread: args
            .arm_spread
            .map(|[length, mass]| ArmSpread { length, mass }),
        out: args.out.clone(),
    };
    let results = run_experiment(&g, &cfg, |r| {
        println!("{}", swarm_sim::experiment::csv_row(r));
    })?;
    let summaries = summarise(&results);
    let note = if args.rounds_per_block > 1 {
        format!(
            "{note}; {} rounds per worker per block",
            args.rounds_per_block
        )
    } else {
        note
    };
    let note = match args.pipeline {
        Pipeline::Lockstep => note,
        Pipeline::TrainAhead => format!("{note}; trained ahead as the node's worker"),
    };
    let note = match args.foresight {
        Some(q) => format!(
            "{note}; from the foreseen block ({:.0} % of peers seen)",
            q * 100.0
        ),
        None => note,
    };
    let note = if args.late > 0.0 {
        format!(
            "{note}; {:.0} % of updates one block late",
            args.late * 100.0
        )
    } else {
        note
    };
    let note = match (cfg.dp, args.dp_epsilon) {
        (Some(dp), eps) => format!(
            "{note}; DP at every worker: clip {}, noise multiplier {:.4}{}",
            dp.clip,
            dp.noise_multiplier,
            eps.map_or(String::new(), |e| format!(
                " (epsilon {e} at delta {} over the step budget's updates)",
                args.dp_delta
            ))
        ),
        (None, _) => note,
    };
    let md = markdown(&summaries, &note, &cfg.stop);
    write(&args.out.join("experiment.md"), &md)?;
    swarm_sim::plot::experiment_svg(&args.out.join("experiment.svg"), &results, &summaries)?;
    println!("{md}");
    Ok(())
}

fn byzantine(args: &ByzantineArgs) -> Result<(), SimError> {
    use swarm_chain::aggregate::AggregationRule as R;
    use swarm_sim::attacks::{AttackGrid, csv, markdown, run_grid};
    let overrides = args.genesis.overrides()?;
    // 1 of 4: every attack against the devnet rule, mean and the robust rules. 2 of 7 (to
    // bound the run time): the strongest attack against the robust rules.
    // Without rule 6c the attack at its edge is the plain sign flip: not run twice.
    let filtered = overrides.max_norm_to_median.is_some();
    let attacks: Vec<Attack> = Attack::ALL
        .into_iter()
        .filter(|a| filtered || *a != Attack::SignFlipEdge)
        .collect();
    let mut strongest = vec![Attack::SignFlip];
    if filtered {
        strongest.push(Attack::SignFlipEdge);
    }
    let mut grids = vec![(
        3usize,
        1usize,
        vec![
            R::SqrtScaledMean,
            R::Mean,
            R::Median,
            R::TrimmedMean { k: 1 },
        ],
        attacks,
    )];
    if !args.small_only {
        grids.push((
            5,
            2,
            vec![R::Median, R::TrimmedMean { k: 2 }, R::Krum { f: 1 }],
            strongest,
        ));
    }
    let mut rows = Vec::new();
    for (honest, byz, rules, attacks) in grids {
        let grid = AttackGrid {
            honest,
            byzantine: byz,
            rules,
            attacks,
            seed: args.seed,
            stop: args.stop.rule(),
            settle: args.settle,
            overrides: overrides.clone(),
            threads: args.threads,
        };
        rows.extend(run_grid(&grid, |r| {
            println!(
                "{} {}+{} {:>9}: honest-only {:.2} attacked {:.2} ({:+.2}) at round {}",
                r.rule,
                r.honest,
                r.byzantine,
                r.attack,
                r.honest_only,
                r.attacked,
                r.delta(),
                r.rounds
            );
        })?);
        create_out(&args.out)?;
        write(&args.out.join("byzantine.csv"), &csv(&rows))?;
    }
    let g = genesis::devnet(&overrides)?;
    let note = format!(
        "Simulated (`swarm-sim byzantine`), seed {}: each honest-only run (the honest workers alone, same seeds) goes to {:.0} % deterministic success ({} episodes, every {} rounds) and {} rounds beyond; the figure on each side is the mean success of the evaluations in those last {} rounds, the attacked run measured at the same rounds (the same env steps per honest worker). Attackers' updates are valid (fresh pseudonyms, signed, norm {:.0} just under the genesis bound). sign_flip = minus the honest updates' sum scaled to the bound, noise = Gaussian at the bound, copy = an honest update re-signed, sign_flip_edge = the sign flip scaled to the longest update rule 6c admits beside the honest ones. Genesis as the devnet's ({}{}) with the rule of each row.",
        args.seed,
        args.stop.threshold * 100.0,
        args.stop.eval_episodes,
        args.stop.eval_every,
        args.settle,
        args.settle,
        g.genesis.limits().max_update_norm,
        genesis_note(&g),
        g.genesis
            .limits()
            .max_norm_to_median
            .map(|r| format!("; rule 6c on: no update longer than {r} x the block's median norm"))
            .unwrap_or_default()
    );
    let md = markdown(&rows, &note);
    write(&args.out.join("byzantine.md"), &md)?;
    println!("{md}");
    Ok(())
}

fn trust(args: &TrustArgs) -> Result<(), SimError> {
    use swarm_sim::trust::{TrustConfig, TrustGrid, csv, markdown, run_trust, svg};
    let base = args.genesis.overrides()?;
    let attacks = args
        .attacks
        .iter()
        .map(|a| {
            MinerAttack::parse(a)
                .ok_or_else(|| SimError::config("--attacks", "sign_flip, sign_flip_edge or reset"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(f) = args.shares.iter().find(|f| !(0.0..=1.0).contains(*f)) {
        return Err(SimError::config("--shares", format!("{f} not in [0, 1]")));
    }
    let mut configs = Vec::new();
    if !args.bounded_only {
        configs.push(TrustConfig {
            name: "unbounded".to_owned(),
            overrides: Overrides {
                max_step_norm: Some(None),
                ..base.clone()
            },
        });
    }
    for &s in &args.step_norm {
        configs.push(TrustConfig {
            name: format!("step<={s}"),
            overrides: Overrides {
                max_step_norm: Some(Some(s)),
                ..base.clone()
            },
        });
    }
    let grid = TrustGrid {
        honest: args.workers,
        seeds: args.seeds.clone(),
        shares: args.shares.clone(),
        attacks,
        configs,
        stop: args.stop.rule(),
        settle: args.settle,
        threads: args.threads,
    };
    create_out(&args.out)?;
    let mut done = Vec::new();
    let rows = run_trust(&grid, |r| {
        println!(
            "{} seed {} {:>14} f={:<5} built {:>3}/{:<3} honest-only {:.2} attacked {:.2} ({:+.2})",
            r.config,
            r.seed,
            r.attack,
            r.share,
            r.byzantine_blocks,
            r.rounds,
            r.honest_only,
            r.attacked,
            r.delta()
        );
        done.push(r.clone());
        // Every row on disk as it comes: a long grid can be stopped and still read.
        let _ = std::fs::write(args.out.join("trust.csv"), csv(&done));
    })?;
    let g = genesis::devnet(&base)?;
    let note = format!(
        "Simulated (`swarm-sim trust`), {} honest workers, seeds {:?}: each honest-only run goes to {:.0} % deterministic success ({} episodes, every {} rounds) and {} rounds beyond; each attacked run (same seeds) is measured at the same rounds, so at the same honest episodes per worker, as the mean success over the evaluations of those last {} rounds. The attacker builds each block with probability f (its own random stream) from {} copies of its crafted update under fresh pseudonyms, through the real template, so every block it makes is valid: sign_flip = minus the honest updates' sum at the per-update bound ({}), sign_flip_edge = minus the honest aggregate at the honest block's own length, reset = back toward the genesis model as far as the rules allow. Its blocks hold none of the honest updates, which stay candidates for the next honest block; under a share rule its updates carry the shares of its hashing (the share f of all hashing, the honest workers' the rest, banked over the two intervals a block counts). Genesis as the devnet's ({}) with its `limits.max_step_norm` removed (`unbounded`) or set to S (`step<=S`).",
        args.workers,
        args.seeds,
        args.stop.threshold * 100.0,
        args.stop.eval_episodes,
        args.stop.eval_every,
        args.settle,
        args.settle,
        g.genesis.limits().max_updates,
        g.genesis.limits().max_update_norm,
        genesis_note(&g)
    );
    write_report(
        &args.out,
        "trust",
        &csv(&rows),
        &markdown(&rows, &note),
        |p| svg(p, &rows),
    )
}

fn sybil(args: &SybilArgs) -> Result<(), SimError> {
    use swarm_chain::aggregate::AggregationRule;
    use swarm_sim::sybil::{SybilGrid, compute_label, csv, markdown, run_sybil, svg, timing};
    use swarm_sim::trust::TrustConfig;
    let base = args.genesis.overrides()?;
    let attacks = args
        .attacks
        .iter()
        .map(|a| {
            Attack::parse(a).ok_or_else(|| {
                SimError::config("--attacks", "sign_flip, noise, copy or sign_flip_edge")
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let configs = args
        .configs
        .iter()
        .map(|name| {
            let overrides = match name.as_str() {
                "per_update" => Overrides {
                    shares: Some(None),
                    ..base.clone()
                },
                "shares" => Overrides {
                    shares: Some(Some(genesis::SIM_SHARES)),
                    ..base.clone()
                },
                "shares_median" => Overrides {
                    shares: Some(Some(genesis::SIM_SHARES)),
                    aggregation: Some(AggregationRule::Median),
                    ..base.clone()
                },
                "shares_scaled_median" => Overrides {
                    shares: Some(Some(genesis::SIM_SHARES)),
                    aggregation: Some(AggregationRule::SqrtScaledMedian),
                    ..base.clone()
                },
                other => {
                    return Err(SimError::config(
                        "--configs",
                        format!(
                            "{other}: per_update, shares, shares_median or shares_scaled_median"
                        ),
                    ));
                }
            };
            Ok(TrustConfig {
                name: name.clone(),
                overrides,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bursts = args
        .timings
        .iter()
        .map(|t| match t.as_str() {
            "steady" => Ok(false),
            "burst" => Ok(true),
            other => Err(SimError::config(
                "--timings",
                format!("{other}: steady or burst"),
            )),
        })
        .collect::<Result<Vec<_>, _>>()?;
    let grid = SybilGrid {
        honest: args.workers,
        seeds: args.seeds.clone(),
        computes: args.computes.clone(),
        pseudonyms: args.pseudonyms.clone(),
        attacks,
        bursts,
        configs,
        stop: args.stop.rule(),
        settle: args.settle,
        threads: args.threads,
    };
    create_out(&args.out)?;
    let mut done = Vec::new();
    let rows = run_sybil(&grid, |r| {
        println!(
            "{} seed {} {:>14} beta={:<5} K={:<3} {:<6} weight {:.3} slots {:.3} honest-only {:.2} attacked {:.2} ({:+.2})",
            r.config,
            r.seed,
            r.attack,
            compute_label(r.compute),
            r.pseudonyms,
            timing(r.burst),
            r.weight_share,
            r.slot_share,
            r.honest_only,
            r.attacked,
            r.delta()
        );
        done.push(r.clone());
        // Every row on disk as it comes: a long grid can be stopped and still read.
        let _ = std::fs::write(args.out.join("sybil.csv"), csv(&done));
    })?;
    let g = genesis::devnet(&base)?;
    let note = format!(
        "Simulated (`swarm-sim sybil`), {} honest workers, seeds {:?}: each honest-only run goes to {:.0} % deterministic success ({} episodes, every {} rounds) and {} rounds beyond; each attacked run (same seeds) is measured at the same rounds as the mean success over the evaluations of those last {} rounds. Every round the attacker signs K crafted updates under fresh pseudonyms and they reach the miner first (sign_flip = minus the honest updates' sum at the per-update bound {}). `per_update`: every update weighs 1, so compute does not count (one beta is run). `shares`: genesis weighs updates by proof-of-work shares (ratio_log2 {}, at most {} an update; each honest worker hashes {} nonces a round, the attacker beta/(1-beta) times all honest hashing, split over its K pseudonyms; the miner takes the heaviest updates first, at most {} a block; `burst`: the attacker publishes every other round, each update carrying both rounds' hashing, the most one block may count). `shares_median`: the same with the weighted median; `shares_scaled_median`: with sqrt_scaled_median (the weighted median times the root of the effective count). weight share = the attacker's share of all block weight over the run (median over seeds, and the largest seed), most of one block = the largest share of a single block's weight it held on any seed, slot share = of all block updates. Genesis as the devnet's otherwise ({}).",
        args.workers,
        args.seeds,
        args.stop.threshold * 100.0,
        args.stop.eval_episodes,
        args.stop.eval_every,
        args.settle,
        args.settle,
        g.genesis.limits().max_update_norm,
        genesis::SIM_SHARES.ratio_log2,
        genesis::SIM_SHARES.max_per_update,
        swarm_sim::swarm::DEFAULT_SHARE_NONCES,
        g.genesis.limits().max_updates,
        genesis_note(&g)
    );
    write_report(
        &args.out,
        "sybil",
        &csv(&rows),
        &markdown(&rows, &note),
        |p| svg(p, &rows),
    )
}

fn nodes(args: &NodesArgs) -> Result<(), SimError> {
    let cfg = swarm_sim::nodes::NodesConfig {
        workers: args.workers,
        seed: args.seed,
        node_bin: args.node_bin.clone(),
        timeout: std::time::Duration::from_secs(args.timeout_s),
        eval_every: args.eval_every,
        eval_episodes: args.eval_episodes,
        threshold: args.threshold,
    };
    let r = swarm_sim::nodes::run_nodes(&cfg, |p| {
        println!(
            "height {:5} episodes/worker {:7.1} success {:.2}",
            p.round, p.episodes_per_worker, p.success_rate
        );
    })?;
    let row = swarm_sim::experiment::csv_row(&r);
    println!("{row}");
    if let Some(path) = &args.csv {
        let mut text = std::fs::read_to_string(path).unwrap_or_default();
        if text.is_empty() {
            text = format!("{}\n", swarm_sim::experiment::CSV_HEADER);
        }
        text.push_str(&row);
        text.push('\n');
        write(path, &text)?;
    }
    Ok(())
}

fn genesis_note(g: &swarm_worker::genesis::NodeGenesis) -> String {
    let c = g.genesis.config();
    let clip = match g.ppo.swarm_clip {
        Some(sc) => format!(
            "{} x (updates in the tip block)^{} up to {}",
            g.ppo.clip_coef, sc.exponent, sc.max
        ),
        None => g.ppo.clip_coef.to_string(),
    };
    format!(
        "aggregation {}, codec {}, server optimizer {}, PPO {} envs x {} steps, {} epochs, minibatch {}, lr {}, clip {clip}, model {:?}",
        c.aggregation,
        c.codec,
        serde_json::to_string(&c.server_optimizer).unwrap_or_default(),
        g.ppo.num_envs,
        g.ppo.rollout_steps,
        g.ppo.epochs,
        g.ppo.minibatch_size,
        g.ppo.learning_rate,
        c.model.hidden
    )
}

/// Creates a grid's output directory.
fn create_out(out: &std::path::Path) -> Result<(), SimError> {
    std::fs::create_dir_all(out).map_err(|e| SimError::io(format!("creating {}", out.display()), e))
}

/// A finished grid's files in `out`: NAME.csv, NAME.md, NAME.svg (drawn by `svg`), and the
/// report on stdout.
fn write_report(
    out: &std::path::Path,
    name: &str,
    csv: &str,
    md: &str,
    svg: impl FnOnce(&std::path::Path) -> Result<(), SimError>,
) -> Result<(), SimError> {
    write(&out.join(format!("{name}.csv")), csv)?;
    write(&out.join(format!("{name}.md")), md)?;
    svg(&out.join(format!("{name}.svg")))?;
    println!("{md}");
    Ok(())
}

fn write(path: &std::path::Path, text: &str) -> Result<(), SimError> {
    std::fs::write(path, text).map_err(|e| SimError::io(format!("writing {}", path.display()), e))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.cmd {
        Cmd::Run(a) => run(a),
        Cmd::Experiment(a) => experiment(a),
        Cmd::Byzantine(a) => byzantine(a),
        Cmd::Trust(a) => trust(a),
        Cmd::Sybil(a) => sybil(a),
        Cmd::Nodes(a) => nodes(a),
        Cmd::Leakage(a) => leakage(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-sim: {e}");
            ExitCode::FAILURE
        }
    }
}
