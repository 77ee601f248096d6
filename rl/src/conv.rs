//! Convolution layers for image observations, as matrix products over unfolded patches.
//!
//! Where it sits: [`crate::nn::Mlp`] runs an optional stack of these before its dense
//! layers, so a policy that sees pixels ([`crate::arm`] with `pixels` set) trains through
//! the same `gemm` kernels, forward and backward, as the state policy.
//!
//! Layout (normative: the chain carries these weights). Images are row-major with the
//! channel innermost (HWC): value `(y, x, c)` of an `H x W x C` image sits at
//! `(y * W + x) * C + c`. A layer with `K` output channels, kernel `k` and stride `s` has
//! no padding: its output is `H' x W' x K` with `H' = (H - k) / s + 1` (integer division),
//! likewise `W'`, again HWC. Its weight is `[K][k][k][C]` (`W[o][ky][kx][c]` at
//! `((o * k + ky) * k + kx) * C + c`), then its bias `[K]`, so one output value is
//! `b[o] + sum_{ky, kx, c} W[o][ky][kx][c] * X[y*s + ky][x*s + kx][c]`. Seen as a dense
//! layer, the weight is an `out x in` matrix with `out = K` and `in = k * k * C`, which is
//! how the policy initialises it (`DESIGN.md` §3.9).
//!
//! With `spatial_softmax` the last layer's maps become feature points ([`SpatialSoftmax`]).
//!
//! Forward unfolds each output position's receptive field into one row (`im2col`), so the
//! layer is `rows x in` times `in x K`; backward folds the row gradients back (`col2im`).

use serde::{Deserialize, Serialize};

use crate::error::RlError;

/// Largest image side and channel count a genesis may name; keeps every size product far
/// from overflow and every buffer within a laptop's memory.
pub const MAX_IMAGE_SIDE: usize = 256;
/// Largest channel count of an input or a layer.
pub const MAX_CHANNELS: usize = 256;
/// Largest kernel side.
pub const MAX_KERNEL: usize = 16;
/// Largest output of one layer, values per sample: a training minibatch keeps every
/// layer's output and unfolded input, so this bounds a round's memory.
pub const MAX_LAYER_VALUES: usize = 1 << 17;

/// The shape of an image observation, HWC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageShape {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// Values per pixel.
    pub channels: usize,
}

impl ImageShape {
    /// Values in one image.
    pub fn len(&self) -> usize {
        self.height * self.width * self.channels
    }

    /// True for an image without values (never valid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One convolution layer of the model config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvSpec {
    /// Output channels `K`.
    pub channels: usize,
    /// Kernel side `k` (square kernels).
    pub kernel: usize,
    /// Stride `s`, the same along both axes.
    pub stride: usize,
}

/// The image input and its convolution layers, applied before the dense layers.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvConfig {
    /// The observation as an image; its `len()` must equal the observation length.
    pub input: ImageShape,
    /// At least one layer, applied in order.
    pub layers: Vec<ConvSpec>,
    /// Reduce the last layer's maps to feature points ([`SpatialSoftmax`]) instead of
    /// flattening them: 2 values per channel, each map's expected position.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub spatial_softmax: bool,
}

/// The spatial soft-argmax of deep visuomotor policies (Levine, Finn et al. 2016): each
/// channel of an `H x W x K` map becomes the expected pixel position under the softmax of
/// its values, so a reaching policy gets coordinates (of the hand, of the target) rather
/// than a coarse map it must decode.
///
/// For channel `c` with values `z[i][j][c]` (no activation before it), `p = softmax over
/// all (i, j)`, and the outputs are `x_c = sum p * ((2j + 1) / W - 1)` and `y_c = sum p *
/// ((2i + 1) / H - 1)`, both in `(-1, 1)`, in the order `[x_0, y_0, x_1, y_1, ...]`. It has
/// no parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpatialSoftmax {
    /// The maps it reads.
    pub input: ImageShape,
}

impl SpatialSoftmax {
    /// Outputs per sample, `2 * channels`.
    pub fn output_len(&self) -> usize {
        2 * self.input.channels
    }

    fn coords(&self) -> (Vec<f32>, Vec<f32>) {
        let (h, w) = (self.input.height as f32, self.input.width as f32);
        let u = (0..self.input.width)
            .map(|j| (2 * j + 1) as f32 / w - 1.0)
            .collect();
        let v = (0..self.input.height)
            .map(|i| (2 * i + 1) as f32 / h - 1.0)
            .collect();
        (u, v)
    }

