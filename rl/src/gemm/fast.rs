//! The own kernel (`super::avx512`) behind the same shape-checked signatures as
//! [`super::reference`], falling back to it on CPUs without AVX-512F.
// Without x86_64 every function is the reference and the scratch machinery is idle.
#![cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]

use std::cell::RefCell;

use super::{Start, check, reference};

#[cfg(target_arch = "x86_64")]
use super::avx512;

/// Whether the own kernel runs on this CPU (otherwise these functions are the reference).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    return avx512::available();
    #[cfg(not(target_arch = "x86_64"))]
    false
}

thread_local! {
    /// Scratch for the transposed weights of [`abt`], reused so a forward pass does not
    /// allocate.
    static TRANSPOSED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// Scratch for `C^T` in the narrow case of [`atb`].
    static PRODUCT_T: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with a thread-local scratch buffer, or a fresh one if it is in use.
fn with_scratch(
    key: &'static std::thread::LocalKey<RefCell<Vec<f32>>>,
    f: impl FnOnce(&mut Vec<f32>),
) {
    key.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => f(&mut buf),
        // Unreachable (nothing here re-enters), but a fresh buffer is always correct.
        Err(_) => f(&mut Vec::new()),
    });
}

/// Up to this many columns of `C`, products use the narrow paths (dot products for
/// [`abt`], a transposed product for [`atb`]) instead of tiles of 64 columns.
const NARROW: usize = 16;

/// `C = A B^T + beta C` with `A: m x k`, `B: n x k`, `C: m x n`.
pub fn abt(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    abt_from(m, k, n, a, b, Start::Scale(beta), c);
}

/// `C = A B^T + start`.
///
/// `B` (the weights, small) is first transposed into `k x n` scratch, so the kernel can
/// read its rows contiguously; that costs `n k` moves against `m n k` multiply-adds.
pub(super) fn abt_from(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    check("A", a.len(), m, k);
    check("B", b.len(), n, k);
    check("C", c.len(), m, n);
    if let Start::Bias(bias) = start {
        check("bias", bias.len(), 1, n);
    }
    #[cfg(target_arch = "x86_64")]
    if available() && m > 0 && n > 0 {
        if n <= NARROW {
            // SAFETY: AVX-512F is present (checked); the lengths are checked above.
            unsafe { avx512::gemm_abt_narrow(m, k, n, a, b, start, c) };
            return;
        }
        with_scratch(&TRANSPOSED, |bt| {
            transpose(n, k, b, bt);
            let sa = avx512::Strides { row: k, col: 1 };
            // SAFETY: AVX-512F is present; A(i, p) = a[i k + p] < m k = a.len(),
            // B(p, j) = bt[p n + j] < k n = bt.len(), C(i, j) = c[i n + j] < m n and
            // bias[j] < n (lengths checked above).
            unsafe { avx512::gemm(m, k, n, a, sa, bt, start, c) };
        });
        return;
    }
    match start {
        Start::Scale(beta) => reference::abt(m, k, n, a, b, beta, c),
        Start::Bias(bias) if n > 0 => {
            for row in c.chunks_exact_mut(n) {
                row.copy_from_slice(bias);
            }
            reference::abt(m, k, n, a, b, 1.0, c);
        }
        Start::Bias(_) => {}
    }
}

/// `C = A^T B + beta C` with `A: k x m`, `B: k x n`, `C: m x n`.
pub fn atb(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    check("A", a.len(), k, m);
    check("B", b.len(), k, n);
    check("C", c.len(), m, n);
    #[cfg(target_arch = "x86_64")]
    if available() && 0 < n && n <= NARROW && n < m {
        // A narrow C (the first layer's weight gradient, n = observation size) would
        // fill few lanes of each tile; C^T = B^T A is wide, so compute that and add it
        // back transposed (n m moves against k m n multiply-adds).
        with_scratch(&PRODUCT_T, |ct| {
            ct.resize(n * m, 0.0);
            let sa = avx512::Strides { row: 1, col: n };
            // SAFETY: AVX-512F is present; A'(j, p) = b[j + p n] < k n = b.len(),
            // B'(p, i) = a[p m + i] < k m = a.len(), C'(j, i) = ct[j m + i] < n m.
            unsafe { avx512::gemm(n, k, m, b, sa, a, Start::Scale(0.0), ct) };
            for (i, c_row) in c.chunks_exact_mut(n).enumerate() {
                for (j, c_ij) in c_row.iter_mut().enumerate() {
                    let s = ct[j * m + i];
                    *c_ij = if beta == 0.0 { s } else { beta * *c_ij + s };
                }
            }
        });
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if available() {
        let sa = avx512::Strides { row: 1, col: m };
        // SAFETY: AVX-512F is present (checked); A(i, p) = a[i + p m] < k m = a.len(),
        // B(p, j) = b[p n + j] < k n, C(i, j) = c[i n + j] < m n (lengths checked above).
        unsafe { avx512::gemm(m, k, n, a, sa, b, Start::Scale(beta), c) };
        return;
    }
    reference::atb(m, k, n, a, b, beta, c);
}

/// `C = A B + beta C` with `A: m x k`, `B: k x n`, `C: m x n`.
pub fn ab(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    check("A", a.len(), m, k);
    check("B", b.len(), k, n);
    check("C", c.len(), m, n);
    #[cfg(target_arch = "x86_64")]
    if available() {
        let sa = avx512::Strides { row: k, col: 1 };
        // SAFETY: AVX-512F is present (checked); A(i, p) = a[i k + p] < m k = a.len(),
        // B(p, j) = b[p n + j] < k n, C(i, j) = c[i n + j] < m n (lengths checked above).
        unsafe { avx512::gemm(m, k, n, a, sa, b, Start::Scale(beta), c) };
        return;
    }
    reference::ab(m, k, n, a, b, beta, c);
}

/// `out = w^T` for `w: rows x cols` row-major; only called once [`available`] held.
fn transpose(rows: usize, cols: usize, w: &[f32], out: &mut Vec<f32>) {
    // Every element is overwritten below, so old contents need no clearing.
    out.resize(rows * cols, 0.0);
    check("W", w.len(), rows, cols);
    #[cfg(target_arch = "x86_64")]
    if available() {
        // SAFETY: AVX-512F is present and both slices hold rows * cols values.
        unsafe { avx512::transpose(rows, cols, w, out) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transpose_moves_every_element() {
        if !available() {
            return;
        }
        for (rows, cols) in [(19, 37), (8, 1), (1, 5), (16, 16), (7, 9)] {
            let w: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
            let mut t = vec![-1.0; 3];
            transpose(rows, cols, &w, &mut t);
            assert_eq!(t.len(), rows * cols);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(t[c * rows + r], w[r * cols + c], "{rows}x{cols} at {r},{c}");
                }
            }
        }
    }
}
