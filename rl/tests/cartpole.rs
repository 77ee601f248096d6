//! The PPO correctness check: CartPole-v1 with the rl-baselines3-zoo hyperparameters.
//!
//! For each of 5 seeds, train one worker (8 envs x 32 steps, minibatch 256, 20 epochs,
//! gamma 0.98, lambda 0.8, lr 1e-3 and clip 0.2 linear to 0 over 1e5 steps, no entropy
//! bonus, 64x64 tanh) and record the env steps at which the mean return of the last 20
//! finished episodes first reaches 475. At least 4 of 5 seeds must get there within
//! 100 000 env steps, and the median of the solved seeds must be at most 60 000 (SB3 with
//! the same settings: 30-35 k). Measured on both gemm paths, seeds 1-5: portable
//! [34 560, 33 536, 30 464, 28 928, 34 048] (median 33 536), AVX-512
//! [38 912, 38 656, 28 672, 24 320, 44 800] (median 38 656): every seed solves, and the
//! worst seed is 15 k steps clear of the median bound.

use std::collections::VecDeque;

use swarm_rl::RlError;
use swarm_rl::cartpole::CartPole;
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::round::Worker;

const BUDGET: u64 = 100_000;

/// Env steps to a last-20 mean return >= 475, or None within the budget.
fn steps_to_solve(seed: u64) -> Result<Option<u64>, RlError> {
    let cfg = PpoConfig::cartpole_zoo();
    let envs = (0..cfg.num_envs).map(|_| CartPole::new()).collect();
    let mut worker = Worker::new(envs, &ModelConfig::small(), &cfg, seed)?;
    let mut params = worker.policy().init(seed);
    let mut last20 = VecDeque::with_capacity(20);
    while worker.env_steps() < BUDGET {
        let out = worker.run_round(&params)?;
        params = out.params;
        for ep in worker.last_episodes() {
            if last20.len() == 20 {
                last20.pop_front();
            }
            last20.push_back(ep.ret);
        }
        if last20.len() == 20 && last20.iter().sum::<f32>() / 20.0 >= 475.0 {
            return Ok(Some(worker.env_steps()));
        }
    }
    Ok(None)
}

#[test]
fn ppo_solves_cartpole_with_zoo_hyperparameters() {
    let results: Vec<Option<u64>> = (1..=5).map(|s| steps_to_solve(s).unwrap()).collect();
    let mut solved: Vec<u64> = results.iter().flatten().copied().collect();
    solved.sort_unstable();
    eprintln!("cartpole: env steps to last-20 mean >= 475 per seed: {results:?}");
    if !solved.is_empty() {
        eprintln!(
            "cartpole: median over solved seeds: {}",
            solved[solved.len() / 2]
        );
    }
    assert!(
        solved.len() >= 4,
        "only {} of 5 seeds solved CartPole: {results:?}",
        solved.len()
    );
    let median = solved[solved.len() / 2];
    assert!(
        median <= 60_000,
        "median {median} env steps to solve CartPole: {results:?}"
    );
}
