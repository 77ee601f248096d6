//! MLP speed: every matrix product shape of a fwd+bwd, own kernel against
//! `matrixmultiply` (group `gemm`); fwd+bwd(+Adam) of the 3x128 network on a 256
//! minibatch; the pixel network's convolutions; batch-1 inference; and the activation on
//! its own.
//!
//! `cargo bench -p swarm-rl --bench nn -- --quick` (one group: append e.g. `gemm/`)
#![allow(clippy::unwrap_used)] // benchmark setup: a failure is a bug to see at once

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use swarm_rl::adam::Adam;
use swarm_rl::config::ModelConfig;
use swarm_rl::conv::{ConvConfig, ConvSpec, ImageShape};
use swarm_rl::env::{ActionSpace, EnvSpec};
use swarm_rl::ftz::FlushDenormals;
use swarm_rl::gemm::{fast, reference};
use swarm_rl::nn::{Activation, Mlp, MlpWorkspace, tanh_fast};
use swarm_rl::policy::{Actions, Policy, PolicyWorkspace};

fn inputs(n: usize) -> Vec<f32> {
    (0..n).map(|i| ((i as f32) * 0.37).sin()).collect()
}

fn mlp_3x128(c: &mut Criterion) {
    // As on a training thread (`round::Worker` holds this guard while it trains).
    let _ftz = FlushDenormals::enable();
    // DESIGN.md §8's reference shape: 10 -> 128 x 3 -> 4 (PyTorch 0.93-1.0 ms, 1.3 ms + Adam).
    let mlp = Mlp::new(&[10, 128, 128, 128, 4], Activation::Tanh).unwrap();
    let spec = EnvSpec {
        obs_dim: 10,
        action: ActionSpace::Discrete(vec![4]),
    };
    let policy = Policy::new(&spec, &ModelConfig::default()).unwrap();
    let mut params = policy.init(0)[..mlp.param_count()].to_vec();
    let x = inputs(256 * 10);
    let dout = inputs(256 * 4);
    let mut grads = vec![0.0; mlp.param_count()];
    let mut ws = MlpWorkspace::new();
    let mut adam = Adam::new(mlp.param_count(), 0.9, 0.999, 1e-5);
    let mut g = c.benchmark_group("mlp_10x128x128x128x4_batch256");
    g.measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    g.bench_function("forward", |b| {
        b.iter(|| black_box(mlp.forward(&params, &x, &mut ws)[0]));
    });
    g.bench_function("forward_backward", |b| {
        b.iter(|| {
            mlp.forward(&params, &x, &mut ws);
            grads.fill(0.0);
            mlp.backward(&params, &mut ws, &dout, &mut grads);
            black_box(grads[0])
        });
    });
    g.bench_function("forward_backward_adam", |b| {
        b.iter(|| {
            mlp.forward(&params, &x, &mut ws);
            grads.fill(0.0);
            mlp.backward(&params, &mut ws, &dout, &mut grads);
            adam.step(&mut params, &grads, 1e-9);
            black_box(params[0])
        });
    });
    g.bench_function("adam_only", |b| {
        b.iter(|| {
            adam.step(&mut params, &grads, 1e-9);
            black_box(params[0])
        });
    });
    g.finish();
    // Calibration: one 256x128x128 sgemm (DESIGN.md §8: 70 us on an idle machine).
    let one = Mlp::new(&[128, 128], Activation::Tanh).unwrap();
    let p1 = vec![0.01; one.param_count()];
    let x1 = inputs(256 * 128);
    c.bench_function("sgemm_256x128x128_plus_bias", |b| {
        b.iter(|| black_box(one.forward(&p1, &x1, &mut ws)[0]));
    });
}

