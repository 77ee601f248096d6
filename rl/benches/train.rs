//! End-to-end training speed: env steps per second of whole PPO rounds (rollout, GAE,
//! epochs) on CartPole with the rl-zoo settings (8 envs x 32 steps, minibatch 256,
//! 20 epochs, 64x64 tanh); SB3 runs these at about 4 000 env steps/s on this machine.
//!
//! `cargo bench -p swarm-rl --bench train -- --quick`
#![allow(clippy::unwrap_used)] // benchmark setup: a failure is a bug to see at once

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use swarm_rl::cartpole::CartPole;
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::round::Worker;

fn cartpole_zoo(c: &mut Criterion) {
    let cfg = PpoConfig::cartpole_zoo();
    let envs = (0..cfg.num_envs).map(|_| CartPole::new()).collect();
    let mut worker = Worker::new(envs, &ModelConfig::small(), &cfg, 1).unwrap();
    let mut params = worker.policy().init(1);
    let mut g = c.benchmark_group("train_cartpole_zoo_64x64");
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(20);
    g.throughput(Throughput::Elements(cfg.batch_size() as u64));
    g.bench_function("round_256_steps", |b| {
        b.iter(|| {
            let out = worker.run_round(&params).unwrap();
            params = out.params;
        });
    });
    g.finish();
}

criterion_group!(benches, cartpole_zoo);
criterion_main!(benches);
