//! The actor-critic model: its flat parameter layout, deterministic initialisation, and
//! acting (sampling, deterministic, value).
//!
//! Where it sits: the flat `Vec<f32>` defined here IS the model the chain carries. A round
//! ([`crate::round`]) loads the global vector, acts with it in [`crate::rollout`], trains
//! it in [`crate::ppo`], and returns `base - new` in this same layout.
//!
//! # Layout (normative: the chain hashes and aggregates this vector)
//!
//! With `obs_dim = D`, hidden widths `h_1..h_k` (from [`ModelConfig`]) and actor output
//! width `A` (`sum(nvec)` logits for discrete actions, the action dimension for
//! continuous), the vector is, in order:
//!
//! 1. the actor MLP `[D, h_1, ..., h_k, A]`: for each layer `l` in order, its weight
//!    `W_l` row-major `[out][in]` (`W_l[o][i]` at `o * in + i`), then its bias `b_l[out]`;
//! 2. continuous actions only: the Gaussian `log_std[A]` vector;
//! 3. the critic MLP `[D, h_1, ..., h_k, 1]`, laid out like the actor.
//!
//! With `ModelConfig::conv` each network begins with its own convolution layers
//! ([`crate::conv`] gives their layout; each is an `out x in` layer with `in = k*k*C`),
//! and `D` above is the last convolution's output size; layer indices count them first.
//!
//! The *actor part* is 1 and 2, the *critic part* is 3 ([`ModelShape::actor_len`]).
//! Export/import ([`export_params`], [`import_params`]) is each `f32` as its 4 IEEE
//! little-endian bytes, so the round trip is exact for every bit pattern.
//!
//! # Initialisation (normative: genesis commits to the hash of the initial vector)
//!
//! Every node must compute identical bits, so [`init`] uses only ChaCha20 and IEEE
//! correctly-rounded `f64` operations (`+ - * / sqrt`), no libm. For each layer
//! (convolutions included, as their `out x in` matrices), in layout order (actor layers,
//! then critic layers), with `r = max(out, in)` and `c = min(out, in)`:
//!
//! 1. draw `r * c` uniforms `u = 2 * (x >> 11) * 2^-53 - 1` in `[-1, 1)` from successive
//!    `next_u64` outputs `x`, filling an `r x c` matrix column by column;
//! 2. orthonormalise its columns with modified Gram-Schmidt, applied twice per column
//!    (re-orthogonalisation), then divide by the column norm;
//! 3. `W = gain * Q` if `out >= in`, else `gain * Q^T`, each entry rounded to `f32`;
//!    `gain = sqrt(2)` for hidden layers, `0.01` for the actor's output layer, `1.0` for
//!    the critic's output layer (CleanRL's `layer_init`); biases are 0;
//!
//! and `log_std` is `init_log_std`. The ChaCha20 key is the seed as 8 little-endian bytes
//! followed by the 24 bytes of [`INIT_DOMAIN`]; the stream starts at word 0.
//! The uniforms are not Gaussian, so `Q` is not Haar-distributed as in
//! `torch.nn.init.orthogonal_`, but it is exactly orthogonal with the same gains, which
//! is what the PPO recipe needs.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rand_distr::StandardNormal;

use crate::config::ModelConfig;
use crate::dist;
use crate::env::{ActionRef, ActionSpace, EnvSpec};
use crate::error::RlError;
use crate::nn::{Activation, Mlp, MlpWorkspace};

/// Domain tag in the init key, so that no other use of the same seed shares the stream.
pub const INIT_DOMAIN: &[u8; 24] = b"swarm-rl/policy-init/v1\0";

/// The model's shape as plain values, for the chain to record and check against.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ModelShape {
    /// Actor layer sizes `[obs_dim, hidden..., actor_out]`.
    pub actor_sizes: Vec<usize>,
    /// Critic layer sizes `[obs_dim, hidden..., 1]`.
    pub critic_sizes: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Length of the Gaussian `log_std` vector (0 for discrete actions).
    pub log_std_len: usize,
    /// Values in the actor part (actor MLP plus `log_std`).
    pub actor_len: usize,
    /// Values in the critic part.
    pub critic_len: usize,
}

