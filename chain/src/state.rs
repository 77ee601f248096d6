//! The chain state: the global model (parameters plus server-optimizer state) after a block,
//! its canonical encoding and `model_root`, and the state transition
//! `apply(model(P), aggregate(updates))` that header rule 7 checks.
//!
//! Data flow: `aggregate.rs` produces `g_bar` from a block's updates; [`apply`] turns the
//! parent's [`ModelState`] into the child's; [`apply_updates`] is the two together with the
//! genesis rule and optimizer (the block's state transition: validation rule 7, the
//! miner's template and every replay call exactly it); [`ModelState::model_root`] is what the header
//! commits to; the store keeps encoded states (tip and snapshots).
//!
//! Updates are pseudo-gradients (`base - new`), so the server step is a descent step:
//! `sgd` is `w <- w - lr * g_bar` (the paper's `w <- w - xi * g_bar`; `lr = 1` with `mean` is
//! FedAvg). `adam` is Kingma & Ba's Adam with bias correction, where `beta1^t` and `beta2^t`
//! are carried in the state and advanced by one f32 multiplication per block, never by
//! `powf` (libm is not guaranteed bit-identical across platforms). Its exact per-element
//! expressions are on [`ServerOptimizer::Adam`]. `momentum` is heavy-ball server momentum
//! (FedAvgM, Hsu et al. 2019): the buffer `u = beta * u + g_bar` is chain state, so a block's
//! step carries the swarm's recent direction, `1 / (1 - beta)` times the per-block mean once
//! the direction is steady. The determinism argument of aggregate.rs
//! applies here too; the one extra operation is `f32::sqrt`, which IEEE 754 requires to be
//! correctly rounded (LLVM's `sqrt` intrinsic, `sqrtss` / `fsqrt`).
//!
//! With genesis `limits.max_step_norm = S` the block's change is bounded: `g_bar` is scaled
//! to norm `S` before the optimizer and the parameter change to norm `S` after it
//! ([`apply_updates`]), so no block, whatever its updates, aggregation or optimizer,
//! moves the model further than `S`. With `limits.shares.step_weight` the bound is
//! `S * min(1, W / step_weight)`, `W` the block's total share weight
//! (`share::step_bound`): a block moves the model only as far as the work it carries.
//!
//! A state with any NaN or infinity is never produced: [`apply`] returns
//! `ChainError::NonFiniteState` and the block that caused it is invalid.
//!
//! # Encoding (canonical; `model_root = sha256(encoding)`)
//!
//! ```text
//! params_bytes          = u32 LE n || n x f32 LE bits
//! optimizer_state_bytes = u8 0                                           (sgd: no state)
//!                       | u8 1 || u64 LE step || f32 beta1^t || f32 beta2^t
//!                              || u32 LE n || n x f32 m || u32 LE n || n x f32 v   (adam)
//!                       | u8 2 || u32 LE n || n x f32 u                  (momentum)
//! ```

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::ChainError;
use crate::aggregate::{UpdateView, aggregate};
use crate::encode::Reader;
use crate::genesis::Genesis;
use crate::hash::{BlockHash, ModelRoot};
use crate::update::UpdateMsg;
use crate::validate::l2_norm;

/// The server optimizer chosen by genesis (`server_optimizer`). A consensus rule.
///
/// JSON: `{"kind":"sgd","lr":1.0}` or
/// `{"kind":"adam","lr":0.01,"beta1":0.9,"beta2":0.999,"eps":1e-8}` or
/// `{"kind":"momentum","lr":0.5,"beta":0.5}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ServerOptimizer {
    /// `w <- w - lr * g`.
    Sgd {
        /// Server learning rate (`xi` in the paper).
        lr: f32,
    },
    /// Adam. Per block: `t += 1; b1t *= beta1; b2t *= beta2;` then per element, in f32,
    /// ```text
    /// m = beta1 * m + (1 - beta1) * g
    /// v = beta2 * v + (1 - beta2) * (g * g)
    /// w = w - (lr * (m / (1 - b1t))) / (sqrt(v / (1 - b2t)) + eps)
    /// ```
    /// with `(1 - beta1)`, `(1 - beta2)`, `(1 - b1t)`, `(1 - b2t)` each rounded to f32 once.
    Adam {
        /// Step size.
        lr: f32,
        /// First-moment decay, in `[0, 1)`.
        beta1: f32,
        /// Second-moment decay, in `[0, 1)`.
        beta2: f32,
        /// Denominator guard, `> 0`.
        eps: f32,
    },
    /// Heavy-ball momentum (FedAvgM). Per element, in f32, in index order,
    /// ```text
    /// u = beta * u + g
    /// w = w - lr * u
    /// ```
    /// each product and each sum rounded once. `beta = 0` is `sgd(lr)`.
    Momentum {
        /// Step size.
        lr: f32,
        /// Momentum decay, in `[0, 1)`: at 1 the buffer would never forget a step.
        beta: f32,
    },
}

