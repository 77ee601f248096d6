//! A short PPO run on the arm (discrete actions, paper reward, default configs) must lift
//! the deterministic success rate well above the untrained policy's.
//!
//! The bound is chosen from seeds 1-8 on both gemm paths (`SWARM_RL_KERNEL=portable`
//! and `avx512-model`), 40 000 env steps, 100 evaluations, `ent_coef` 0.06: success rose
//! by 0.41-0.72 (portable) and 0.35-0.69 (AVX-512); seed 1 by 0.41 and 0.68; the mean
//! return rose on all 16 runs (by 4.3 to 22.4). A rise of 0.25 leaves every measured run
//! at least 10 points clear, so the check does not depend on one lucky trajectory.

use swarm_rl::RlError;
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::round::{EvalStats, Worker, evaluate};

const STEPS: u64 = 40_000;
const EVAL_EPISODES: usize = 100;

fn run(seed: u64) -> Result<(EvalStats, EvalStats), RlError> {
    let ppo = PpoConfig::default();
    let envs = (0..ppo.num_envs)
        .map(|_| ArmEnv::new(ArmConfig::default()))
        .collect::<Result<_, _>>()?;
    let mut worker = Worker::new(envs, &ModelConfig::default(), &ppo, seed)?;
    let mut params = worker.policy().init(seed);
    let mut eval_env = ArmEnv::new(ArmConfig::default())?;
    let before = evaluate(worker.policy(), &params, &mut eval_env, EVAL_EPISODES, 77)?;
    while worker.env_steps() < STEPS {
        params = worker.run_round(&params)?.params;
    }
    let after = evaluate(worker.policy(), &params, &mut eval_env, EVAL_EPISODES, 77)?;
    Ok((before, after))
}

#[test]
fn a_short_run_raises_the_success_rate_well_above_untrained() {
    let (before, after) = run(1).unwrap();
    eprintln!("arm: untrained {before:?}\narm: after {STEPS} steps {after:?}");
    assert!(
        after.success_rate >= before.success_rate + 0.25,
        "success {:.2} -> {:.2}",
        before.success_rate,
        after.success_rate
    );
    assert!(after.mean_return > before.mean_return);
}
