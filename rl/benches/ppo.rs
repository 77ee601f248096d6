//! PPO update throughput: sample-epochs per second through the minibatch loop, for the
//! 3x128 actor-critic on a 2048-sample rollout (8 envs x 256 steps) in 256-sample
//! minibatches, one epoch per iteration.
//!
//! `cargo bench -p swarm-rl --bench ppo -- --quick`
#![allow(clippy::unwrap_used)] // benchmark setup: a failure is a bug to see at once

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarm_rl::adam::Adam;
use swarm_rl::arm::{ActionMode, ArmConfig, ArmEnv};
use swarm_rl::config::{ModelConfig, PpoConfig};
use swarm_rl::ftz::FlushDenormals;
use swarm_rl::policy::{Policy, PolicyWorkspace};
use swarm_rl::ppo::{PpoLearner, gae};
use swarm_rl::rollout::{Rollout, VecEnv};

fn update(c: &mut Criterion) {
    let _ftz = FlushDenormals::enable();
    let mut g = c.benchmark_group("ppo_update_3x128_2048x1epoch_mb256");
    g.measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_secs(1))
        .sample_size(20);
    g.throughput(Throughput::Elements(2048));
    for mode in [ActionMode::Discrete, ActionMode::Continuous] {
        let arm = ArmConfig {
            action_mode: mode,
            ..ArmConfig::default()
        };
        let envs: Vec<ArmEnv> = (0..8).map(|_| ArmEnv::new(arm.clone()).unwrap()).collect();
        let policy =
            Policy::new(&swarm_rl::env::Env::spec(&envs[0]), &ModelConfig::default()).unwrap();
        let cfg = PpoConfig {
            num_envs: 8,
            rollout_steps: 256,
            minibatch_size: 256,
            epochs: 1,
            ..PpoConfig::default()
        };
        let mut params = policy.init(0);
        let mut venv = VecEnv::new(envs, 1);
        let mut ro = Rollout::new(&policy, 8, 256);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        venv.collect(
            &policy,
            &params,
            &mut rng,
            &mut PolicyWorkspace::new(),
            &mut ro,
        );
        let (mut adv, mut ret) = (vec![0.0; ro.len()], vec![0.0; ro.len()]);
        gae(&ro, cfg.gamma, cfg.gae_lambda, 1.0, &mut adv, &mut ret);
        let mut adam = Adam::new(params.len(), 0.9, 0.999, 1e-5);
        let mut learner = PpoLearner::new();
        g.bench_function(format!("{mode:?}"), |b| {
            b.iter(|| {
                learner.update(
                    &policy,
                    &mut params,
                    &mut adam,
                    &ro,
                    &adv,
                    &ret,
                    &cfg,
                    1e-6,
                    0.2,
                    &mut rng,
                )
            });
        });
    }
    g.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