impl ServerOptimizer {
    /// Checks the parameters are in range (genesis loading calls this).
    ///
    /// # Errors
    /// `BadParameter` naming the field.
    pub fn check(&self) -> Result<(), ChainError> {
        fn positive(field: &'static str, x: f32) -> Result<(), ChainError> {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(ChainError::BadParameter {
                    field,
                    got: x.to_string(),
                    expected: "finite, > 0",
                })
            }
        }
        fn unit(field: &'static str, x: f32) -> Result<(), ChainError> {
            if (0.0..1.0).contains(&x) {
                Ok(())
            } else {
                Err(ChainError::BadParameter {
                    field,
                    got: x.to_string(),
                    expected: "in [0, 1)",
                })
            }
        }
        match *self {
            Self::Sgd { lr } => positive("server_optimizer.lr", lr),
            Self::Adam {
                lr,
                beta1,
                beta2,
                eps,
            } => {
                positive("server_optimizer.lr", lr)?;
                unit("server_optimizer.beta1", beta1)?;
                unit("server_optimizer.beta2", beta2)?;
                positive("server_optimizer.eps", eps)
            }
            Self::Momentum { lr, beta } => {
                positive("server_optimizer.lr", lr)?;
                unit("server_optimizer.beta", beta)
            }
        }
    }

    fn state_kind(&self) -> &'static str {
        match self {
            Self::Sgd { .. } => "none",
            Self::Adam { .. } => "adam",
            Self::Momentum { .. } => "momentum",
        }
    }
}

/// Adam's moments and bias-correction powers: part of the chain state and of `model_root`.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    /// First moment, one per parameter.
    pub m: Vec<f32>,
    /// Second moment, one per parameter.
    pub v: Vec<f32>,
    /// Steps taken (blocks applied since genesis).
    pub step: u64,
    /// `beta1^step`, by repeated f32 multiplication from 1.0.
    pub beta1_pow: f32,
    /// `beta2^step`, by repeated f32 multiplication from 1.0.
    pub beta2_pow: f32,
}

/// The server optimizer's state.
#[derive(Debug, Clone, PartialEq)]
pub enum OptimizerState {
    /// SGD keeps no state.
    None,
    /// Adam's moments.
    Adam(AdamState),
    /// The momentum buffer `u`, one per parameter.
    Momentum(Vec<f32>),
}

impl OptimizerState {
    fn kind(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Adam(_) => "adam",
            Self::Momentum(_) => "momentum",
        }
    }
}

/// The global model after a block. Invariant: every value is finite and the optimizer
/// vectors have the parameters' length (constructors and [`apply`] enforce it).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelState {
    params: Vec<f32>,
    optimizer: OptimizerState,
}

impl ModelState {
    /// The state at genesis: `params` with a fresh optimizer state (Adam moments zero,
    /// powers 1.0, step 0; the momentum buffer zero).
    ///
    /// # Errors
    /// A non-finite parameter, or optimizer parameters out of range.
    pub fn genesis(params: Vec<f32>, optimizer: &ServerOptimizer) -> Result<Self, ChainError> {
        optimizer.check()?;
        check_finite("params", &params)?;
        let optimizer = match optimizer {
            ServerOptimizer::Sgd { .. } => OptimizerState::None,
            ServerOptimizer::Adam { .. } => OptimizerState::Adam(AdamState {
                m: vec![0.0; params.len()],
                v: vec![0.0; params.len()],
                step: 0,
                beta1_pow: 1.0,
                beta2_pow: 1.0,
            }),
            ServerOptimizer::Momentum { .. } => OptimizerState::Momentum(vec![0.0; params.len()]),
        };
        Ok(Self { params, optimizer })
    }

    /// The model parameters (the flat actor-critic vector).
    #[must_use]
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The optimizer state.
    #[must_use]
    pub fn optimizer(&self) -> &OptimizerState {
        &self.optimizer
    }