    /// `z` (`[batch][H][W][K]`) to the feature points (`[batch][2K]`); keeps the softmax
    /// probabilities in `p` (the shape of `z`) for [`SpatialSoftmax::backward`].
    ///
    /// Positions outside, channels inside, so every pass reads the maps contiguously.
    pub fn forward(&self, z: &[f32], p: &mut Vec<f32>, out: &mut Vec<f32>) {
        let (k, n) = (self.input.channels, self.input.len());
        let (u, v) = self.coords();
        p.clear();
        p.extend_from_slice(z);
        out.clear();
        out.resize(z.len() / n * 2 * k, 0.0);
        let (mut max, mut sum) = (vec![0.0_f32; k], vec![0.0_f32; k]);
        let (mut ex, mut ey) = (vec![0.0_f32; k], vec![0.0_f32; k]);
        for (maps, feats) in p.chunks_exact_mut(n).zip(out.chunks_exact_mut(2 * k)) {
            max.fill(f32::NEG_INFINITY);
            for px in maps.chunks_exact(k) {
                max.iter_mut().zip(px).for_each(|(m, &x)| *m = m.max(x));
            }
            sum.fill(0.0);
            ex.fill(0.0);
            ey.fill(0.0);
            for (at, px) in maps.chunks_exact_mut(k).enumerate() {
                let (uj, vi) = (u[at % u.len()], v[at / u.len()]);
                for c in 0..k {
                    let e = (px[c] - max[c]).exp();
                    px[c] = e;
                    sum[c] += e;
                    ex[c] += e * uj;
                    ey[c] += e * vi;
                }
            }
            let inv = &mut sum;
            inv.iter_mut().for_each(|s| *s = 1.0 / *s);
            for px in maps.chunks_exact_mut(k) {
                px.iter_mut().zip(inv.iter()).for_each(|(x, i)| *x *= i);
            }
            for c in 0..k {
                feats[2 * c] = ex[c] * inv[c];
                feats[2 * c + 1] = ey[c] * inv[c];
            }
        }
    }

    /// The gradient with respect to `z` (written to `dz`, the shape of `z`) from that of
    /// the outputs: `dz = p * ((u - x_c) * dx_c + (v - y_c) * dy_c)`.
    pub fn backward(&self, p: &[f32], feats: &[f32], dfeats: &[f32], dz: &mut Vec<f32>) {
        let (k, n) = (self.input.channels, self.input.len());
        let (u, v) = self.coords();
        dz.clear();
        dz.resize(p.len(), 0.0);
        let per = 2 * k;
        for ((maps, g), (f, df)) in p
            .chunks_exact(n)
            .zip(dz.chunks_exact_mut(n))
            .zip(feats.chunks_exact(per).zip(dfeats.chunks_exact(per)))
        {
            for (at, (pv, gv)) in maps.chunks_exact(k).zip(g.chunks_exact_mut(k)).enumerate() {
                let (uj, vi) = (u[at % u.len()], v[at / u.len()]);
                for c in 0..k {
                    let (x, y, gx, gy) = (f[2 * c], f[2 * c + 1], df[2 * c], df[2 * c + 1]);
                    gv[c] = pv[c] * ((uj - x) * gx + (vi - y) * gy);
                }
            }
        }
    }
}

/// One convolution with its input and output geometry resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    /// The layer's input image.
    pub input: ImageShape,
    /// Kernel side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// The output image (channels = the layer's `K`).
    pub output: ImageShape,
}

fn conv_err(problem: String) -> RlError {
    RlError::Config {
        field: "model.conv".into(),
        problem,
    }
}

