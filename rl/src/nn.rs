//! A dense multilayer perceptron over `f32`, forward and backward, written out by hand.
//!
//! Where it sits: [`crate::policy`] keeps the actor and the critic as two [`Mlp`]s whose
//! parameters are sub-slices of one flat vector; [`crate::ppo`] runs them forward on a
//! minibatch, then backward to get the parameter gradients.
//!
//! A network with sizes `[n0, n1, ..., nL]` has `L` linear layers. Layer `l` maps a batch
//! `X: [batch][n_l]` to `Z = X W^T + b` with `W: [n_{l+1}][n_l]` (row-major, out x in, the
//! PyTorch layout) and `b: [n_{l+1}]`. Every layer but the last is followed by the
//! activation; the last is linear (its output is logits, a mean, or a value). The
//! parameters of a network are, in order, `W_0, b_0, W_1, b_1, ...`.
//!
//! Backward is the chain rule, layer by layer from the top: given `dZ` (the loss gradient
//! with respect to a layer's output), `dW += dZ^T X`, `db += sum_rows dZ`, and
//! `dX = dZ W`, which times the activation's derivative (taken from the stored output:
//! `1 - h^2` for tanh, `h > 0` for ReLU) is the `dZ` of the layer below. All three products
//! are one matrix product each ([`crate::gemm`]).
//!
//! `tanh` is a rational approximation ([`tanh_fast`]), not libm's: at these sizes the
//! element-wise activation, not the matrix products, dominates a libm-based MLP
//! (DESIGN.md §8: 1.79 ms with libm `tanh` against 0.67 ms with a rational one).

use serde::{Deserialize, Serialize};

use crate::conv::{ConvConfig, ConvGeom, SpatialSoftmax};
use crate::error::RlError;
use crate::gemm::{gemm_ab, gemm_abt_bias, gemm_atb};

/// The hidden-layer non-linearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// Hyperbolic tangent (the PPO default).
    #[default]
    Tanh,
    /// Rectified linear unit.
    Relu,
}

/// `tanh` as Eigen's single-precision rational approximation (degree 13 / 6).
///
/// Pure arithmetic with no branches or calls, so the activation loop auto-vectorises.
/// The clamp at ±7.905… is where the float result rounds to ±1. Measured max absolute
/// error against `f32::tanh` is asserted below 1e-6 in the tests.
#[inline]
#[allow(clippy::excessive_precision)] // Eigen's published coefficients, kept verbatim
pub fn tanh_fast(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311_107_635_498;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = -2.760_768_477_423_55e-16_f32;
    p = p * x2 + 2.000_187_904_824_77e-13;
    p = p * x2 + -8.604_671_522_137_35e-11;
    p = p * x2 + 5.122_297_090_371_14e-8;
    p = p * x2 + 1.485_722_357_179_79e-5;
    p = p * x2 + 6.372_619_288_754_36e-4;
    p = p * x2 + 4.893_524_558_917_86e-3;
    p *= x;
    let mut q = 1.198_258_394_667_02e-6_f32;
    q = q * x2 + 1.185_347_056_866_54e-4;
    q = q * x2 + 2.268_434_632_439_00e-3;
    q = q * x2 + 4.893_525_185_543_85e-3;
    p / q
}

impl Activation {
    /// Applies the activation in place.
    fn forward(self, z: &mut [f32]) {
        match self {
            Self::Tanh => crate::simd::tanh_in_place(z),
            Self::Relu => z.iter_mut().for_each(|v| *v = v.max(0.0)),
        }
    }

    /// Multiplies `grad` by the activation's derivative, given the activation's output `h`.
    fn backward(self, h: &[f32], grad: &mut [f32]) {
        match self {
            Self::Tanh => grad.iter_mut().zip(h).for_each(|(g, &h)| *g *= 1.0 - h * h),
            Self::Relu => grad
                .iter_mut()
                .zip(h)
                .for_each(|(g, &h)| *g = if h > 0.0 { *g } else { 0.0 }),
        }
    }
}