    /// The parameters, by value.
    #[must_use]
    pub fn into_params(self) -> Vec<f32> {
        self.params
    }

    /// `sha256(params_bytes || optimizer_state_bytes)`, streamed (no intermediate buffer).
    #[must_use]
    pub fn model_root(&self) -> ModelRoot {
        let mut h = Sha256::new();
        self.write(&mut |b| h.update(b));
        ModelRoot::from_bytes(h.finalize().into())
    }

    /// The canonical encoding (module docs).
    #[must_use]
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.encoded_len());
        self.write(&mut |b| out.extend_from_slice(b));
        out
    }

    /// The longest encoding a state of `n_params` parameters can have (with Adam's two
    /// moment vectors): the bound a reader of untrusted bytes checks before reading.
    #[must_use]
    pub fn max_encoded_len(n_params: usize) -> usize {
        let vec_len = n_params.saturating_mul(4).saturating_add(4);
        vec_len.saturating_mul(3).saturating_add(1 + 8 + 4 + 4)
    }

    /// Length of [`Self::encode`]'s output.
    #[must_use]
    pub fn encoded_len(&self) -> usize {
        let vec_len = |n: usize| n.saturating_mul(4).saturating_add(4);
        let opt = match &self.optimizer {
            OptimizerState::None => 1,
            OptimizerState::Adam(a) => (1 + 8 + 4 + 4usize)
                .saturating_add(vec_len(a.m.len()))
                .saturating_add(vec_len(a.v.len())),
            OptimizerState::Momentum(u) => 1usize.saturating_add(vec_len(u.len())),
        };
        vec_len(self.params.len()).saturating_add(opt)
    }

    fn write(&self, sink: &mut dyn FnMut(&[u8])) {
        write_f32s(sink, &self.params);
        match &self.optimizer {
            OptimizerState::None => sink(&[0]),
            OptimizerState::Adam(a) => {
                sink(&[1]);
                sink(&a.step.to_le_bytes());
                sink(&a.beta1_pow.to_bits().to_le_bytes());
                sink(&a.beta2_pow.to_bits().to_le_bytes());
                write_f32s(sink, &a.m);
                write_f32s(sink, &a.v);
            }
            OptimizerState::Momentum(u) => {
                sink(&[2]);
                write_f32s(sink, u);
            }
        }
    }

    /// Decodes a state of a model with `n_params` parameters. Rejects other lengths (before
    /// allocating), unknown tags, non-finite values, powers outside `[0, 1]`, and trailing
    /// bytes, so `encode(decode(b)) == b` for every accepted `b`.
    ///
    /// # Errors
    /// `StateEncoding` describing the first problem.
    pub fn decode(bytes: &[u8], n_params: usize) -> Result<Self, ChainError> {
        let mut r = Reader::new(bytes);
        let params = read_f32s(&mut r, n_params, "params")?;
        let optimizer = match r.array::<1>().map_err(state_err)? {
            [0] => OptimizerState::None,
            [1] => {
                let step = r.u64().map_err(state_err)?;
                let beta1_pow = r.f32().map_err(state_err)?;
                let beta2_pow = r.f32().map_err(state_err)?;
                for p in [beta1_pow, beta2_pow] {
                    if !(0.0..=1.0).contains(&p) {
                        return Err(ChainError::StateEncoding(format!(
                            "adam beta power {p} outside [0, 1]"
                        )));
                    }
                }
                let m = read_f32s(&mut r, n_params, "adam.m")?;
                let v = read_f32s(&mut r, n_params, "adam.v")?;
                OptimizerState::Adam(AdamState {
                    m,
                    v,
                    step,
                    beta1_pow,
                    beta2_pow,
                })
            }
            [2] => OptimizerState::Momentum(read_f32s(&mut r, n_params, "momentum.u")?),
            [t] => {
                return Err(ChainError::StateEncoding(format!(
                    "unknown optimizer tag {t}"
                )));
            }
        };
        r.finish().map_err(state_err)?;
        Ok(Self { params, optimizer })
    }

    /// Consuming form of [`apply`] (no copy of the vectors); what block replay uses.
    ///
    /// # Errors
    /// As [`apply`].
    pub fn into_applied(
        mut self,
        aggregate: &[f32],
        optimizer: &ServerOptimizer,
    ) -> Result<Self, ChainError> {
        if aggregate.len() != self.params.len() {
            return Err(ChainError::AggregateLength {
                got: aggregate.len(),
                expected: self.params.len(),
            });
        }
        match (optimizer, &mut self.optimizer) {
            (&ServerOptimizer::Sgd { lr }, OptimizerState::None) => {
                sgd_step(&mut self.params, aggregate, lr);
            }
            (
                &ServerOptimizer::Adam {
                    lr,
                    beta1,
                    beta2,
                    eps,
                },
                OptimizerState::Adam(st),
            ) => {
                adam_step(
                    &mut self.params,
                    st,
                    aggregate,
                    AdamParams {
                        lr,
                        beta1,
                        beta2,
                        eps,
                    },
                )?;
            }
            (&ServerOptimizer::Momentum { lr, beta }, OptimizerState::Momentum(u)) => {
                momentum_step(&mut self.params, u, aggregate, lr, beta);
            }
            (opt, st) => {
                return Err(ChainError::OptimizerMismatch {
                    got: st.kind(),
                    expected: opt.state_kind(),
                });
            }
        }
        check_finite("params", &self.params)?;
        if let OptimizerState::Adam(st) = &self.optimizer {
            check_finite("adam.m", &st.m)?;
            check_finite("adam.v", &st.v)?;
        }
        if let OptimizerState::Momentum(u) = &self.optimizer {
            check_finite("momentum.u", u)?;
        }
        Ok(self)
    }
}

