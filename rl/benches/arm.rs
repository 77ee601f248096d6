//! Raw arm speed on one thread: env steps with random actions (resets included when an
//! episode ends, as in a rollout; the state and the 64 x 64 pixel observation), and the
//! cost of one reset.
//!
//! `cargo bench -p swarm-rl --bench arm -- --quick`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_rl::arm::{ActionMode, ArmConfig, ArmEnv, OBS_DIM};
use swarm_rl::env::{ActionRef, Env};

const STEPS: u64 = 1000;

fn random_steps(c: &mut Criterion, name: &str, cfg: ArmConfig) {
    let mode = cfg.action_mode;
    let mut obs = vec![0.0f32; cfg.obs_dim()];
    let mut arm = ArmEnv::new(cfg).expect("valid config");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut seed = 0u64;
    arm.reset(seed, &mut obs);
    let mut g = c.benchmark_group("arm");
    g.throughput(Throughput::Elements(STEPS));
    g.bench_function(name, |b| {
        b.iter(|| {
            for _ in 0..STEPS {
                let t = match mode {
                    ActionMode::Discrete => {
                        let a: [u32; 3] = std::array::from_fn(|_| rng.random_range(0..3));
                        arm.step(ActionRef::Discrete(&a), &mut obs)
                    }
                    ActionMode::Continuous => {
                        let a: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                        arm.step(ActionRef::Continuous(&a), &mut obs)
                    }
                };
                if t.terminated || t.truncated {
                    seed += 1;
                    arm.reset(seed, &mut obs);
                }
            }
            black_box(&obs);
        });
    });
    g.finish();
}

fn bench_arm(c: &mut Criterion) {
    random_steps(c, "step_discrete_paper", ArmConfig::default());
    random_steps(
        c,
        "step_continuous_paper",
        ArmConfig {
            action_mode: ActionMode::Continuous,
            ..ArmConfig::default()
        },
    );
    // Dense reward never fails early: episodes run to the cap, so few resets.
    random_steps(
        c,
        "step_discrete_dense",
        ArmConfig {
            reward_mode: swarm_rl::arm::RewardMode::Dense,
            ..ArmConfig::default()
        },
    );
    random_steps(
        c,
        "step_spatial_discrete_paper",
        ArmConfig {
            planar: false,
            ..ArmConfig::default()
        },
    );
    random_steps(
        c,
        "step_pixels64_discrete_paper",
        ArmConfig {
            pixels: 64,
            ..ArmConfig::default()
        },
    );
    let mut arm = ArmEnv::new(ArmConfig::default()).expect("valid config");
    let mut obs = [0.0f32; OBS_DIM];
    let mut seed = 0u64;
    c.bench_function("arm/reset", |b| {
        b.iter(|| {
            seed += 1;
            arm.reset(seed, &mut obs);
            black_box(&obs);
        });
    });
}

criterion_group!(benches, bench_arm);
criterion_main!(benches);
