//! A portable, bit-exact model of the AVX-512 kernel ([`super::avx512`]): the same fused
//! multiply-adds, accumulated in the same order, with the same reductions.
//!
//! Why: training trajectories depend on the last bits of every product, so a learning
//! check measured on a CPU without AVX-512 says little about the same seed on one with
//! it. With this model (`SWARM_RL_KERNEL=avx512-model`, see [`super::kernel`]) any machine
//! replays an AVX-512 machine's training exactly, and CI measures both paths.
//!
//! What "the same order" means, per element `C(i, j)`:
//!
//! - tiled products: depth blocks of [`KC`] steps; within a block `s = 0`, then
//!   `s = fma(A(i, p), B(p, j), s)` for `p` ascending; the first block writes
//!   `s` (beta 0), `s + beta * C` or `s + bias[j]`, later blocks `s + 1 * C`;
//! - narrow `A B^T` ([`gemm_abt_narrow`]): 16 lane sums, lane `l` taking
//!   `p = l, l + 16, ...` by `fma` (the masked tail adds `fma(0, 0, s)`), reduced as
//!   `_mm512_reduce_add_ps` does: lanes `l + (l + 8)`, then `+ 4`, then `+ 2`, then the
//!   last two; then `d`, `beta * C + d` or `bias[j] + d`.
//!
//! `f32::mul_add` is a correctly rounded fused multiply-add on every target, so the
//! values are the kernel's everywhere; with FMA in the CPU the loops below compile to
//! vector FMA (and honour flush-to-zero as the kernel does), without it they call libm.
//! A test on AVX-512 machines compares the two bit for bit.

use super::{Start, Strides};

/// Depth per pass over `C`, as in the kernel.
const KC: usize = 64;
/// Lanes of one AVX-512 register of `f32`.
const LANES: usize = 16;

/// `C = A B + start`; `A(i, p) = a[i * sa.row + p * sa.col]`, `B(p, j) = b[p * n + j]`,
/// `C(i, j) = c[i * n + j]`, as [`super::avx512::gemm`] computes it.
#[allow(clippy::too_many_arguments)]
pub(super) fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: Strides,
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has FMA (checked), the only requirement of the function.
        unsafe { gemm_fma(m, k, n, a, sa, b, start, c) };
        return;
    }
    gemm_body(m, k, n, a, sa, b, start, c);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
