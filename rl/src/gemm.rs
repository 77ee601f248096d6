//! Safe, shape-checked wrappers over `matrixmultiply::sgemm`, the only matrix kernel the
//! MLP uses (see [`crate::nn`]).
//!
//! All matrices are dense row-major `f32` slices. Each wrapper checks that the slices have
//! exactly the lengths the shapes imply, so the raw-pointer call below can never read or
//! write out of bounds. The checks cost nothing next to the product itself.
#![allow(unsafe_code)]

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

/// Converts a dimension to a stride; dimensions are layer sizes, far below `isize::MAX`.
fn stride(n: usize) -> isize {
    isize::try_from(n).unwrap_or(isize::MAX)
}

/// Up to this many rows, [`gemm_abt`] uses dot products instead of sgemm.
const SMALL_BATCH: usize = 4;

/// `C = A B^T + beta C` with `A: m x k`, `B: n x k`, `C: m x n`.
///
/// This is the forward pass of a linear layer: `Y = X W^T` with `W` stored `[out][in]`.
pub(crate) fn gemm_abt(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    check("A", a.len(), m, k);
    check("B", b.len(), n, k);
    check("C", c.len(), m, n);
    if m == 0 || n == 0 {
        return;
    }
    if m <= SMALL_BATCH {
        // A few rows (acting in the rollout, batch-1 inference): sgemm's packing of B
        // costs more than the product, and both operands are already rows, so do dots.
        for (a_row, c_row) in a.chunks_exact(k).zip(c.chunks_exact_mut(n)) {
            for (c_ij, b_row) in c_row.iter_mut().zip(b.chunks_exact(k)) {
                let d = dot(a_row, b_row);
                *c_ij = if beta == 0.0 { d } else { beta * *c_ij + d };
            }
        }
        return;
    }
    // SAFETY: the checks above guarantee A has m*k, B has n*k and C has m*n elements;
    // with the strides given, sgemm reads A[i*k + p], B[j*k + p] and writes C[i*n + j]
    // for i < m, j < n, p < k, all in bounds. C does not alias A or B (&mut borrow).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            stride(k),
            1,
            b.as_ptr(),
            1,
            stride(k),
            beta,
            c.as_mut_ptr(),
            stride(n),
            1,
        );
    }
}

/// `C = A^T B + beta C` with `A: k x m`, `B: k x n`, `C: m x n`.
///
/// This is the weight gradient of a linear layer: `dW = dY^T X`, summed over the batch.
pub(crate) fn gemm_atb(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    check("A", a.len(), k, m);
    check("B", b.len(), k, n);
    check("C", c.len(), m, n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: A has k*m, B has k*n, C has m*n elements (checked); sgemm reads
    // A[p*m + i], B[p*n + j] and writes C[i*n + j] for i < m, j < n, p < k. No aliasing.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            1,
            stride(m),
            b.as_ptr(),
            stride(n),
            1,
            beta,
            c.as_mut_ptr(),
            stride(n),
            1,
        );
    }
}

/// `C = A B + beta C` with `A: m x k`, `B: k x n`, `C: m x n`.
///
/// This is the input gradient of a linear layer: `dX = dY W`.
pub(crate) fn gemm_ab(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    check("A", a.len(), m, k);
    check("B", b.len(), k, n);
    check("C", c.len(), m, n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: A has m*k, B has k*n, C has m*n elements (checked); sgemm reads
    // A[i*k + p], B[p*n + j] and writes C[i*n + j] for i < m, j < n, p < k. No aliasing.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            stride(k),
            1,
            b.as_ptr(),
            stride(n),
            1,
            beta,
            c.as_mut_ptr(),
            stride(n),
            1,
        );
    }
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
}