/// The state after applying `aggregate` (a pseudo-gradient) to `state` with `optimizer`.
///
/// # Errors
/// Length mismatch, optimizer/state kind mismatch, step counter overflow, or a non-finite
/// result (`NonFiniteState`: the block is invalid).
pub fn apply(
    state: &ModelState,
    aggregate: &[f32],
    optimizer: &ServerOptimizer,
) -> Result<ModelState, ChainError> {
    state.clone().into_applied(aggregate, optimizer)
}

/// The aggregate of `msgs` (block order) applied to `parent_state`: the state after a block
/// at `height` (which decides the updates' share weights, `share::weight`, and with
/// `limits.lag_weights` their lags, `lag::lag_factor`, from `base_height`, which finds a
/// known block's height: storage as a closure).
///
/// # Errors
/// Aggregation errors (too few updates for the rule, a zero sample total), a base outside
/// the window under lag weights, or a non-finite resulting state: the block is invalid.
pub fn apply_updates(
    genesis: &Genesis,
    height: u64,
    parent_state: &ModelState,
    msgs: &[UpdateMsg],
    base_height: impl Fn(&BlockHash) -> Option<u64>,
) -> Result<ModelState, ChainError> {
    let mut views = Vec::with_capacity(msgs.len());
    // The work the block carries (its step bound): share weights alone, before lateness.
    let mut block_weight = 0u64;
    for (index, m) in msgs.iter().enumerate() {
        let shares = crate::share::weight(genesis, m, height);
        block_weight = block_weight.saturating_add(shares);
        let lag = crate::lag::lag_factor(genesis.limits(), index, m, height, &base_height)?;
        views.push(UpdateView {
            values: m.update(),
            samples: m.samples(),
            weight: shares.saturating_mul(lag),
        });
    }
    let cfg = genesis.config();
    let mut g_bar = aggregate(cfg.aggregation, &views)?;
    let Some(max_step) = cfg.limits.max_step_norm else {
        return apply(parent_state, &g_bar, &cfg.server_optimizer);
    };
    let bound = crate::share::step_bound(max_step, cfg.limits.shares.as_ref(), block_weight);
    scale_to_norm(&mut g_bar, bound);
    let mut next = apply(parent_state, &g_bar, &cfg.server_optimizer)?;
    bound_step(parent_state.params(), &mut next.params, bound)?;
    Ok(next)
}

/// Scales `v` by `(bound / |v|) as f32` when its L2 norm (validation's f64 norm) exceeds
/// `bound`; a shorter vector is left as it is, bit for bit.
#[allow(clippy::arithmetic_side_effects, clippy::cast_possible_truncation)] // f32/f64 only
fn scale_to_norm(v: &mut [f32], bound: f64) {
    let norm = l2_norm(v);
    if norm > bound {
        let c = (bound / norm) as f32;
        for x in v.iter_mut() {
            *x *= c;
        }
    }
}

