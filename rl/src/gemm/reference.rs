//! The reference products: `matrixmultiply::sgemm`, which the own kernel is tested
//! against and which runs wherever that kernel does not win (other CPUs, other shapes).

use super::check;

/// Converts a dimension to a stride; dimensions are layer sizes, far below `isize::MAX`.
fn stride(n: usize) -> isize {
    isize::try_from(n).unwrap_or(isize::MAX)
}

/// `C = A B^T + beta C` with `A: m x k`, `B: n x k`, `C: m x n`.
pub fn abt(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    check("A", a.len(), m, k);
    check("B", b.len(), n, k);
    check("C", c.len(), m, n);
    if m == 0 || n == 0 {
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
pub fn atb(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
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
pub fn ab(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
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
