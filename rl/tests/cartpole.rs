//! The PPO correctness check: CartPole-v1 with the rl-baselines3-zoo hyperparameters.
//!
//! For each of 5 seeds, train one worker (8 envs x 32 steps, minibatch 256, 20 epochs,
//! gamma 0.98, lambda 0.8, lr 1e-3 and clip 0.2 linear to 0 over 1e5 steps, no entropy
//! bonus, 64x64 tanh, SB3's value-loss weight) and record the env steps at which the mean
//! return of the last 20 finished episodes first reaches 475. At least 4 of 5 seeds must
//! get there within 100 000 env steps, and the median of the solved seeds must be at most
//! 40 000 (SB3 2.9 with the same settings, seeds 0-4: median 30 560). Measured on both
//! gemm paths, seeds 1-10: portable [33 024, 29 440, 26 368, 33 792, 27 648, 42 752,
//! 28 160, 29 184, 36 352, 19 968] (median 29 312), AVX-512 model [28 416, 27 648,
//! 27 648, 41 216, 30 464, 27 648, 24 064, 33 792, 36 352, 30 464] (median 29 440): every
//! seed solves; seeds 1-5 give medians 29 440 and 28 416, 10 k steps under the bound.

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
        median <= 40_000,
        "median {median} env steps to solve CartPole: {results:?}"
    );
}