/// Rule 7's step bound: the change `d = new - old` (f32, element-wise) is replaced by
/// `d * c`, `c = (bound / |d|) as f32`, when `|d| > bound`, so `new = old + d * c`.
///
/// # Errors
/// `NonFiniteState` when a difference overflows (two finite f32 can differ by more than
/// `f32::MAX`): such a block is invalid rather than scaled.
#[allow(clippy::arithmetic_side_effects, clippy::cast_possible_truncation)] // f32/f64 only
fn bound_step(old: &[f32], new: &mut [f32], bound: f64) -> Result<(), ChainError> {
    let mut step: Vec<f32> = new.iter().zip(old).map(|(&n, &o)| n - o).collect();
    check_finite("step", &step)?;
    let norm = l2_norm(&step);
    if norm > bound {
        scale_to_norm(&mut step, bound);
        for ((n, &o), &d) in new.iter_mut().zip(old).zip(&step) {
            *n = o + d;
        }
        check_finite("params", new)?;
    }
    Ok(())
}

#[allow(clippy::arithmetic_side_effects)] // f32 only
fn sgd_step(w: &mut [f32], g: &[f32], lr: f32) {
    for (w, &g) in w.iter_mut().zip(g) {
        *w -= lr * g;
    }
}

#[allow(clippy::arithmetic_side_effects)] // f32 only
fn momentum_step(w: &mut [f32], u: &mut [f32], g: &[f32], lr: f32, beta: f32) {
    for ((w, u), &g) in w.iter_mut().zip(u.iter_mut()).zip(g) {
        *u = beta * *u + g;
        *w -= lr * *u;
    }
}

#[derive(Clone, Copy)]
struct AdamParams {
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
}

#[allow(clippy::arithmetic_side_effects)] // f32 only; the u64 step is checked
fn adam_step(
    w: &mut [f32],
    st: &mut AdamState,
    g: &[f32],
    p: AdamParams,
) -> Result<(), ChainError> {
    st.step = st.step.checked_add(1).ok_or(ChainError::BadParameter {
        field: "adam.step",
        got: u64::MAX.to_string(),
        expected: "< u64::MAX",
    })?;
    st.beta1_pow *= p.beta1;
    st.beta2_pow *= p.beta2;
    let (omb1, omb2) = (1.0 - p.beta1, 1.0 - p.beta2);
    let (c1, c2) = (1.0 - st.beta1_pow, 1.0 - st.beta2_pow);
    for (((w, m), v), &g) in w.iter_mut().zip(&mut st.m).zip(&mut st.v).zip(g) {
        *m = p.beta1 * *m + omb1 * g;
        *v = p.beta2 * *v + omb2 * (g * g);
        let m_hat = *m / c1;
        let v_hat = *v / c2;
        *w -= (p.lr * m_hat) / (v_hat.sqrt() + p.eps);
    }
    Ok(())
}

fn check_finite(what: &'static str, xs: &[f32]) -> Result<(), ChainError> {
    // Branch-free scan first (vectorises); find the index only on failure.
    if xs.iter().fold(true, |ok, x| ok & x.is_finite()) {
        return Ok(());
    }
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(ChainError::NonFiniteState {
            what,
            index,
            value: xs.get(index).copied().unwrap_or(f32::NAN),
        }),
    }
}

/// Writes `u32 LE len || f32 LE bits...` in 16 KiB pieces.
fn write_f32s(sink: &mut dyn FnMut(&[u8]), xs: &[f32]) {
    // Lengths are model sizes (far below 2^32); a larger vector cannot be built by decode.
    sink(&u32::try_from(xs.len()).unwrap_or(u32::MAX).to_le_bytes());
    let mut buf = [0u8; 16 * 1024];
    for chunk in xs.chunks(buf.len() / 4) {
        for (dst, x) in buf.chunks_exact_mut(4).zip(chunk) {
            dst.copy_from_slice(&x.to_bits().to_le_bytes());
        }
        sink(buf.get(..chunk.len().saturating_mul(4)).unwrap_or(&[]));
    }
}

/// Reports a codec failure inside a stored state as a state-encoding error.
#[allow(clippy::needless_pass_by_value, reason = "the shape `map_err` passes")]
fn state_err(e: ChainError) -> ChainError {
    ChainError::StateEncoding(e.to_string())
}