impl ModelShape {
    /// Total parameter count, `actor_len + critic_len`.
    pub fn param_count(&self) -> usize {
        self.actor_len + self.critic_len
    }
}

/// Actions for a batch of samples, row-major `[batch][heads]` or `[batch][dim]`.
#[derive(Debug, Clone, PartialEq)]
pub enum Actions {
    /// One option index per categorical head.
    Discrete(Vec<u32>),
    /// Unclipped Gaussian samples.
    Continuous(Vec<f32>),
}

impl Actions {
    /// Zeroed storage for `n` actions of this space.
    pub fn zeros(space: &ActionSpace, n: usize) -> Self {
        match space {
            ActionSpace::Discrete(nvec) => Self::Discrete(vec![0; n * nvec.len()]),
            ActionSpace::Continuous(d) => Self::Continuous(vec![0.0; n * d]),
        }
    }

    /// Values per action.
    fn width(&self, space: &ActionSpace) -> usize {
        match space {
            ActionSpace::Discrete(nvec) => nvec.len(),
            ActionSpace::Continuous(d) => *d,
        }
    }

    /// Number of actions stored.
    pub fn rows(&self, space: &ActionSpace) -> usize {
        let w = self.width(space).max(1);
        match self {
            Self::Discrete(v) => v.len() / w,
            Self::Continuous(v) => v.len() / w,
        }
    }

    /// Action `i` as the env consumes it.
    pub fn row(&self, space: &ActionSpace, i: usize) -> ActionRef<'_> {
        let w = self.width(space);
        match self {
            Self::Discrete(v) => ActionRef::Discrete(&v[i * w..(i + 1) * w]),
            Self::Continuous(v) => ActionRef::Continuous(&v[i * w..(i + 1) * w]),
        }
    }

    /// Copies action `src_i` of `src` into slot `i` of `self` (same space).
    pub fn copy_row(&mut self, space: &ActionSpace, i: usize, src: &Self, src_i: usize) {
        let w = self.width(space);
        match (self, src) {
            (Self::Discrete(d), Self::Discrete(s)) => {
                d[i * w..(i + 1) * w].copy_from_slice(&s[src_i * w..(src_i + 1) * w]);
            }
            (Self::Continuous(d), Self::Continuous(s)) => {
                d[i * w..(i + 1) * w].copy_from_slice(&s[src_i * w..(src_i + 1) * w]);
            }
            _ => unreachable!("actions of one policy share its action space"),
        }
    }
}

/// Scratch buffers for acting and training; reuse one per thread.
#[derive(Debug, Clone, Default)]
pub struct PolicyWorkspace {
    /// Actor activations.
    pub actor: MlpWorkspace,
    /// Critic activations.
    pub critic: MlpWorkspace,
    entropy: Vec<f32>,
    uniforms: Vec<f32>,
}

impl PolicyWorkspace {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }
}

/// An actor-critic over one env spec: shapes and offsets into the flat vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    spec: EnvSpec,
    actor: Mlp,
    critic: Mlp,
    log_std_len: usize,
    init_log_std: f32,
}