/// The shape of one network and where each layer's parameters sit in its parameter slice.
///
/// An optional stack of convolutions ([`crate::conv`]) comes first; each is, for the
/// parameter layout and the products, a dense layer applied at every output position of
/// its image (`rows = batch * positions`), so both kinds share one forward and backward.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mlp {
    /// Values per sample: the input, then each layer's output.
    sizes: Vec<usize>,
    activation: Activation,
    /// Offset of `W_l` in the parameter slice, one entry per layer.
    offsets: Vec<usize>,
    /// Per layer: `(in, out)` of its weight seen as a dense `out x in` matrix.
    dims: Vec<(usize, usize)>,
    /// The convolution geometry of the first `convs.len()` layers.
    convs: Vec<ConvGeom>,
    /// Feature points of the last convolution's maps (which then have no activation).
    spatial: Option<SpatialSoftmax>,
    param_count: usize,
}

/// Activations kept from the forward pass for the backward pass, plus scratch space.
///
/// Reused across calls so the training loop does not allocate per minibatch.
#[derive(Debug, Clone, Default)]
pub struct MlpWorkspace {
    batch: usize,
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (after activation).
    acts: Vec<Vec<f32>>,
    /// The unfolded input of each convolution layer.
    cols: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_below: Vec<f32>,
    dcols: Vec<f32>,
    /// With feature points: the last convolution's output and its softmax.
    maps: Vec<f32>,
    probs: Vec<f32>,
}