/// A `u32`-prefixed vector of exactly `expected` finite f32 values; the length is checked
/// before anything is allocated.
fn read_f32s(
    r: &mut Reader<'_>,
    expected: usize,
    what: &'static str,
) -> Result<Vec<f32>, ChainError> {
    let n = r.u32().map_err(state_err)?;
    if usize::try_from(n).ok() != Some(expected) {
        return Err(ChainError::StateEncoding(format!(
            "{what}: length {n}, expected {expected}"
        )));
    }
    let bytes = r
        .take(expected.saturating_mul(4))
        .map_err(|e| ChainError::StateEncoding(format!("{what}: {e}")))?;
    let xs = crate::encode::f32s_from_le(bytes);
    check_finite(what, &xs).map_err(state_err)?;
    Ok(xs)
}

#[cfg(test)]
#[allow(
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects,
    clippy::unwrap_used
)]
mod tests {
    use super::*;

    const ADAM: ServerOptimizer = ServerOptimizer::Adam {
        lr: 0.1,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    };

    #[test]
    fn the_longest_encoding_is_an_adam_state() {
        let adam = ModelState::genesis(vec![0.5; 7], &ADAM).unwrap();
        assert_eq!(adam.encode().len(), ModelState::max_encoded_len(7));
        let sgd = ModelState::genesis(vec![0.5; 7], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        assert!(sgd.encode().len() < ModelState::max_encoded_len(7));
    }

    #[test]
    fn sgd_is_descent_on_the_pseudo_gradient() {
        let s = ModelState::genesis(vec![1.0, 2.0], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        let next = apply(&s, &[0.25, -1.0], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        // lr 1 with the mean pseudo-gradient lands exactly on the workers' average model.
        assert_eq!(next.params(), &[0.75, 3.0]);
        let half = apply(&s, &[0.5, -1.0], &ServerOptimizer::Sgd { lr: 0.5 }).unwrap();
        assert_eq!(half.params(), &[0.75, 2.5]);
    }

    #[test]
    fn adam_matches_a_hand_computation() {
        let g1 = [1.0f32, -2.0, 0.0];
        let g2 = [0.5f32, 1.0, 3.0];
        let s0 = ModelState::genesis(vec![0.5, 0.5, -1.0], &ADAM).unwrap();
        let s2 = apply(&apply(&s0, &g1, &ADAM).unwrap(), &g2, &ADAM).unwrap();

        // f64 textbook Adam, two steps.
        let (lr, b1, b2, eps) = (0.1f64, 0.9f64, 0.999f64, 1e-8f64);
        for j in 0..3 {
            let (mut w, mut m, mut v) = (f64::from(s0.params()[j]), 0.0, 0.0);
            for (t, g) in [(1, f64::from(g1[j])), (2, f64::from(g2[j]))] {
                m = b1 * m + (1.0 - b1) * g;
                v = b2 * v + (1.0 - b2) * g * g;
                let mh = m / (1.0 - b1.powi(t));
                let vh = v / (1.0 - b2.powi(t));
                w -= lr * mh / (vh.sqrt() + eps);
            }
            let got = f64::from(s2.params()[j]);
            assert!((got - w).abs() < 1e-5, "param {j}: {got} vs {w}");
        }
        // Step 1 moves each coordinate with a nonzero gradient by ~lr against its sign.
        let s1 = apply(&s0, &g1, &ADAM).unwrap();
        assert!((s1.params()[0] - 0.4).abs() < 1e-5);
        assert!((s1.params()[1] - 0.6).abs() < 1e-5);
        assert_eq!(s1.params()[2], -1.0);
        let OptimizerState::Adam(st) = s2.optimizer() else {
            panic!("not adam")
        };
        assert_eq!(st.step, 2);
        assert_eq!(st.beta1_pow, 0.9f32 * 0.9f32);
        assert_eq!(st.beta2_pow, 0.999f32 * 0.999f32);
    }

    #[test]
    fn non_finite_results_and_mismatches_are_errors() {
        let s = ModelState::genesis(vec![f32::MAX], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        let err = apply(&s, &[-f32::MAX], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap_err();
        assert!(matches!(
            err,
            ChainError::NonFiniteState {
                what: "params",
                index: 0,
                ..
            }
        ));
        let err = apply(&s, &[1.0, 2.0], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap_err();
        assert!(matches!(
            err,
            ChainError::AggregateLength {
                got: 2,
                expected: 1
            }
        ));
        let err = apply(&s, &[1.0], &ADAM).unwrap_err();
        assert!(matches!(
            err,
            ChainError::OptimizerMismatch {
                got: "none",
                expected: "adam"
            }
        ));
        assert!(ModelState::genesis(vec![f32::NAN], &ADAM).is_err());
        let bad = ServerOptimizer::Adam {
            lr: 0.1,
            beta1: 1.0,
            beta2: 0.9,
            eps: 1e-8,
        };
        assert!(matches!(
            ModelState::genesis(vec![0.0], &bad),
            Err(ChainError::BadParameter {
                field: "server_optimizer.beta1",
                ..
            })
        ));
    }

    #[test]
    fn encoding_roundtrips_and_rejects_bad_bytes() {
        let s = ModelState::genesis(vec![1.0, -0.0, 3.5], &ADAM).unwrap();
        let s = apply(&s, &[0.1, 0.2, -0.3], &ADAM).unwrap();
        let bytes = s.encode();
        assert_eq!(bytes.len(), s.encoded_len());
        let back = ModelState::decode(&bytes, 3).unwrap();
        assert_eq!(back.encode(), bytes);
        assert_eq!(back.model_root(), s.model_root());
        assert_eq!(
            s.model_root(),
            ModelRoot::from_bytes(crate::hash::sha256(&bytes))
        );
        assert!(ModelState::decode(&bytes, 4).is_err());
        let mut trailing = bytes.clone();
        trailing.push(0);
        assert!(ModelState::decode(&trailing, 3).is_err());
        assert!(ModelState::decode(&bytes[..bytes.len() - 1], 3).is_err());
        let mut nan = bytes;
        nan[4..8].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
        assert!(ModelState::decode(&nan, 3).is_err());
        let sgd = ModelState::genesis(vec![2.0], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        assert_eq!(sgd.encode(), [1, 0, 0, 0, 0, 0, 0, 64, 0]);
    }

    const MOMENTUM: ServerOptimizer = ServerOptimizer::Momentum { lr: 0.5, beta: 0.5 };

    #[test]
    fn momentum_matches_a_hand_computation() {
        // Powers of two throughout, so every f32 operation is exact and the expected values
        // are the textbook heavy-ball recurrence.
        let s0 = ModelState::genesis(vec![0.5, 0.5, -1.0], &MOMENTUM).unwrap();
        let s1 = apply(&s0, &[1.0, -2.0, 0.0], &MOMENTUM).unwrap();
        assert_eq!(s1.params(), &[0.0, 1.5, -1.0]);
        assert_eq!(
            s1.optimizer(),
            &OptimizerState::Momentum(vec![1.0, -2.0, 0.0])
        );
        // u = 0.5 * u + g: the second step keeps half the first one's direction.
        let s2 = apply(&s1, &[0.5, 1.0, 3.0], &MOMENTUM).unwrap();
        assert_eq!(
            s2.optimizer(),
            &OptimizerState::Momentum(vec![1.0, 0.0, 3.0])
        );
        assert_eq!(s2.params(), &[-0.5, 1.5, -2.5]);
        // A zero aggregate still moves the model along the buffer.
        let s3 = apply(&s2, &[0.0; 3], &MOMENTUM).unwrap();
        assert_eq!(s3.params(), &[-0.75, 1.5, -3.25]);
    }

    #[test]
    fn momentum_without_decay_is_sgd() {
        let opt = ServerOptimizer::Momentum { lr: 0.7, beta: 0.0 };
        let sgd = ServerOptimizer::Sgd { lr: 0.7 };
        let (mut m, mut s) = (
            ModelState::genesis(vec![0.3, -1.1], &opt).unwrap(),
            ModelState::genesis(vec![0.3, -1.1], &sgd).unwrap(),
        );
        for g in [[0.25f32, -0.1], [1.5, 0.2], [-0.3, 0.9]] {
            m = apply(&m, &g, &opt).unwrap();
            s = apply(&s, &g, &sgd).unwrap();
            assert_eq!(m.params(), s.params());
        }
    }

    #[test]
    fn momentum_state_roundtrips_and_model_root_covers_the_buffer() {
        let s = ModelState::genesis(vec![1.0, -0.0, 3.5], &MOMENTUM).unwrap();
        let s = apply(&s, &[0.1, 0.2, -0.3], &MOMENTUM).unwrap();
        let bytes = s.encode();
        assert_eq!(bytes.len(), s.encoded_len());
        assert_eq!(bytes.len(), 4 + 12 + 1 + 4 + 12);
        assert_eq!(bytes[16], 2, "momentum tag");
        assert!(bytes.len() < ModelState::max_encoded_len(3));
        let back = ModelState::decode(&bytes, 3).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.encode(), bytes);
        // Same parameters, another buffer: another state, another root.
        let mut other = bytes.clone();
        other[21..25].copy_from_slice(&7.0f32.to_bits().to_le_bytes());
        let other = ModelState::decode(&other, 3).unwrap();
        assert_eq!(other.params(), s.params());
        assert_ne!(other.model_root(), s.model_root());
        // A buffer of the wrong length, a non-finite buffer value and a truncated buffer are
        // refused.
        assert!(ModelState::decode(&bytes, 2).is_err());
        let mut nan = bytes.clone();
        nan[29..33].copy_from_slice(&f32::INFINITY.to_bits().to_le_bytes());
        assert!(matches!(
            ModelState::decode(&nan, 3),
            Err(ChainError::StateEncoding(_))
        ));
        assert!(ModelState::decode(&bytes[..bytes.len() - 1], 3).is_err());
        // The sgd state of the same params is a different root: the tag is committed.
        let sgd =
            ModelState::genesis(vec![1.0, -0.0, 3.5], &ServerOptimizer::Sgd { lr: 0.5 }).unwrap();
        let fresh = ModelState::genesis(vec![1.0, -0.0, 3.5], &MOMENTUM).unwrap();
        assert_ne!(sgd.model_root(), fresh.model_root());
    }

    #[test]
    fn momentum_errors_name_their_parameter() {
        let bad = |lr: f32, beta: f32| match ModelState::genesis(
            vec![0.0],
            &ServerOptimizer::Momentum { lr, beta },
        ) {
            Err(ChainError::BadParameter { field, .. }) => field,
            other => panic!("expected BadParameter, got {other:?}"),
        };
        assert_eq!(bad(0.0, 0.9), "server_optimizer.lr");
        assert_eq!(bad(f32::INFINITY, 0.9), "server_optimizer.lr");
        assert_eq!(bad(1.0, 1.0), "server_optimizer.beta");
        assert_eq!(bad(1.0, -0.1), "server_optimizer.beta");
        assert_eq!(bad(1.0, f32::NAN), "server_optimizer.beta");
        // A momentum chain cannot apply a state of another optimizer, nor the reverse.
        let sgd = ModelState::genesis(vec![0.0], &ServerOptimizer::Sgd { lr: 1.0 }).unwrap();
        assert!(matches!(
            apply(&sgd, &[1.0], &MOMENTUM),
            Err(ChainError::OptimizerMismatch {
                got: "none",
                expected: "momentum"
            })
        ));
        let mom = ModelState::genesis(vec![0.0], &MOMENTUM).unwrap();
        assert!(matches!(
            apply(&mom, &[1.0], &ADAM),
            Err(ChainError::OptimizerMismatch {
                got: "momentum",
                expected: "adam"
            })
        ));
        // A buffer that overflows is an invalid block, not a silent infinity.
        let opt = ServerOptimizer::Momentum {
            lr: 1e-30,
            beta: 0.9,
        };
        let s = ModelState::genesis(vec![0.0], &opt).unwrap();
        let s = apply(&s, &[f32::MAX], &opt).unwrap();
        assert!(matches!(
            apply(&s, &[f32::MAX], &opt),
            Err(ChainError::NonFiniteState { .. })
        ));
    }

    #[test]
    fn serde_forms() {
        let sgd: ServerOptimizer = serde_json::from_str(r#"{"kind":"sgd","lr":1.0}"#).unwrap();
        assert_eq!(sgd, ServerOptimizer::Sgd { lr: 1.0 });
        let adam: ServerOptimizer = serde_json::from_str(
            r#"{"kind":"adam","lr":0.1,"beta1":0.9,"beta2":0.999,"eps":1e-8}"#,
        )
        .unwrap();
        assert_eq!(adam, ADAM);
        let mom: ServerOptimizer =
            serde_json::from_str(r#"{"kind":"momentum","lr":0.5,"beta":0.5}"#).unwrap();
        assert_eq!(mom, MOMENTUM);
        assert!(
            serde_json::from_str::<ServerOptimizer>(r#"{"kind":"momentum","lr":0.5}"#).is_err()
        );
        assert!(serde_json::from_str::<ServerOptimizer>(r#"{"kind":"sgd","lr":1,"x":2}"#).is_err());
    }
}