impl Policy {
    /// The model for `spec` with the network shape of `cfg`.
    pub fn new(spec: &EnvSpec, cfg: &ModelConfig) -> Result<Self, RlError> {
        cfg.validate()?;
        let (out, log_std_len) = match &spec.action {
            ActionSpace::Discrete(nvec) => {
                if nvec.is_empty() || nvec.contains(&0) {
                    return Err(RlError::Config {
                        field: "env.action".into(),
                        problem: format!(
                            "discrete heads {nvec:?} must be non-empty with options > 0"
                        ),
                    });
                }
                (nvec.iter().sum(), 0)
            }
            ActionSpace::Continuous(d) => (*d, *d),
        };
        let net = |last: usize| match &cfg.conv {
            None => {
                let mut s = vec![spec.obs_dim];
                s.extend_from_slice(&cfg.hidden);
                s.push(last);
                Mlp::new(&s, cfg.activation)
            }
            Some(conv) => {
                if conv.input.len() != spec.obs_dim {
                    return Err(RlError::Config {
                        field: "model.conv".into(),
                        problem: format!(
                            "input image has {} values, the observation {}",
                            conv.input.len(),
                            spec.obs_dim
                        ),
                    });
                }
                let mut dense = cfg.hidden.clone();
                dense.push(last);
                Mlp::with_conv(conv, &dense, cfg.activation)
            }
        };
        Ok(Self {
            spec: spec.clone(),
            actor: net(out)?,
            critic: net(1)?,
            log_std_len,
            init_log_std: cfg.init_log_std,
        })
    }

