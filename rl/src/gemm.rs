//! The matrix products of the MLP (see [`crate::nn`]): `X W^T (+ b)` (forward), `dY^T X`
//! (weight gradient) and `dY W` (input gradient), over dense row-major `f32` slices.
//!
//! Implementations behind one dispatch ([`kernel::selected`], overridable with
//! `SWARM_RL_KERNEL`):
//!
//! - [`fast`]: an own AVX-512 kernel without packing (`avx512`), written because
//!   `matrixmultiply` spent a third of its training time packing 64- and 128-wide
//!   operands and padding narrow ones (1 to 16 columns: logits, values, observations)
//!   to full tiles. Benches `gemm/*` in `benches/nn.rs` time it against the reference on
//!   every product shape of the MLPs: it is at least as fast on all of them. `model`
//!   computes the same bits portably, so a CPU without AVX-512 can replay its training;
//! - [`reference`]: `matrixmultiply::sgemm`, the oracle the tests compare `fast` with,
//!   and what runs on CPUs without AVX-512F.
//!
//! Every function checks that the slices have exactly the lengths the shapes imply, so
//! the raw-pointer code below can never read or write out of bounds; the checks cost
//! nothing next to the product. Results of the two paths differ in the last bits (the
//! own kernel uses FMA): training need not be bit-identical across CPUs, and no
//! consensus arithmetic (init, export, aggregation) calls these.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
mod avx512;
pub mod fast;
pub mod kernel;
mod model;
pub mod reference;

use crate::simd::dot;

/// Asserts a slice holds exactly a `rows x cols` matrix; a mismatch is a bug in the caller
/// (shapes are fixed by the model layout, never taken from input).
fn check(name: &str, len: usize, rows: usize, cols: usize) {
    assert!(
        len == rows * cols,
        "gemm: {name} has {len} values, shape {rows}x{cols} needs {}",
        rows * cols
    );
}

/// Where `A(i, p)` lives in the own kernel's products: `a[i * row + p * col]`.
#[derive(Debug, Clone, Copy)]
struct Strides {
    row: usize,
    col: usize,
}

/// What `C` starts from before the product is added.
#[derive(Debug, Clone, Copy)]
enum Start<'a> {
    /// `beta C` (0 ignores the old contents, 1 accumulates).
    Scale(f32),
    /// Every row is this `n`-vector (a layer's bias); the old contents are ignored.
    Bias(&'a [f32]),
}

/// Up to this many rows, [`gemm_abt`] uses dot products instead of a matrix kernel.
const SMALL_BATCH: usize = 4;

/// `C = A B^T + beta C` with `A: m x k`, `B: n x k`, `C: m x n`.
///
/// This is the forward pass of a linear layer: `Y = X W^T` with `W` stored `[out][in]`.
pub fn gemm_abt(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    abt_from(m, k, n, a, b, Start::Scale(beta), c);
}

/// `C = A B^T + 1 bias^T` with `A: m x k`, `B: n x k`, `bias: n`, `C: m x n` (whose old
/// contents are ignored).
///
/// This is a whole linear layer, `Y = X W^T + b`; the bias seeds the kernel's sums, which
/// saves filling `C` with it first and reading it back.
pub fn gemm_abt_bias(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    bias: &[f32],
    c: &mut [f32],
) {
    check("bias", bias.len(), 1, n);
    abt_from(m, k, n, a, b, Start::Bias(bias), c);
}

/// [`gemm_abt`] and [`gemm_abt_bias`].
fn abt_from(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], start: Start<'_>, c: &mut [f32]) {
    check("A", a.len(), m, k);
    check("B", b.len(), n, k);
    check("C", c.len(), m, n);
    if m == 0 || n == 0 {
        return;
    }
    if m <= SMALL_BATCH {
        // A few rows (acting in the rollout, batch-1 inference): packing or transposing B
        // costs more than the product, and both operands are already rows, so do dots.
        for (a_row, c_row) in a.chunks_exact(k).zip(c.chunks_exact_mut(n)) {
            for (j, (c_ij, b_row)) in c_row.iter_mut().zip(b.chunks_exact(k)).enumerate() {
                let d = dot(a_row, b_row);
                *c_ij = match start {
                    Start::Scale(0.0) => d,
                    Start::Scale(beta) => beta * *c_ij + d,
                    Start::Bias(bias) => bias[j] + d,
                };
            }
        }
        return;
    }
    fast::abt_from(m, k, n, a, b, start, c);
}