impl ConvConfig {
    /// Each layer's geometry in order, or the first reason the stack is not valid: an
    /// input or layer size of 0 or above the limits, or a kernel larger than its input.
    pub fn geometry(&self) -> Result<Vec<ConvGeom>, RlError> {
        let i = self.input;
        let in_range = |v: usize, max: usize| (1..=max).contains(&v);
        if !(in_range(i.height, MAX_IMAGE_SIDE)
            && in_range(i.width, MAX_IMAGE_SIDE)
            && in_range(i.channels, MAX_CHANNELS))
        {
            return Err(conv_err(format!(
                "input {}x{}x{}: sides must be in 1..={MAX_IMAGE_SIDE}, channels in 1..={MAX_CHANNELS}",
                i.height, i.width, i.channels
            )));
        }
        if self.layers.is_empty() {
            return Err(conv_err("layers is empty: name at least one layer".into()));
        }
        let mut input = i;
        let mut out = Vec::with_capacity(self.layers.len());
        for (n, l) in self.layers.iter().enumerate() {
            if !(in_range(l.channels, MAX_CHANNELS)
                && in_range(l.kernel, MAX_KERNEL)
                && in_range(l.stride, MAX_KERNEL))
            {
                return Err(conv_err(format!(
                    "layer {n} {l:?}: channels must be in 1..={MAX_CHANNELS}, kernel and stride in 1..={MAX_KERNEL}"
                )));
            }
            if l.kernel > input.height || l.kernel > input.width {
                return Err(conv_err(format!(
                    "layer {n}: kernel {} is larger than its {}x{} input",
                    l.kernel, input.height, input.width
                )));
            }
            let output = ImageShape {
                height: (input.height - l.kernel) / l.stride + 1,
                width: (input.width - l.kernel) / l.stride + 1,
                channels: l.channels,
            };
            if output.len() > MAX_LAYER_VALUES {
                return Err(conv_err(format!(
                    "layer {n}: output {}x{}x{} exceeds {MAX_LAYER_VALUES} values",
                    output.height, output.width, output.channels
                )));
            }
            out.push(ConvGeom {
                input,
                kernel: l.kernel,
                stride: l.stride,
                output,
            });
            input = output;
        }
        Ok(out)
    }
}

impl ConvGeom {
    /// Output positions per image: the rows one image contributes to the product.
    pub fn positions(&self) -> usize {
        self.output.height * self.output.width
    }

    /// Values in one unfolded row: the weight's `in`.
    pub fn fan_in(&self) -> usize {
        self.kernel * self.kernel * self.input.channels
    }

    /// Calls `f(row, col, px)` for every run of `k * C` contiguous values of one image's
    /// unfolding: values `col..col + k*C` of unfolded row `row` are image values `px..px +
    /// k*C` (kernel row `ky` of output position `row`). [`ConvGeom::im2col`] copies along
    /// these runs and [`ConvGeom::col2im`] adds back along them.
    fn runs(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (c, w, k, s) = (
            self.input.channels,
            self.input.width,
            self.kernel,
            self.stride,
        );
        for oy in 0..self.output.height {
            for ox in 0..self.output.width {
                for ky in 0..k {
                    f(
                        oy * self.output.width + ox,
                        ky * k * c,
                        ((oy * s + ky) * w + ox * s) * c,
                    );
                }
            }
        }
    }

    /// Unfolds a batch of images (`[batch][H][W][C]`) into `cols`
    /// (`[batch * positions][fan_in]`, in the weight's `[ky][kx][c]` order).
    pub fn im2col(&self, x: &[f32], cols: &mut Vec<f32>) {
        let (run, fan_in) = (self.kernel * self.input.channels, self.fan_in());
        let block = self.positions() * fan_in;
        let batch = x.len() / self.input.len();
        cols.clear();
        cols.resize(batch * block, 0.0);
        for (image, unfolded) in x
            .chunks_exact(self.input.len())
            .zip(cols.chunks_exact_mut(block))
        {
            self.runs(|row, col, px| {
                let at = row * fan_in + col;
                // An inline loop: the runs are short (k * C values) and a memcpy call per
                // run cost more than the copy.
                unfolded[at..at + run]
                    .iter_mut()
                    .zip(&image[px..px + run])
                    .for_each(|(d, v)| *d = *v);
            });
        }
    }