impl MlpWorkspace {
    /// An empty workspace; buffers grow to fit the first batch.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Mlp {
    /// A network with layer sizes `[input, hidden..., output]`.
    pub fn new(sizes: &[usize], activation: Activation) -> Result<Self, RlError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(RlError::Config {
                field: "model.hidden".into(),
                problem: format!("layer sizes {sizes:?}: need at least input and output, all > 0"),
            });
        }
        let dims = sizes.windows(2).map(|p| (p[0], p[1])).collect();
        Ok(Self::from_parts(
            sizes.to_vec(),
            dims,
            Vec::new(),
            None,
            activation,
        ))
    }

    /// A network that convolves its image input with `conv`, flattens the last image
    /// (HWC) and feeds it to dense layers of widths `dense` (`[hidden..., output]`).
    pub fn with_conv(
        conv: &ConvConfig,
        dense: &[usize],
        activation: Activation,
    ) -> Result<Self, RlError> {
        let convs = conv.geometry()?;
        if dense.is_empty() || dense.contains(&0) {
            return Err(RlError::Config {
                field: "model.hidden".into(),
                problem: format!("dense widths {dense:?}: need at least the output, all > 0"),
            });
        }
        let mut sizes = vec![conv.input.len()];
        let mut dims = Vec::new();
        for g in &convs {
            sizes.push(g.output.len());
            dims.push((g.fan_in(), g.output.channels));
        }
        let spatial = match convs.last() {
            Some(g) if conv.spatial_softmax => {
                let s = SpatialSoftmax { input: g.output };
                if let Some(last) = sizes.last_mut() {
                    *last = s.output_len();
                }
                Some(s)
            }
            _ => None,
        };
        for &d in dense {
            let below = sizes[sizes.len() - 1];
            dims.push((below, d));
            sizes.push(d);
        }
        Ok(Self::from_parts(sizes, dims, convs, spatial, activation))
    }

    fn from_parts(
        sizes: Vec<usize>,
        dims: Vec<(usize, usize)>,
        convs: Vec<ConvGeom>,
        spatial: Option<SpatialSoftmax>,
        activation: Activation,
    ) -> Self {
        let mut offsets = Vec::with_capacity(dims.len());
        let mut at = 0;
        for &(n_in, n_out) in &dims {
            offsets.push(at);
            at += n_out * n_in + n_out;
        }
        Self {
            sizes,
            activation,
            offsets,
            dims,
            convs,
            spatial,
            param_count: at,
        }
    }

    /// Values per sample `[input, after layer 0, ..., output]`.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// The hidden activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Number of parameters (all weights and biases).
    pub fn param_count(&self) -> usize {
        self.param_count
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Number of layers (convolutions and dense).
    pub fn layers(&self) -> usize {
        self.offsets.len()
    }

    /// `(in, out, weight offset, bias offset)` of layer `l` within the network's slice,
    /// with a convolution's weight seen as a dense `out x in` matrix (`in = k * k * C`).
    pub fn layer(&self, l: usize) -> (usize, usize, usize, usize) {
        let (n_in, n_out) = self.dims[l];
        let w = self.offsets[l];
        (n_in, n_out, w, w + n_in * n_out)
    }

    /// Runs a batch forward and returns the output `[batch][out]`, kept in `ws`.
    ///
    /// `x` is `[batch][in]`, row-major; `batch = x.len() / in`.
    pub fn forward<'w>(&self, params: &[f32], x: &[f32], ws: &'w mut MlpWorkspace) -> &'w [f32] {
        assert_eq!(
            params.len(),
            self.param_count,
            "mlp: parameter slice length"
        );
        let batch = x.len() / self.input_dim();
        assert_eq!(
            batch * self.input_dim(),
            x.len(),
            "mlp: input is not whole rows"
        );
        ws.batch = batch;
        ws.acts.resize_with(self.sizes.len(), Vec::new);
        ws.cols.resize_with(self.convs.len(), Vec::new);
        ws.acts[0].clear();
        ws.acts[0].extend_from_slice(x);
        for l in 0..self.layers() {
            let (n_in, n_out, w, b) = self.layer(l);
            let (below, above) = ws.acts.split_at_mut(l + 1);
            let (input, out) = (&below[l], &mut above[0]);
            let (rows, a) = match self.convs.get(l) {
                Some(g) => {
                    g.im2col(input, &mut ws.cols[l]);
                    (batch * g.positions(), &ws.cols[l])
                }
                None => (batch, input),
            };
            let bias = &params[b..b + n_out];
            match self.spatial {
                Some(s) if l + 1 == self.convs.len() => {
                    ws.maps.resize(rows * n_out, 0.0);
                    gemm_abt_bias(rows, n_in, n_out, a, &params[w..b], bias, &mut ws.maps);
                    s.forward(&ws.maps, &mut ws.probs, out);
                }
                _ => {
                    out.resize(rows * n_out, 0.0);
                    gemm_abt_bias(rows, n_in, n_out, a, &params[w..b], bias, out);
                    if l + 1 < self.layers() {
                        self.activation.forward(out);
                    }
                }
            }
        }
        &ws.acts[self.layers()]
    }

    /// Back-propagates `dout = dLoss/dOutput` (`[batch][out]`) through the batch of the last
    /// [`Mlp::forward`] and ADDS the parameter gradients into `grads` (same layout as
    /// `params`), so the caller zeroes `grads` once per minibatch.
    pub fn backward(&self, params: &[f32], ws: &mut MlpWorkspace, dout: &[f32], grads: &mut [f32]) {
        assert_eq!(grads.len(), self.param_count, "mlp: gradient slice length");
        let batch = ws.batch;
        assert_eq!(
            dout.len(),
            batch * self.output_dim(),
            "mlp: output gradient shape"
        );
        ws.delta.clear();
        ws.delta.extend_from_slice(dout);
        for l in (0..self.layers()).rev() {
            let (n_in, n_out, w, b) = self.layer(l);
            let conv = self.convs.get(l);
            let (rows, a) = match conv {
                Some(g) => (batch * g.positions(), &ws.cols[l]),
                None => (batch, &ws.acts[l]),
            };
            gemm_atb(n_out, rows, n_in, &ws.delta, a, 1.0, &mut grads[w..b]);
            let gb = &mut grads[b..b + n_out];
            for row in ws.delta.chunks_exact(n_out) {
                gb.iter_mut().zip(row).for_each(|(g, d)| *g += d);
            }
            if l > 0 {
                let weight = &params[w..b];
                match conv {
                    Some(g) => {
                        ws.dcols.resize(rows * n_in, 0.0);
                        gemm_ab(rows, n_out, n_in, &ws.delta, weight, 0.0, &mut ws.dcols);
                        g.col2im(&ws.dcols, &mut ws.delta_below);
                    }
                    None => {
                        ws.delta_below.resize(rows * n_in, 0.0);
                        gemm_ab(
                            rows,
                            n_out,
                            n_in,
                            &ws.delta,
                            weight,
                            0.0,
                            &mut ws.delta_below,
                        );
                    }
                }
                match self.spatial {
                    Some(s) if l == self.convs.len() => {
                        s.backward(&ws.probs, &ws.acts[l], &ws.delta_below, &mut ws.delta);
                    }
                    _ => {
                        self.activation.backward(&ws.acts[l], &mut ws.delta_below);
                        std::mem::swap(&mut ws.delta, &mut ws.delta_below);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_fast_is_within_1e6_of_libm_everywhere() {
        let mut worst = 0.0_f32;
        let mut x = -12.0_f32;
        while x <= 12.0 {
            worst = worst.max((tanh_fast(x) - x.tanh()).abs());
            x += 1.0e-4;
        }
        assert!(worst < 1.0e-6, "max |tanh_fast - tanh| = {worst}");
        assert_eq!(tanh_fast(0.0), 0.0);
        assert!(tanh_fast(100.0) <= 1.0 && tanh_fast(-100.0) >= -1.0);
        assert_eq!(tanh_fast(-0.3), -tanh_fast(0.3));
    }

    fn params_for(mlp: &Mlp, seed: u32) -> Vec<f32> {
        (0..mlp.param_count())
            .map(|i| (((i as u32).wrapping_mul(2_654_435_761) ^ seed) % 2000) as f32 / 2000.0 - 0.5)
            .collect()
    }

    /// Loss = sum(output * r) for a fixed r, so dLoss/dOutput = r.
    fn check_gradients(activation: Activation) {
        check_net_gradients(&Mlp::new(&[3, 5, 4, 2], activation).unwrap(), 4);
    }

    fn check_net_gradients(mlp: &Mlp, batch: usize) {
        let mut params = params_for(mlp, 7);
        let (n_in, n_out) = (mlp.input_dim(), mlp.output_dim());
        let x: Vec<f32> = (0..batch * n_in).map(|i| (i as f32 * 0.71).sin()).collect();
        let r: Vec<f32> = (0..batch * n_out).map(|i| (i as f32 * 1.3).cos()).collect();
        let mut ws = MlpWorkspace::new();
        let loss = |p: &[f32], ws: &mut MlpWorkspace| -> f64 {
            let y = mlp.forward(p, &x, ws);
            y.iter()
                .zip(&r)
                .map(|(&a, &b)| f64::from(a) * f64::from(b))
                .sum()
        };
        loss(&params, &mut ws);
        let mut grads = vec![0.0; mlp.param_count()];
        mlp.backward(&params, &mut ws, &r, &mut grads);
        let eps = 1e-3_f32;
        for i in 0..params.len() {
            let orig = params[i];
            params[i] = orig + eps;
            let up = loss(&params, &mut ws);
            params[i] = orig - eps;
            let down = loss(&params, &mut ws);
            params[i] = orig;
            let numeric = (up - down) / (2.0 * f64::from(eps));
            let err = (numeric - f64::from(grads[i])).abs();
            assert!(
                err < 2e-3 * (1.0 + numeric.abs()),
                "param {i}: numeric {numeric}, analytic {}",
                grads[i]
            );
        }
    }

    fn small_conv() -> ConvConfig {
        ConvConfig {
            input: crate::conv::ImageShape {
                height: 7,
                width: 6,
                channels: 2,
            },
            layers: vec![
                crate::conv::ConvSpec {
                    channels: 3,
                    kernel: 3,
                    stride: 2,
                },
                crate::conv::ConvSpec {
                    channels: 2,
                    kernel: 2,
                    stride: 1,
                },
            ],
            spatial_softmax: false,
        }
    }

    #[test]
    fn conv_net_gradients_match_finite_differences() {
        for activation in [Activation::Tanh, Activation::Relu] {
            let net = Mlp::with_conv(&small_conv(), &[4, 3], activation).unwrap();
            // 7x6x2 -> 3x2x3 -> 2x1x2 -> 4 -> 3
            assert_eq!(net.sizes(), &[84, 18, 4, 4, 3]);
            assert_eq!(
                net.param_count(),
                (18 * 3 + 3) + (12 * 2 + 2) + (4 * 4 + 4) + (4 * 3 + 3)
            );
            check_net_gradients(&net, 3);
        }
    }

    #[test]
    fn feature_point_gradients_match_finite_differences() {
        let cfg = ConvConfig {
            spatial_softmax: true,
            ..small_conv()
        };
        for activation in [Activation::Tanh, Activation::Relu] {
            let net = Mlp::with_conv(&cfg, &[4, 3], activation).unwrap();
            // 7x6x2 -> 3x2x3 -> 2x1x2 maps -> 4 feature values -> 4 -> 3
            assert_eq!(net.sizes(), &[84, 18, 4, 4, 3]);
            check_net_gradients(&net, 3);
        }
    }

    /// A map with one hot pixel puts its feature point at that pixel's centre.
    #[test]
    fn feature_points_are_expected_positions() {
        let s = SpatialSoftmax {
            input: crate::conv::ImageShape {
                height: 4,
                width: 5,
                channels: 2,
            },
        };
        let mut z = vec![0.0_f32; 40];
        z[(2 * 5 + 3) * 2] = 40.0; // channel 0 peaks at row 2, column 3
        let (mut p, mut out) = (Vec::new(), Vec::new());
        s.forward(&z, &mut p, &mut out);
        assert!((out[0] - (7.0 / 5.0 - 1.0)).abs() < 1e-6, "x {}", out[0]);
        assert!((out[1] - (5.0 / 4.0 - 1.0)).abs() < 1e-6, "y {}", out[1]);
        // Channel 1 is flat: its point is the image centre.
        assert!(out[2].abs() < 1e-6 && out[3].abs() < 1e-6, "{out:?}");
    }

    /// Each output of a convolution equals the defining sum, written without unfolding.
    #[test]
    fn conv_forward_matches_a_direct_convolution() {
        let cfg = ConvConfig {
            layers: vec![small_conv().layers[0]],
            ..small_conv()
        };
        let net = Mlp::with_conv(&cfg, &[1], Activation::Tanh).unwrap();
        let p = params_for(&net, 5);
        let x: Vec<f32> = (0..84).map(|i| (i as f32 * 0.29).cos()).collect();
        let mut ws = MlpWorkspace::new();
        net.forward(&p, &x, &mut ws);
        let hidden = &ws.acts[1];
        let (k, s, c, w) = (3, 2, 2, 6);
        for oy in 0..3 {
            for ox in 0..2 {
                for o in 0..3 {
                    let mut z = p[3 * 18 + o];
                    for ky in 0..k {
                        for kx in 0..k {
                            for ch in 0..c {
                                let wv = p[((o * k + ky) * k + kx) * c + ch];
                                z += wv * x[((oy * s + ky) * w + ox * s + kx) * c + ch];
                            }
                        }
                    }
                    let got = hidden[(oy * 2 + ox) * 3 + o];
                    assert!(
                        (got - tanh_fast(z)).abs() < 1e-5,
                        "({oy},{ox},{o}): {got} vs {z}"
                    );
                }
            }
        }
    }

    #[test]
    fn tanh_mlp_gradients_match_finite_differences() {
        check_gradients(Activation::Tanh);
    }

    #[test]
    fn relu_mlp_gradients_match_finite_differences() {
        check_gradients(Activation::Relu);
    }

    #[test]
    fn forward_matches_a_naive_evaluation() {
        let mlp = Mlp::new(&[2, 3, 1], Activation::Tanh).unwrap();
        let p = params_for(&mlp, 3);
        let x = [0.3_f32, -0.8];
        let mut ws = MlpWorkspace::new();
        let y = mlp.forward(&p, &x, &mut ws)[0];
        // W0 = p[0..6] (3x2), b0 = p[6..9], W1 = p[9..12] (1x3), b1 = p[12]
        let h: Vec<f32> = (0..3)
            .map(|j| (p[2 * j] * x[0] + p[2 * j + 1] * x[1] + p[6 + j]).tanh())
            .collect();
        let want = p[9] * h[0] + p[10] * h[1] + p[11] * h[2] + p[12];
        assert!((y - want).abs() < 1e-5, "{y} vs {want}");
        assert_eq!(mlp.param_count(), 13);
    }
}