/// `C = A^T B + beta C` with `A: k x m`, `B: k x n`, `C: m x n`.
///
/// This is the weight gradient of a linear layer: `dW = dY^T X`, summed over the batch.
pub fn gemm_atb(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    fast::atb(m, k, n, a, b, beta, c);
}

/// `C = A B + beta C` with `A: m x k`, `B: k x n`, `C: m x n`.
///
/// This is the input gradient of a linear layer: `dX = dY W`.
pub fn gemm_ab(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    fast::ab(m, k, n, a, b, beta, c);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(
        m: usize,
        k: usize,
        n: usize,
        a: impl Fn(usize, usize) -> f32,
        b: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k).map(|p| a(i, p) * b(p, j)).sum();
            }
        }
        c
    }

    #[test]
    fn the_small_batch_path_matches_sgemm() {
        let (k, n) = (37, 11);
        for m in [1, 3, 16, 17, 40] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.13).sin()).collect();
            let b: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.29).cos()).collect();
            let mut c = vec![0.25; m * n];
            gemm_abt(m, k, n, &a, &b, 1.0, &mut c);
            let want = naive(m, k, n, |i, p| a[i * k + p], |p, j| b[j * k + p]);
            assert!(
                c.iter()
                    .zip(&want)
                    .all(|(x, y)| (x - 0.25 - y).abs() < 1e-4),
                "m = {m}"
            );
        }
    }

    #[test]
    fn all_three_products_match_the_naive_loop() {
        let (m, k, n) = (3, 5, 4);
        let x: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let w: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.11).cos()).collect();
        let mut c = vec![1.0; m * n];
        gemm_abt(m, k, n, &x, &w, 0.0, &mut c);
        let want = naive(m, k, n, |i, p| x[i * k + p], |p, j| w[j * k + p]);
        assert!(c.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-5));

        // A^T B: a is k x m (here x viewed as 3x5 is k=3, m=5), b is k x n.
        let b2: Vec<f32> = (0..m * n).map(|i| i as f32 - 2.0).collect();
        let mut c2 = vec![0.5; k * n];
        gemm_atb(k, m, n, &x, &b2, 1.0, &mut c2);
        let want2 = naive(k, m, n, |i, p| x[p * k + i], |p, j| b2[p * n + j]);
        assert!(
            c2.iter()
                .zip(&want2)
                .all(|(a, b)| (a - 0.5 - b).abs() < 1e-5)
        );

        let mut c3 = vec![0.0; m * k];
        let w2: Vec<f32> = (0..n * k).map(|i| i as f32 * 0.1).collect();
        let y: Vec<f32> = (0..m * n).map(|i| 1.0 - i as f32 * 0.2).collect();
        gemm_ab(m, n, k, &y, &w2, 0.0, &mut c3);
        let want3 = naive(m, n, k, |i, p| y[i * n + p], |p, j| w2[p * k + j]);
        assert!(c3.iter().zip(&want3).all(|(a, b)| (a - b).abs() < 1e-4));
    }

    /// Deterministic values in [-1, 1) (a multiplicative hash, no RNG dependency).
    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                let h = (i as u32 ^ seed.rotate_left(7)).wrapping_mul(2_654_435_761) ^ seed;
                (h >> 8) as f32 / (1 << 23) as f32 - 1.0
            })
            .collect()
    }

    #[derive(Debug, Clone, Copy)]
    enum Pattern {
        Abt,
        Atb,
        Ab,
    }

    type Product = fn(usize, usize, usize, &[f32], &[f32], f32, &mut [f32]);

    /// Runs `fast`, the dispatcher and `reference` on one shape and compares them
    /// element-wise to a tolerance relative to `sum_p |a_ip b_pj| + |beta c_ij|`, which
    /// bounds the rounding error of any summation order.
    fn compare(pattern: Pattern, m: usize, k: usize, n: usize, beta: f32, seed: u32) {
        let (a_len, b_len) = match pattern {
            Pattern::Abt => (m * k, n * k),
            Pattern::Atb => (k * m, k * n),
            Pattern::Ab => (m * k, k * n),
        };
        let (fast_fn, dispatch_fn, ref_fn): (Product, Product, Product) = match pattern {
            Pattern::Abt => (fast::abt, gemm_abt, reference::abt),
            Pattern::Atb => (fast::atb, gemm_atb, reference::atb),
            Pattern::Ab => (fast::ab, gemm_ab, reference::ab),
        };
        let a = values(a_len, seed);
        let b = values(b_len, seed.wrapping_add(1));
        let c0 = values(m * n, seed.wrapping_add(2));
        let mut want = c0.clone();
        ref_fn(m, k, n, &a, &b, beta, &mut want);
        let abs = |v: &[f32]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
        let mut scale = abs(&c0);
        ref_fn(m, k, n, &abs(&a), &abs(&b), beta.abs(), &mut scale);
        for (name, f) in [("fast", fast_fn), ("dispatch", dispatch_fn)] {
            let mut got = c0.clone();
            f(m, k, n, &a, &b, beta, &mut got);
            for (i, ((g, w), s)) in got.iter().zip(&want).zip(&scale).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-5 * s + 1e-30,
                    "{name} {pattern:?} m={m} k={k} n={n} beta={beta} at {i}: {g} vs {w}"
                );
            }
        }
    }

    const EDGES: [usize; 11] = [1, 7, 8, 9, 63, 64, 65, 127, 128, 129, 256];

    #[test]
    fn every_edge_shape_matches_matrixmultiply_in_all_three_patterns() {
        let mut seed = 1_u32;
        for (im, &m) in EDGES.iter().enumerate() {
            for (jn, &n) in EDGES.iter().enumerate() {
                // k walks the edge list too, shifted so every (m, n) pair meets several k.
                for &k in &[
                    EDGES[(im + jn) % EDGES.len()],
                    EDGES[(im * 3 + jn * 7 + 5) % 11],
                ] {
                    for pattern in [Pattern::Abt, Pattern::Atb, Pattern::Ab] {
                        let beta = [0.0, 1.0, -0.5][seed as usize % 3];
                        compare(pattern, m, k, n, beta, seed);
                        seed += 1;
                    }
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn random_shapes_match_matrixmultiply(
            m in 1_usize..140,
            k in 1_usize..140,
            n in 1_usize..140,
            which in 0_usize..3,
            beta in proptest::sample::select(vec![0.0_f32, 1.0, 0.25]),
            seed in proptest::prelude::any::<u32>(),
        ) {
            let pattern = [Pattern::Abt, Pattern::Atb, Pattern::Ab][which];
            compare(pattern, m, k, n, beta, seed);
        }
    }

    #[test]
    fn empty_dimensions_scale_c_by_beta_or_do_nothing() {
        for pattern in [Pattern::Abt, Pattern::Atb, Pattern::Ab] {
            compare(pattern, 9, 0, 17, 0.5, 3);
            compare(pattern, 9, 0, 17, 0.0, 4);
            compare(pattern, 0, 5, 7, 1.0, 5);
            compare(pattern, 6, 5, 0, 1.0, 6);
        }
    }

    #[test]
    fn the_bias_form_matches_a_filled_c_times_matrixmultiply() {
        let mut seed = 100_u32;
        for &m in &[1, 4, 5, 8, 9, 63, 256] {
            for &n in &[1, 2, 4, 9, 16, 17, 64, 65, 128] {
                let k = EDGES[seed as usize % EDGES.len()];
                let (a, b) = (values(m * k, seed), values(n * k, seed + 1));
                let bias = values(n, seed + 2);
                let mut want: Vec<f32> = bias.iter().copied().cycle().take(m * n).collect();
                reference::abt(m, k, n, &a, &b, 1.0, &mut want);
                let abs = |v: &[f32]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
                let mut scale: Vec<f32> = abs(&bias).into_iter().cycle().take(m * n).collect();
                reference::abt(m, k, n, &abs(&a), &abs(&b), 1.0, &mut scale);
                let mut got = vec![f32::NAN; m * n];
                gemm_abt_bias(m, k, n, &a, &b, &bias, &mut got);
                for (i, ((g, w), s)) in got.iter().zip(&want).zip(&scale).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-5 * s,
                        "m={m} k={k} n={n} at {i}: {g} vs {w}"
                    );
                }
                seed += 3;
            }
        }
    }
}