fn inference(c: &mut Criterion) {
    // The arm's shape: 15 observations, 3 heads of 3 options, 3x128 tanh.
    let spec = EnvSpec {
        obs_dim: 15,
        action: ActionSpace::Discrete(vec![3, 3, 3]),
    };
    let policy = Policy::new(&spec, &ModelConfig::default()).unwrap();
    let params = policy.init(0);
    let obs = inputs(15);
    let mut ws = PolicyWorkspace::new();
    let mut act = Actions::zeros(&spec.action, 1);
    let mut g = c.benchmark_group("policy_3x128_batch1");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    g.bench_function("deterministic_action", |b| {
        b.iter(|| {
            policy.act_deterministic(&params, black_box(&obs), &mut ws, &mut act);
            black_box(&act);
        });
    });
    let spec_c = EnvSpec {
        obs_dim: 15,
        action: ActionSpace::Continuous(3),
    };
    let policy_c = Policy::new(&spec_c, &ModelConfig::default()).unwrap();
    let params_c = policy_c.init(0);
    let mut act_c = Actions::zeros(&spec_c.action, 1);
    g.bench_function("deterministic_action_continuous", |b| {
        b.iter(|| {
            policy_c.act_deterministic(&params_c, black_box(&obs), &mut ws, &mut act_c);
            black_box(&act_c);
        });
    });
    let obs8 = inputs(8 * 15);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut act8 = Actions::zeros(&spec.action, 8);
    let (mut lp, mut v) = ([0.0; 8], [0.0; 8]);
    g.bench_function("sample_with_value_batch8", |b| {
        b.iter(|| {
            policy.act(
                &params,
                black_box(&obs8),
                &mut rng,
                &mut ws,
                &mut act8,
                &mut lp,
                &mut v,
            );
            black_box(&act8);
        });
    });
    g.finish();
}

fn activation(c: &mut Criterion) {
    let mut x = inputs(256 * 128);
    let mut g = c.benchmark_group("tanh_256x128");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    g.bench_function("tanh_fast", |b| {
        b.iter(|| {
            x.iter_mut().for_each(|v| *v = tanh_fast(*v * 1.5));
            black_box(x[0])
        });
    });
    g.bench_function("libm_tanh", |b| {
        b.iter(|| {
            x.iter_mut().for_each(|v| *v = (*v * 1.5).tanh());
            black_box(x[0])
        });
    });
    g.finish();
}

fn small_batches(c: &mut Criterion) {
    let mlp = Mlp::new(&[15, 128, 128, 128, 9], Activation::Tanh).unwrap();
    let params = vec![0.01; mlp.param_count()];
    let mut ws = MlpWorkspace::new();
    let mut g = c.benchmark_group("mlp_3x128_forward_small_batch");
    g.measurement_time(Duration::from_secs(1))
        .warm_up_time(Duration::from_millis(300));
    for batch in [1, 4, 5, 8, 32] {
        let x = inputs(batch * 15);
        g.bench_function(format!("batch{batch}"), |b| {
            b.iter(|| black_box(mlp.forward(&params, &x, &mut ws)[0]));
        });
    }
    g.finish();
}

type Product = fn(usize, usize, usize, &[f32], &[f32], f32, &mut [f32]);