    /// The adjoint of [`ConvGeom::im2col`]: adds each row of `dcols` back onto the pixels
    /// it was read from, into `dx` (`[batch][H][W][C]`, overwritten).
    pub fn col2im(&self, dcols: &[f32], dx: &mut Vec<f32>) {
        let (run, fan_in) = (self.kernel * self.input.channels, self.fan_in());
        let block = self.positions() * fan_in;
        let batch = dcols.len() / block;
        dx.clear();
        dx.resize(batch * self.input.len(), 0.0);
        for (image, unfolded) in dx
            .chunks_exact_mut(self.input.len())
            .zip(dcols.chunks_exact(block))
        {
            self.runs(|row, col, px| {
                let at = row * fan_in + col;
                image[px..px + run]
                    .iter_mut()
                    .zip(&unfolded[at..at + run])
                    .for_each(|(d, g)| *d += g);
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geom(h: usize, w: usize, c: usize, k: usize, s: usize, out_c: usize) -> ConvGeom {
        ConvConfig {
            input: ImageShape {
                height: h,
                width: w,
                channels: c,
            },
            layers: vec![ConvSpec {
                channels: out_c,
                kernel: k,
                stride: s,
            }],
            spatial_softmax: false,
        }
        .geometry()
        .unwrap()[0]
    }

    #[test]
    fn output_sizes_follow_valid_padding() {
        let g = geom(64, 64, 2, 8, 4, 16);
        assert_eq!((g.output.height, g.output.width), (15, 15));
        assert_eq!(g.fan_in(), 128);
        let g = geom(7, 9, 1, 3, 2, 4);
        assert_eq!((g.output.height, g.output.width), (3, 4));
    }

    #[test]
    fn bad_stacks_are_refused_by_field() {
        let mut cfg = ConvConfig {
            input: ImageShape {
                height: 8,
                width: 8,
                channels: 1,
            },
            layers: vec![ConvSpec {
                channels: 4,
                kernel: 9,
                stride: 1,
            }],
            spatial_softmax: false,
        };
        assert!(
            matches!(cfg.geometry(), Err(RlError::Config { field, .. }) if field == "model.conv")
        );
        cfg.layers[0].kernel = 3;
        cfg.layers[0].stride = 0;
        assert!(cfg.geometry().is_err());
        cfg.layers.clear();
        assert!(cfg.geometry().is_err());
        cfg.layers.push(ConvSpec {
            channels: 4,
            kernel: 3,
            stride: 1,
        });
        cfg.input.channels = 0;
        assert!(cfg.geometry().is_err());
        cfg.input.channels = 1;
        cfg.geometry().unwrap();
        // 256 x 256 in, 3x3 stride 1, 4 channels: 254 * 254 * 4 values, too many.
        cfg.input = ImageShape {
            height: 256,
            width: 256,
            channels: 1,
        };
        cfg.layers[0].channels = 4;
        assert!(cfg.geometry().is_err());
    }

    /// `<im2col(x), r> == <x, col2im(r)>` for arbitrary x and r: col2im is im2col's adjoint,
    /// which is what makes the input gradient right.
    #[test]
    fn col2im_is_the_adjoint_of_im2col() {
        let g = geom(7, 6, 3, 3, 2, 5);
        let batch = 2;
        let x: Vec<f32> = (0..batch * g.input.len())
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let mut cols = Vec::new();
        g.im2col(&x, &mut cols);
        assert_eq!(cols.len(), batch * g.positions() * g.fan_in());
        let r: Vec<f32> = (0..cols.len()).map(|i| (i as f32 * 0.11).cos()).collect();
        let mut dx = Vec::new();
        g.col2im(&r, &mut dx);
        let lhs: f64 = cols
            .iter()
            .zip(&r)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum();
        let rhs: f64 = x
            .iter()
            .zip(&dx)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum();
        assert!(
            (lhs - rhs).abs() < 1e-4 * (1.0 + lhs.abs()),
            "{lhs} vs {rhs}"
        );
    }

    #[test]
    fn unfolded_rows_hold_the_receptive_field() {
        let g = geom(5, 5, 2, 3, 2, 1);
        let x: Vec<f32> = (0..g.input.len()).map(|i| i as f32).collect();
        let mut cols = Vec::new();
        g.im2col(&x, &mut cols);
        // Output (1, 0), the third row (outputs are 2 wide), reads rows 2..5, columns 0..3;
        // its first value is pixel (2, 0), channel 0.
        let row = &cols[2 * g.fan_in()..3 * g.fan_in()];
        assert_eq!(row[0], ((2 * 5) * 2) as f32);
        // ky 1, kx 2, c 1: pixel (3, 2) channel 1.
        assert_eq!(row[(3 + 2) * 2 + 1], ((3 * 5 + 2) * 2 + 1) as f32);
    }
}