    /// The env spec the policy acts in.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The actor network.
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }

    /// The critic network.
    pub fn critic(&self) -> &Mlp {
        &self.critic
    }

    /// The shape as plain values.
    pub fn shape(&self) -> ModelShape {
        ModelShape {
            actor_sizes: self.actor.sizes().to_vec(),
            critic_sizes: self.critic.sizes().to_vec(),
            activation: self.actor.activation(),
            log_std_len: self.log_std_len,
            actor_len: self.actor_len(),
            critic_len: self.critic.param_count(),
        }
    }

    /// Values in the actor part (actor MLP and `log_std`).
    pub fn actor_len(&self) -> usize {
        self.actor.param_count() + self.log_std_len
    }

    /// Total parameter count.
    pub fn param_count(&self) -> usize {
        self.actor_len() + self.critic.param_count()
    }

    /// Errors unless `params` has exactly [`Policy::param_count`] values.
    pub fn check_len(&self, params: &[f32]) -> Result<(), RlError> {
        if params.len() == self.param_count() {
            Ok(())
        } else {
            Err(RlError::ParamCount {
                got: params.len(),
                expected: self.param_count(),
            })
        }
    }

    /// Splits a flat vector (params or gradients) into `(actor MLP, log_std, critic MLP)`.
    pub fn split<'p>(&self, p: &'p [f32]) -> (&'p [f32], &'p [f32], &'p [f32]) {
        let (actor, rest) = p.split_at(self.actor.param_count());
        let (log_std, critic) = rest.split_at(self.log_std_len);
        (actor, log_std, critic)
    }

    /// Mutable [`Policy::split`].
    pub fn split_mut<'p>(&self, p: &'p mut [f32]) -> (&'p mut [f32], &'p mut [f32], &'p mut [f32]) {
        let (actor, rest) = p.split_at_mut(self.actor.param_count());
        let (log_std, critic) = rest.split_at_mut(self.log_std_len);
        (actor, log_std, critic)
    }

    /// The ranges of the flat vector that layers `shared` occupy (each an index into the
    /// MLPs' linear layers: 0 the input layer, `hidden.len()` the output layer), in layout
    /// order: the actor's chosen layers (weight, then bias), `log_std` with the actor's
    /// output layer, then the critic's chosen layers. A robot keeps the other layers to
    /// itself: they never leave it (the chain carries the shared ranges, concatenated).
    ///
    /// # Errors
    /// `shared` empty, not strictly ascending, or naming a layer the MLPs lack.
    pub fn layer_ranges(&self, shared: &[usize]) -> Result<Vec<std::ops::Range<usize>>, RlError> {
        let layers = self.actor.layers();
        let ascending = shared.windows(2).all(|w| w[0] < w[1]);
        if shared.is_empty() || !ascending || shared.iter().any(|&l| l >= layers) {
            return Err(RlError::Config {
                field: "model.shared_layers".into(),
                problem: format!(
                    "{shared:?} must be non-empty, strictly ascending layer indices below {layers}"
                ),
            });
        }
        let mut ranges: Vec<std::ops::Range<usize>> = Vec::new();
        let mut push = |r: std::ops::Range<usize>| match ranges.last_mut() {
            Some(last) if last.end == r.start => last.end = r.end,
            _ => ranges.push(r),
        };
        let actor_mlp = self.actor.param_count();
        for (mlp, at) in [(&self.actor, 0), (&self.critic, self.actor_len())] {
            for &l in shared {
                let (_, n_out, w, b) = mlp.layer(l);
                push(at + w..at + b + n_out);
                if at == 0 && l + 1 == layers && self.log_std_len > 0 {
                    push(actor_mlp..actor_mlp + self.log_std_len);
                }
            }
        }
        Ok(ranges)
    }

    /// The deterministic initial parameters (see the module docs).
    pub fn init(&self, seed: u64) -> Vec<f32> {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..].copy_from_slice(INIT_DOMAIN);
        let mut rng = ChaCha20Rng::from_seed(key);
        let mut params = vec![0.0_f32; self.param_count()];
        let gain_hidden = 2.0_f64.sqrt();
        let (actor_p, log_std, critic_p) = self.split_mut(&mut params);
        for (mlp, p, head_gain) in [(&self.actor, actor_p, 0.01), (&self.critic, critic_p, 1.0)] {
            for l in 0..mlp.layers() {
                let (n_in, n_out, w, b) = mlp.layer(l);
                let gain = if l + 1 == mlp.layers() {
                    head_gain
                } else {
                    gain_hidden
                };
                orthogonal(&mut rng, n_out, n_in, gain, &mut p[w..b]);
            }
        }
        log_std.fill(self.init_log_std);
        params
    }

    /// Samples an action for each of `n` observations and writes its log-probability and
    /// the critic's value. `obs` is `[n][obs_dim]`.
    #[allow(clippy::too_many_arguments)] // inputs, rng, scratch, and three outputs
    pub fn act<R: Rng>(
        &self,
        params: &[f32],
        obs: &[f32],
        rng: &mut R,
        ws: &mut PolicyWorkspace,
        actions: &mut Actions,
        logp: &mut [f32],
        values: &mut [f32],
    ) {
        let n = obs.len() / self.spec.obs_dim;
        let (actor_p, log_std, critic_p) = self.split(params);
        let out = self.actor.forward(actor_p, obs, &mut ws.actor);
        ws.entropy.resize(n, 0.0);
        match (&self.spec.action, &mut *actions) {
            (ActionSpace::Discrete(nvec), Actions::Discrete(a)) => {
                let (heads, width) = (nvec.len(), self.actor.output_dim());
                ws.uniforms.clear();
                ws.uniforms
                    .extend((0..n * heads).map(|_| rng.random::<f32>()));
                for i in 0..n {
                    let row = &out[i * width..(i + 1) * width];
                    let u = &ws.uniforms[i * heads..(i + 1) * heads];
                    dist::categorical_sample(row, nvec, u, &mut a[i * heads..(i + 1) * heads]);
                }
                dist::categorical_logp_entropy(out, nvec, a, logp, &mut ws.entropy);
            }
            (ActionSpace::Continuous(_), Actions::Continuous(a)) => {
                let d = log_std.len();
                for (i, v) in a.iter_mut().enumerate().take(n * d) {
                    let z: f32 = rng.sample(StandardNormal);
                    *v = out[i] + log_std[i % d].exp() * z;
                }
                dist::gaussian_logp_entropy(out, log_std, a, logp, &mut ws.entropy);
            }
            _ => unreachable!("actions are allocated with Actions::zeros(policy.spec().action)"),
        }
        let v = self.critic.forward(critic_p, obs, &mut ws.critic);
        values[..n].copy_from_slice(v);
    }

    /// The critic's value of each observation in `obs` (`[n][obs_dim]`).
    pub fn values(
        &self,
        params: &[f32],
        obs: &[f32],
        ws: &mut PolicyWorkspace,
        values: &mut [f32],
    ) {
        let (_, _, critic_p) = self.split(params);
        let v = self.critic.forward(critic_p, obs, &mut ws.critic);
        values[..v.len()].copy_from_slice(v);
    }

    /// The deterministic action for one observation: argmax per head, or the mean.
    pub fn act_deterministic(
        &self,
        params: &[f32],
        obs: &[f32],
        ws: &mut PolicyWorkspace,
        actions: &mut Actions,
    ) {
        let (actor_p, _, _) = self.split(params);
        let out = self.actor.forward(actor_p, obs, &mut ws.actor);
        match (&self.spec.action, actions) {
            (ActionSpace::Discrete(nvec), Actions::Discrete(a)) => {
                dist::categorical_argmax(out, nvec, &mut a[..nvec.len()]);
            }
            (ActionSpace::Continuous(d), Actions::Continuous(a)) => {
                a[..*d].copy_from_slice(&out[..*d]);
            }
            _ => unreachable!("actions are allocated with Actions::zeros(policy.spec().action)"),
        }
    }
}