#[allow(clippy::too_many_arguments)]
fn gemm_fma(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: Strides,
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    gemm_body(m, k, n, a, sa, b, start, c);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_body(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: Strides,
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    if m == 0 || n == 0 {
        return;
    }
    let mut p0 = 0;
    loop {
        let depth = (k - p0).min(KC);
        let block_start = if p0 == 0 { start } else { Start::Scale(1.0) };
        let mut i0 = 0;
        while i0 < m {
            let rows = (m - i0).min(ROWS);
            let mut j0 = 0;
            while j0 < n {
                let cols = (n - j0).min(COLS);
                let tile = Tile { i0, j0, p0, depth };
                if rows == ROWS && cols == COLS {
                    tile.full(n, a, sa, b, block_start, c);
                } else {
                    tile.edge(rows, cols, n, a, sa, b, block_start, c);
                }
                j0 += cols;
            }
            i0 += rows;
        }
        p0 += depth;
        if p0 >= k {
            break;
        }
    }
}

/// Rows and columns of `C` a [`Tile`] keeps in registers. The blocking is for speed
/// only: each element's sum is the same sequence of `fma`s whatever the tile shape.
const ROWS: usize = 4;
const COLS: usize = 16;

/// One block of `C` over one depth block.
#[derive(Clone, Copy)]
struct Tile {
    i0: usize,
    j0: usize,
    p0: usize,
    depth: usize,
}

impl Tile {
    /// A full `ROWS x COLS` tile, with fixed-size accumulators the compiler keeps in
    /// vector registers.
    #[inline(always)]
    fn full(self, n: usize, a: &[f32], sa: Strides, b: &[f32], start: Start<'_>, c: &mut [f32]) {
        let mut acc = [[0.0_f32; COLS]; ROWS];
        for p in self.p0..self.p0 + self.depth {
            let b_row = &b[p * n + self.j0..][..COLS];
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let x = a[(self.i0 + r) * sa.row + p * sa.col];
                for (s, &y) in acc_r.iter_mut().zip(b_row) {
                    *s = x.mul_add(y, *s);
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            let at = (self.i0 + r) * n + self.j0;
            store(acc_r, &mut c[at..at + COLS], start, self.j0);
        }
    }

    /// A tile at the bottom or right edge of `C`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn edge(
        self,
        rows: usize,
        cols: usize,
        n: usize,
        a: &[f32],
        sa: Strides,
        b: &[f32],
        start: Start<'_>,
        c: &mut [f32],
    ) {
        let mut sum = [0.0_f32; COLS];
        for r in 0..rows {
            let sum = &mut sum[..cols];
            sum.fill(0.0);
            for p in self.p0..self.p0 + self.depth {
                let x = a[(self.i0 + r) * sa.row + p * sa.col];
                let b_row = &b[p * n + self.j0..][..cols];
                for (s, &y) in sum.iter_mut().zip(b_row) {
                    *s = x.mul_add(y, *s);
                }
            }
            let at = (self.i0 + r) * n + self.j0;
            store(sum, &mut c[at..at + cols], start, self.j0);
        }
    }
}

/// Writes a depth block's sums into a row segment of `C` starting at column `j0`.
#[inline(always)]
fn store(sum: &[f32], c_row: &mut [f32], start: Start<'_>, j0: usize) {
    match start {
        Start::Scale(0.0) => c_row.copy_from_slice(sum),
        Start::Scale(beta) => {
            for (c_ij, &s) in c_row.iter_mut().zip(sum) {
                *c_ij = s + beta * *c_ij;
            }
        }
        Start::Bias(bias) => {
            for ((c_ij, &s), &bj) in c_row.iter_mut().zip(sum).zip(&bias[j0..]) {
                *c_ij = s + bj;
            }
        }
    }
}

/// `C = A B^T + start` for a narrow `C`, as [`super::avx512::gemm_abt_narrow`] computes it.
pub(super) fn gemm_abt_narrow(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has FMA (checked), the only requirement of the function.
        unsafe { narrow_fma(m, k, n, a, b, start, c) };
        return;
    }
    narrow_body(m, k, n, a, b, start, c);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
fn narrow_fma(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], start: Start<'_>, c: &mut [f32]) {
    narrow_body(m, k, n, a, b, start, c);
}

#[inline(always)]
fn narrow_body(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    if n == 0 {
        return;
    }
    for (i, c_row) in c.chunks_exact_mut(n).take(m).enumerate() {
        let a_row = &a[i * k..(i + 1) * k];
        for (j, c_ij) in c_row.iter_mut().enumerate() {
            let b_row = &b[j * k..(j + 1) * k];
            let d = lane_dot(a_row, b_row);
            *c_ij = match start {
                Start::Scale(0.0) => d,
                Start::Scale(beta) => beta * *c_ij + d,
                Start::Bias(bias) => bias[j] + d,
            };
        }
    }
}

/// The dot product of the kernel's narrow path: 16 FMA lanes, then its reduction tree.
#[inline(always)]
fn lane_dot(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0.0_f32; LANES];
    let (xs, ys) = (x.chunks_exact(LANES), y.chunks_exact(LANES));
    let (x_tail, y_tail) = (xs.remainder(), ys.remainder());
    for (xc, yc) in xs.zip(ys) {
        for ((s, &xv), &yv) in acc.iter_mut().zip(xc).zip(yc) {
            *s = xv.mul_add(yv, *s);
        }
    }
    if !x_tail.is_empty() {
        // The kernel's masked last step: lanes past the end see `fma(0, 0, s)`.
        for (l, s) in acc.iter_mut().enumerate() {
            let (xv, yv) = match (x_tail.get(l), y_tail.get(l)) {
                (Some(&xv), Some(&yv)) => (xv, yv),
                _ => (0.0, 0.0),
            };
            *s = xv.mul_add(yv, *s);
        }
    }
    let mut width = LANES / 2;
    while width > 0 {
        for l in 0..width {
            acc[l] += acc[l + width];
        }
        width /= 2;
    }
    acc[0]
}

/// `out = w^T`; moves only, so any order gives the kernel's result.
pub(super) fn transpose(rows: usize, cols: usize, w: &[f32], out: &mut [f32]) {
    for r in 0..rows {
        for col in 0..cols {
            out[col * rows + r] = w[r * cols + col];
        }
    }
}
