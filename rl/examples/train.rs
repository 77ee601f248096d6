//! Solo training of one worker, no network: the baseline the swarm is measured against.
//!
//! ```text
//! cargo run --release -p swarm-rl --example train -- --env arm --action discrete \
//!     --reward paper --seed 1 --max-steps 300000 --eval-every 5 --csv curve.csv
//! ```
//!
//! Prints one line per update (update, env steps, episodes, mean return and success rate
//! of the episodes finished in that update, steps/s) and, every `--eval-every` updates, a
//! deterministic evaluation over `--eval-episodes` episodes. Stops at `--max-steps` or when
//! the evaluation success rate reaches `--stop-at`. `--ppo FILE` / `--model FILE` read
//! JSON overrides of the defaults (the same types genesis.json carries).

use std::error::Error;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use clap::{Parser, ValueEnum};
use swarm_rl::arm::{ActionMode, ArmConfig, ArmEnv, RewardMode};
use swarm_rl::cartpole::CartPole;
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::env::Env;
use swarm_rl::round::{Worker, evaluate};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum EnvKind {
    Cartpole,
    Arm,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Action {
    Discrete,
    Continuous,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Reward {
    Paper,
    Dense,
}

#[derive(Debug, Parser)]
#[command(about = "Train one PPO worker alone and write its learning curve")]
struct Args {
    #[arg(long, value_enum, default_value = "arm")]
    env: EnvKind,
    #[arg(long, value_enum, default_value = "discrete")]
    action: Action,
    #[arg(long, value_enum, default_value = "paper")]
    reward: Reward,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many env steps.
    #[arg(long, default_value_t = 500_000)]
    max_steps: u64,
    /// Evaluate every this many updates (0: never).
    #[arg(long, default_value_t = 5)]
    eval_every: u64,
    /// Deterministic evaluation episodes.
    #[arg(long, default_value_t = 100)]
    eval_episodes: usize,
    /// Stop once the evaluation success rate reaches this (arm only; > 1: never).
    #[arg(long, default_value_t = 2.0)]
    stop_at: f32,
    /// Learning curve CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// PpoConfig JSON (missing fields keep their defaults).
    #[arg(long)]
    ppo: Option<PathBuf>,
    /// ModelConfig JSON.
    #[arg(long)]
    model: Option<PathBuf>,
    /// ArmConfig JSON (before --action / --reward are applied).
    #[arg(long)]
    arm: Option<PathBuf>,
    /// After training, print the reward sequence of this many deterministic episodes.
    #[arg(long, default_value_t = 0)]
    trace: usize,
    /// Print only evaluation lines.
    #[arg(long)]
    quiet: bool,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &PathBuf) -> Result<T, Box<dyn Error>> {
    Ok(serde_json::from_str(&std::fs::read_to_string(path)?)?)
}

fn main() -> Result<(), Box<dyn Error>> {
    let args = Args::parse();
    let (default_ppo, default_model) = match args.env {
        EnvKind::Cartpole => (PpoConfig::cartpole_zoo(), ModelConfig::small()),
        EnvKind::Arm => (PpoConfig::default(), ModelConfig::default()),
    };
    let ppo = args.ppo.as_ref().map_or(Ok(default_ppo), read_json)?;
    let model = args.model.as_ref().map_or(Ok(default_model), read_json)?;
    println!("ppo   {}", serde_json::to_string(&ppo)?);
    println!("model {}", serde_json::to_string(&model)?);
    match args.env {
        EnvKind::Cartpole => {
            let envs = (0..ppo.num_envs).map(|_| CartPole::new()).collect();
            train(&args, envs, CartPole::new(), &ppo, &model)
        }
        EnvKind::Arm => {
            let mut arm: ArmConfig = args
                .arm
                .as_ref()
                .map_or(Ok(ArmConfig::default()), read_json)?;
            arm.action_mode = match args.action {
                Action::Discrete => ActionMode::Discrete,
                Action::Continuous => ActionMode::Continuous,
            };
            arm.reward_mode = match args.reward {
                Reward::Paper => RewardMode::Paper,
                Reward::Dense => RewardMode::Dense,
            };
            println!("arm   {}", serde_json::to_string(&arm)?);
            let envs = (0..ppo.num_envs)
                .map(|_| ArmEnv::new(arm.clone()))
                .collect::<Result<_, _>>()?;
            train(&args, envs, ArmEnv::new(arm)?, &ppo, &model)
        }
    }
}

/// Prints the rewards of `n` deterministic episodes (a look at how the policy fails).
fn trace<E: Env>(n: usize, worker: &Worker<E>, params: &[f32], env: &mut E) {
    use swarm_rl::policy::{Actions, PolicyWorkspace};
    let spec = env.spec();
    let mut ws = PolicyWorkspace::new();
    let mut obs = vec![0.0; spec.obs_dim];
    let mut action = Actions::zeros(&spec.action, 1);
    for k in 0..n {
        env.reset(42 + k as u64, &mut obs);
        let mut line = String::new();
        loop {
            worker
                .policy()
                .act_deterministic(params, &obs, &mut ws, &mut action);
            let t = env.step(action.row(&spec.action, 0), &mut obs);
            let a = match &action {
                Actions::Discrete(v) => format!("{v:?}"),
                Actions::Continuous(v) => format!("{v:.2?}"),
            };
            line.push_str(&format!("{a}{:+} ", t.reward));
            if t.terminated || t.truncated {
                println!(
                    "trace {k}: success {} len {}: {line}",
                    t.success,
                    line.split(' ').count() - 1
                );
                break;
            }
        }
    }
}

fn train<E: Env>(
    args: &Args,
    envs: Vec<E>,
    mut eval_env: E,
    ppo: &PpoConfig,
    model: &ModelConfig,
) -> Result<(), Box<dyn Error>> {
    let mut worker = Worker::new(envs, model, ppo, args.seed)?;
    let mut params = worker.policy().init(args.seed);
    let mut csv = match &args.csv {
        Some(p) => {
            let mut w = BufWriter::new(File::create(p)?);
            writeln!(
                w,
                "update,env_steps,episodes,mean_return,success_rate,eval_success,eval_return,policy_loss,value_loss,entropy,approx_kl,clip_frac,steps_per_s"
            )?;
            Some(w)
        }
        None => None,
    };
    let start = Instant::now();
    let (mut episodes, mut update) = (0usize, 0u64);
    let mut solved_at = None;
    while worker.env_steps() < args.max_steps {
        let out = worker.run_round(&params)?;
        params = out.params;
        update += 1;
        episodes += out.episodes.episodes;
        #[allow(clippy::cast_precision_loss)]
        let sps = worker.env_steps() as f64 / start.elapsed().as_secs_f64();
        let (ep, p) = (out.episodes, out.ppo);
        if !args.quiet {
            println!(
                "update {update:5} steps {:8} episodes {episodes:6} return {:8.2} success {:5.3} | kl {:.4} clip {:.3} ent {:.3} vloss {:.4} | {sps:7.0} steps/s",
                worker.env_steps(),
                ep.mean_return,
                ep.success_rate,
                p.approx_kl,
                p.clip_frac,
                p.entropy,
                p.value_loss
            );
        }
        let mut eval = None;
        if args.eval_every > 0 && update % args.eval_every == 0 {
            let e = evaluate(
                worker.policy(),
                &params,
                &mut eval_env,
                args.eval_episodes,
                1_000_000 + update,
            )?;
            println!(
                "eval   update {update:5} steps {:8} episodes {episodes:6} success {:5.3} return {:8.2} length {:6.1}",
                worker.env_steps(),
                e.success_rate,
                e.mean_return,
                e.mean_length
            );
            if solved_at.is_none() && e.success_rate >= args.stop_at {
                solved_at = Some((episodes, worker.env_steps()));
            }
            eval = Some(e);
        }
        if let Some(w) = csv.as_mut() {
            let (es, er) = eval.map_or((String::new(), String::new()), |e| {
                (e.success_rate.to_string(), e.mean_return.to_string())
            });
            writeln!(
                w,
                "{update},{},{episodes},{},{},{es},{er},{},{},{},{},{},{sps:.0}",
                worker.env_steps(),
                ep.mean_return,
                ep.success_rate,
                p.policy_loss,
                p.value_loss,
                p.entropy,
                p.approx_kl,
                p.clip_frac
            )?;
        }
        if solved_at.is_some() {
            break;
        }
    }
    if let Some(w) = csv.as_mut() {
        w.flush()?;
    }
    trace(args.trace, &worker, &params, &mut eval_env);
    match solved_at {
        Some((ep, steps)) => println!(
            "solved: eval success >= {} after {ep} episodes, {steps} env steps",
            args.stop_at
        ),
        None => println!(
            "not solved within {} env steps ({episodes} episodes)",
            worker.env_steps()
        ),
    }
    Ok(())
}