/// Number of parameters of the model for `spec` and `cfg`.
pub fn param_count(spec: &EnvSpec, cfg: &ModelConfig) -> Result<usize, RlError> {
    Ok(Policy::new(spec, cfg)?.param_count())
}

/// The deterministic initial parameters for `spec` and `cfg` (see the module docs).
pub fn init(spec: &EnvSpec, cfg: &ModelConfig, seed: u64) -> Result<Vec<f32>, RlError> {
    Ok(Policy::new(spec, cfg)?.init(seed))
}

/// The parameters as bytes: each `f32` as 4 little-endian bytes, in layout order.
pub fn export_params(params: &[f32]) -> Vec<u8> {
    params.iter().flat_map(|p| p.to_le_bytes()).collect()
}

/// Inverse of [`export_params`]; `expected` is the model's parameter count.
pub fn import_params(bytes: &[u8], expected: usize) -> Result<Vec<f32>, RlError> {
    if bytes.len() != expected * 4 {
        return Err(RlError::ParamCount {
            got: bytes.len() / 4,
            expected,
        });
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Writes `gain * Q` (see the module docs) into the row-major `out x in` weight `w`.
fn orthogonal(rng: &mut ChaCha20Rng, out: usize, inp: usize, gain: f64, w: &mut [f32]) {
    let (r, c) = (out.max(inp), out.min(inp));
    // Column-major r x c: column j is q[j*r .. (j+1)*r].
    let mut q: Vec<f64> = (0..r * c)
        .map(|_| {
            #[allow(clippy::cast_precision_loss)] // 53-bit integer: exact in f64
            let u = (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0);
            2.0 * u - 1.0
        })
        .collect();
    for j in 0..c {
        for _pass in 0..2 {
            for i in 0..j {
                let dot: f64 = (0..r).map(|k| q[i * r + k] * q[j * r + k]).sum();
                for k in 0..r {
                    q[j * r + k] -= dot * q[i * r + k];
                }
            }
        }
        let norm = (0..r)
            .map(|k| q[j * r + k] * q[j * r + k])
            .sum::<f64>()
            .sqrt();
        for k in 0..r {
            q[j * r + k] /= norm;
        }
    }
    for o in 0..out {
        for i in 0..inp {
            // Q is r x c; if out >= in then W = Q (W[o][i] = Q[o][i]), else W = Q^T.
            let v = if out >= inp {
                q[i * r + o]
            } else {
                q[o * r + i]
            };
            #[allow(clippy::cast_possible_truncation)] // the documented rounding to f32
            let v = (gain * v) as f32;
            w[o * inp + i] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_ranges_pick_each_mlps_layers_with_log_std_beside_the_actor_head() {
        let cfg = ModelConfig {
            hidden: vec![4],
            ..ModelConfig::default()
        };
        let discrete = EnvSpec {
            obs_dim: 2,
            action: ActionSpace::Discrete(vec![2]),
        };
        let p = Policy::new(&discrete, &cfg).unwrap();
        // Actor: [0, 12) layer 0 (2x4 + 4), [12, 22) layer 1 (4x2 + 2); critic from 22:
        // [22, 34) layer 0, [34, 39) layer 1 (4x1 + 1).
        assert_eq!(p.param_count(), 39);
        assert_eq!(p.layer_ranges(&[1]).unwrap(), vec![12..22, 34..39]);
        assert_eq!(p.layer_ranges(&[0]).unwrap(), vec![0..12, 22..34]);
        assert_eq!(p.layer_ranges(&[0, 1]).unwrap(), vec![0..39], "merged");
        let continuous = EnvSpec {
            obs_dim: 2,
            action: ActionSpace::Continuous(2),
        };
        let p = Policy::new(&continuous, &cfg).unwrap();
        // Actor MLP 22, log_std [22, 24), critic from 24.
        assert_eq!(p.layer_ranges(&[1]).unwrap(), vec![12..24, 36..41]);
        assert_eq!(p.layer_ranges(&[0]).unwrap(), vec![0..12, 24..36]);
        for bad in [&[][..], &[2], &[1, 0], &[1, 1]] {
            assert!(
                matches!(p.layer_ranges(bad), Err(RlError::Config { .. })),
                "{bad:?}"
            );
        }
    }

    fn spec_discrete() -> EnvSpec {
        EnvSpec {
            obs_dim: 10,
            action: ActionSpace::Discrete(vec![3, 3, 3]),
        }
    }

    fn spec_continuous() -> EnvSpec {
        EnvSpec {
            obs_dim: 6,
            action: ActionSpace::Continuous(3),
        }
    }

    #[test]
    fn layout_counts_match_the_documented_formula() {
        let cfg = ModelConfig::default();
        let p = Policy::new(&spec_discrete(), &cfg).unwrap();
        let mlp = |s: &[usize]| s.windows(2).map(|w| w[0] * w[1] + w[1]).sum::<usize>();
        let actor = mlp(&[10, 128, 128, 128, 9]);
        let critic = mlp(&[10, 128, 128, 128, 1]);
        assert_eq!(p.param_count(), actor + critic);
        let shape = p.shape();
        assert_eq!(
            (shape.actor_len, shape.critic_len, shape.log_std_len),
            (actor, critic, 0)
        );
        let pc = Policy::new(&spec_continuous(), &cfg).unwrap();
        let actor_c = mlp(&[6, 128, 128, 128, 3]) + 3;
        assert_eq!(pc.shape().actor_len, actor_c);
        assert_eq!(
            param_count(&spec_continuous(), &cfg).unwrap(),
            actor_c + mlp(&[6, 128, 128, 128, 1])
        );
    }

    #[test]
    fn init_is_deterministic_orthogonal_and_seed_dependent() {
        let cfg = ModelConfig {
            hidden: vec![16, 8],
            init_log_std: -0.5,
            ..ModelConfig::default()
        };
        let policy = Policy::new(&spec_continuous(), &cfg).unwrap();
        let a = policy.init(7);
        assert_eq!(a, policy.init(7));
        assert_ne!(a, policy.init(8));
        let (actor, log_std, critic) = policy.split(&a);
        assert!(log_std.iter().all(|&v| v == -0.5));
        // Layer 0 of the actor: 16 x 6, columns orthonormal times sqrt 2.
        let (n_in, n_out, w, b) = policy.actor().layer(0);
        let w0 = &actor[w..b];
        for i in 0..n_in {
            for j in 0..n_in {
                let dot: f32 = (0..n_out)
                    .map(|o| w0[o * n_in + i] * w0[o * n_in + j])
                    .sum();
                let want = if i == j { 2.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-5, "cols {i},{j}: {dot}");
            }
        }
        assert!(actor[b..b + n_out].iter().all(|&v| v == 0.0));
        // Layer 1: 8 x 16 (out < in): rows orthonormal times sqrt 2.
        let (n_in, n_out, w, _) = policy.actor().layer(1);
        for i in 0..n_out {
            let dot: f32 = (0..n_in).map(|k| actor[w + i * n_in + k].powi(2)).sum();
            assert!((dot - 2.0).abs() < 1e-5);
        }
        // Actor head gain 0.01, critic head gain 1: 3 x 8 and 1 x 8, rows of norm gain.
        let (n_in, _, w, _) = policy.actor().layer(2);
        let norm: f32 = (0..n_in).map(|k| actor[w + k].powi(2)).sum::<f32>().sqrt();
        assert!((norm - 0.01).abs() < 1e-6);
        let (n_in, _, w, _) = policy.critic().layer(2);
        let norm: f32 = (0..n_in).map(|k| critic[w + k].powi(2)).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5);
    }

    #[test]
    fn init_bits_are_pinned() {
        // Consensus: genesis commits to these bits. Changing the init changes every chain.
        let cfg = ModelConfig {
            hidden: vec![4],
            ..ModelConfig::default()
        };
        let spec = EnvSpec {
            obs_dim: 2,
            action: ActionSpace::Discrete(vec![2]),
        };
        let p = init(&spec, &cfg, 1).unwrap();
        let digest = p
            .iter()
            .fold(0u64, |h, v| h.rotate_left(7) ^ u64::from(v.to_bits()));
        assert_eq!(p.len(), (8 + 4 + 8 + 2) + (8 + 4 + 4 + 1));
        assert_eq!(digest, PINNED_DIGEST, "init bits changed: {p:?}");
    }

    const PINNED_DIGEST: u64 = 13_894_655_854_358_041_074;

    #[test]
    fn export_import_round_trips_every_bit() {
        let policy = Policy::new(&spec_discrete(), &ModelConfig::small()).unwrap();
        let mut p = policy.init(3);
        p[0] = f32::from_bits(0x7fc0_1234); // a NaN payload survives too
        p[1] = -0.0;
        let bytes = export_params(&p);
        let back = import_params(&bytes, policy.param_count()).unwrap();
        assert!(p.iter().zip(&back).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(
            import_params(&bytes[4..], policy.param_count()),
            Err(RlError::ParamCount {
                got: policy.param_count() - 1,
                expected: policy.param_count()
            })
        );
    }

    #[test]
    fn acting_gives_consistent_log_probs_and_deterministic_actions() {
        let policy = Policy::new(&spec_discrete(), &ModelConfig::small()).unwrap();
        let params = policy.init(1);
        let obs: Vec<f32> = (0..20).map(|i| (i as f32 * 0.3).sin()).collect();
        let mut ws = PolicyWorkspace::new();
        let mut acts = Actions::zeros(&policy.spec().action, 2);
        let (mut logp, mut values) = ([0.0; 2], [0.0; 2]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        policy.act(
            &params,
            &obs,
            &mut rng,
            &mut ws,
            &mut acts,
            &mut logp,
            &mut values,
        );
        // Near-uniform initial policy over 3 x 3 options: logp close to -3 ln 3.
        assert!(
            logp.iter().all(|&l| (l + 3.0 * 3.0_f32.ln()).abs() < 0.05),
            "{logp:?}"
        );
        let mut v2 = [0.0; 2];
        policy.values(&params, &obs, &mut ws, &mut v2);
        assert_eq!(values, v2);
        let mut det = Actions::zeros(&policy.spec().action, 1);
        policy.act_deterministic(&params, &obs[..10], &mut ws, &mut det);
        let mut det2 = det.clone();
        policy.act_deterministic(&params, &obs[..10], &mut ws, &mut det2);
        assert_eq!(det, det2);
    }
}