/// Every matrix product of one fwd+bwd, own kernel against `matrixmultiply`: the 3x128
/// actor (10 -> 128 x 3 -> 4) and CartPole's 64x64 (4 -> 64 x 2 -> 2), batch 256, plus the
/// batch-8 forward of the rollout. Names are `pattern_m_k_n/kernel`.
fn gemm_shapes(c: &mut Criterion) {
    let _ftz = FlushDenormals::enable();
    let shapes: [(&str, usize, usize, usize); 19] = [
        ("abt", 256, 10, 128),
        ("abt", 256, 128, 128),
        ("abt", 256, 128, 4),
        ("atb", 128, 256, 10),
        ("atb", 128, 256, 128),
        ("atb", 4, 256, 128),
        ("ab", 256, 128, 128),
        ("ab", 256, 4, 128),
        ("abt", 256, 4, 64),
        ("abt", 256, 64, 64),
        ("abt", 256, 64, 2),
        ("atb", 64, 256, 4),
        ("atb", 64, 256, 64),
        ("atb", 2, 256, 64),
        ("ab", 256, 64, 64),
        ("ab", 256, 2, 64),
        ("abt", 8, 4, 64),
        ("abt", 8, 64, 64),
        ("abt", 8, 128, 128),
    ];
    let mut g = c.benchmark_group("gemm");
    g.measurement_time(Duration::from_millis(700))
        .warm_up_time(Duration::from_millis(200));
    for (pattern, m, k, n) in shapes {
        let (own, oracle): (Product, Product) = match pattern {
            "abt" => (fast::abt, reference::abt),
            "atb" => (fast::atb, reference::atb),
            _ => (fast::ab, reference::ab),
        };
        let (a, b) = (inputs(m * k), inputs(k * n));
        let mut out = vec![0.0; m * n];
        for (name, f) in [("own", own), ("matrixmultiply", oracle)] {
            g.bench_function(format!("{pattern}_{m}_{k}_{n}/{name}"), |bench| {
                bench.iter(|| {
                    f(m, k, n, &a, &b, 1.0, &mut out);
                    black_box(out[0])
                });
            });
        }
    }
    g.finish();
}

/// Pixel actors on a 256 minibatch: `swarm-sim --pixels 64 --hidden 128` (64x64x3 -> 16
/// 8x8 s4 -> 32 4x4 s2 -> 1152 -> 128 -> 9) and the feature-point network of
/// results/pixels.md (32x32x3 -> 16 4x4 s2 -> 16 3x3 s1 -> 32 points -> 128 -> 9), and
/// layer 0's unfolding on its own.
fn conv_pixels(c: &mut Criterion) {
    let _ftz = FlushDenormals::enable();
    let spec = |channels, kernel, stride| ConvSpec {
        channels,
        kernel,
        stride,
    };
    let image = |side| ImageShape {
        height: side,
        width: side,
        channels: 3,
    };
    let nets = [
        (
            "pixels64",
            ConvConfig {
                input: image(64),
                layers: vec![spec(16, 8, 4), spec(32, 4, 2)],
                spatial_softmax: false,
            },
        ),
        (
            "pixels32_points",
            ConvConfig {
                input: image(32),
                layers: vec![spec(16, 4, 2), spec(16, 3, 1)],
                spatial_softmax: true,
            },
        ),
    ];
    let mut g = c.benchmark_group("conv_batch256");
    g.measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_secs(1));
    for (name, conv) in nets {
        let net = Mlp::with_conv(&conv, &[128, 9], Activation::Tanh).unwrap();
        let params: Vec<f32> = inputs(net.param_count()).iter().map(|v| v * 0.05).collect();
        let x: Vec<f32> = inputs(256 * net.input_dim())
            .iter()
            .map(|v| v.abs())
            .collect();
        let dout = inputs(256 * 9);
        let mut grads = vec![0.0; net.param_count()];
        let mut ws = MlpWorkspace::new();
        let geom = conv.geometry().unwrap()[0];
        let mut cols = Vec::new();
        g.bench_function(format!("{name}/forward"), |b| {
            b.iter(|| black_box(net.forward(&params, &x, &mut ws)[0]));
        });
        g.bench_function(format!("{name}/forward_backward"), |b| {
            b.iter(|| {
                net.forward(&params, &x, &mut ws);
                grads.fill(0.0);
                net.backward(&params, &mut ws, &dout, &mut grads);
                black_box(grads[0])
            });
        });
        g.bench_function(format!("{name}/im2col_layer0"), |b| {
            b.iter(|| {
                geom.im2col(&x, &mut cols);
                black_box(cols[0])
            });
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    gemm_shapes,
    mlp_3x128,
    conv_pixels,
    inference,
    activation,
    small_batches
);
criterion_main!(benches);
