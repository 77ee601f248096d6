//! The AVX-512 microkernel behind [`super`]: `C = A B + beta C` (or `+ bias`) where `B` is row-major
//! `k x n` and `A` is `m x k` in either layout, with no packing.
//!
//! Why no packing: every product of the MLP has `B` as contiguous rows already (the
//! forward pass transposes the small weight matrix first), and `A`'s `MR` values per
//! step are one broadcast each, read straight from memory. For 64- to 128-wide layers
//! that removes the copying that took 18 % of a training profile inside `matrixmultiply`.
//!
//! Blocking: `C` is cut into `MR x 64` tiles (four 16-lane registers per row), each held
//! in `4 MR = 24` accumulators over a depth block of `KC` steps; column tails use masked
//! loads and stores, so any `n` works. Columns are the outer loop, so one `KC x 64` panel
//! of `B` (16 KiB) stays in L1 while every row tile streams past it. Narrow outputs
//! (`n` up to 16) have their own paths in [`super::fast`] and [`gemm_abt_narrow`].
//!
//! FMA contracts `a * b + c`, so results differ from `matrixmultiply` in the last bits;
//! training arithmetic need not be bit-identical across CPUs (no consensus value passes
//! through here).

use super::{Start, Strides};
use std::arch::x86_64::{
    __mmask16, _mm512_add_ps, _mm512_fmadd_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps,
    _mm512_mul_ps, _mm512_set1_ps, _mm512_setzero_ps,
};

/// Rows of `C` per tile.
const MR: usize = 6;
/// Registers of 16 lanes per tile row.
const NV: usize = 4;
/// Columns of `C` per tile.
const NR: usize = 16 * NV;
/// Depth (`k`) per pass over `C`.
const KC: usize = 64;

/// [`Start`] on raw pointers, offset to a tile's first column.
#[derive(Clone, Copy)]
enum RawStart {
    Scale(f32),
    Bias(*const f32),
}

impl RawStart {
    /// The start of the tile that begins at column `j0`.
    ///
    /// # Safety
    /// For `Bias`, `j0` is within the bias vector.
    unsafe fn at(self, j0: usize) -> Self {
        match self {
            Self::Scale(beta) => Self::Scale(beta),
            // SAFETY: j0 < n = the bias length (caller's contract).
            Self::Bias(p) => Self::Bias(unsafe { p.add(j0) }),
        }
    }
}

/// `C = A B + start`; `A(i, p) = a[i * sa.row + p * sa.col]`, `B(p, j) = b[p * n + j]`,
/// `C(i, j) = c[i * n + j]`.
///
/// # Safety
/// The CPU must support AVX-512F ([`super::kernel::cpu_has_avx512`]), and for all `i < m`, `p < k`, `j < n`
/// the indices above must be in bounds of `a`, `b` and `c`, and `j` of a bias. The
/// caller ([`super`]) checks the slice lengths against the shapes before calling.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments, clippy::many_single_char_names)]
pub(super) unsafe fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: Strides,
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    debug_assert!(m == 0 || k == 0 || (m - 1) * sa.row + (k - 1) * sa.col < a.len());
    debug_assert!(b.len() >= k * n && c.len() >= m * n);
    let start = match start {
        Start::Scale(beta) => RawStart::Scale(beta),
        Start::Bias(bias) => {
            debug_assert!(bias.len() >= n);
            RawStart::Bias(bias.as_ptr())
        }
    };
    let (a, b, c) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
    // Depth blocks keep one KC x 64 panel of B (16 KiB) plus the A values it meets in
    // L1; C takes `start` on the first block and accumulates afterwards.
    let mut p0 = 0;
    loop {
        let depth = (k - p0).min(KC);
        let start = if p0 == 0 { start } else { RawStart::Scale(1.0) };
        // SAFETY: p0 < k or k == 0 = p0, so the offsets stay within (or one past) A and B;
        // the block's reads are a sub-range of the caller's (contract above).
        unsafe {
            let (ab, bb) = (a.add(p0 * sa.col), b.add(p0 * n));
            block(m, depth, n, ab, sa, bb, start, c);
        }
        p0 += depth;
        if p0 >= k {
            break;
        }
    }
}

/// [`gemm`] for one depth block, on raw pointers.
///
/// # Safety
/// As for [`gemm`], with `k` the block's depth and `a`, `b` pointing at its first column
/// of A and row of B.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn block(
    m: usize,
    k: usize,
    n: usize,
    a: *const f32,
    sa: Strides,
    b: *const f32,
    start: RawStart,
    c: *mut f32,
) {
    let mut j0 = 0;
    while j0 < n {
        let w = (n - j0).min(NR);
        let masks: [__mmask16; NV] =
            std::array::from_fn(|v| lane_mask(w.saturating_sub(16 * v).min(16)));
        let mut i0 = 0;
        while i0 < m {
            let rows = (m - i0).min(MR);
            // SAFETY: the tile `[i0, i0 + rows) x [j0, j0 + w)` lies inside C, its rows of
            // A and its columns of B are in bounds (caller's contract); lanes past `w` are
            // masked off in every load and store.
            unsafe {
                let at = a.add(i0 * sa.row);
                let bt = b.add(j0);
                let ct = c.add(i0 * n + j0);
                let t = Tile {
                    k,
                    a: at,
                    sa,
                    b: bt,
                    ldb: n,
                    c: ct,
                    ldc: n,
                    masks,
                    start: start.at(j0),
                };
                match (rows, w.div_ceil(16)) {
                    (6, 4) => t.run::<6, 4>(),
                    (6, 3) => t.run::<6, 3>(),
                    (6, 2) => t.run::<6, 2>(),
                    (6, _) => t.run::<6, 1>(),
                    (5, 4) => t.run::<5, 4>(),
                    (5, 3) => t.run::<5, 3>(),
                    (5, 2) => t.run::<5, 2>(),
                    (5, _) => t.run::<5, 1>(),
                    (4, 4) => t.run::<4, 4>(),
                    (4, 3) => t.run::<4, 3>(),
                    (4, 2) => t.run::<4, 2>(),
                    (4, _) => t.run::<4, 1>(),
                    (3, 4) => t.run::<3, 4>(),
                    (3, 3) => t.run::<3, 3>(),
                    (3, 2) => t.run::<3, 2>(),
                    (3, _) => t.run::<3, 1>(),
                    (2, 4) => t.run::<2, 4>(),
                    (2, 3) => t.run::<2, 3>(),
                    (2, 2) => t.run::<2, 2>(),
                    (2, _) => t.run::<2, 1>(),
                    (_, 4) => t.run::<1, 4>(),
                    (_, 3) => t.run::<1, 3>(),
                    (_, 2) => t.run::<1, 2>(),
                    _ => t.run::<1, 1>(),
                }
            }
            i0 += rows;
        }
        j0 += w;
    }
}

/// The low `lanes` bits set (`lanes <= 16`).
fn lane_mask(lanes: usize) -> __mmask16 {
    if lanes >= 16 {
        u16::MAX
    } else {
        (1u16 << lanes) - 1
    }
}

/// One `R x (16 V)` tile of C and the operands it reads.
struct Tile {
    k: usize,
    a: *const f32,
    sa: Strides,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    masks: [__mmask16; NV],
    start: RawStart,
}

impl Tile {
    /// # Safety
    /// AVX-512F is available; `A(r, p)` for `r < R`, `p < k`, `B(p, lane)` and
    /// `C(r, lane)` for every unmasked lane are in bounds.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn run<const R: usize, const V: usize>(&self) {
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        let mut bv = [_mm512_setzero_ps(); V];
        for p in 0..self.k {
            // SAFETY: row p of B and A(r, p) are in bounds (contract above); masked lanes
            // are not read.
            unsafe {
                let bp = self.b.add(p * self.ldb);
                for (v, slot) in bv.iter_mut().enumerate() {
                    *slot = _mm512_maskz_loadu_ps(self.masks[v], bp.add(16 * v));
                }
                let ap = self.a.add(p * self.sa.col);
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*ap.add(r * self.sa.row));
                    for (acc_rv, &b) in acc_r.iter_mut().zip(&bv) {
                        *acc_rv = _mm512_fmadd_ps(x, b, *acc_rv);
                    }
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            for (v, &sum) in acc_r.iter().enumerate() {
                // SAFETY: C(r, 16 v + lane) and bias[16 v + lane] are in bounds for every
                // unmasked lane.
                unsafe {
                    let cp = self.c.add(r * self.ldc + 16 * v);
                    let out = match self.start {
                        RawStart::Scale(0.0) => sum,
                        RawStart::Scale(beta) => {
                            let old = _mm512_maskz_loadu_ps(self.masks[v], cp);
                            _mm512_add_ps(sum, _mm512_mul_ps(_mm512_set1_ps(beta), old))
                        }
                        RawStart::Bias(bias) => {
                            let row = _mm512_maskz_loadu_ps(self.masks[v], bias.add(16 * v));
                            _mm512_add_ps(sum, row)
                        }
                    };
                    _mm512_mask_storeu_ps(cp, self.masks[v], out);
                }
            }
        }
    }
}

/// `out = w^T` for `w: rows x cols` row-major, `out: cols x rows`, in 8 x 8 blocks
/// transposed in registers (the classic unpack / shuffle / permute sequence); edges that
/// do not fill a block are moved one by one.
///
/// # Safety
/// AVX-512F (which implies AVX) is available, `w.len() == rows * cols` and
/// `out.len() == rows * cols`.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn transpose(rows: usize, cols: usize, w: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::{
        _mm256_loadu_ps, _mm256_permute2f128_ps, _mm256_shuffle_ps, _mm256_storeu_ps,
        _mm256_unpackhi_ps, _mm256_unpacklo_ps,
    };
    debug_assert!(w.len() == rows * cols && out.len() == rows * cols);
    let (full_r, full_c) = (rows / 8 * 8, cols / 8 * 8);
    let (src, dst) = (w.as_ptr(), out.as_mut_ptr());
    for c0 in (0..full_c).step_by(8) {
        for r0 in (0..full_r).step_by(8) {
            // SAFETY: rows r0..r0+8 and columns c0..c0+8 lie inside w (r0 + 8 <= rows,
            // c0 + 8 <= cols), and the transposed block inside out.
            unsafe {
                let at = |r: usize| _mm256_loadu_ps(src.add((r0 + r) * cols + c0));
                let (r0v, r1, r2, r3) = (at(0), at(1), at(2), at(3));
                let (r4, r5, r6, r7) = (at(4), at(5), at(6), at(7));
                let t0 = _mm256_unpacklo_ps(r0v, r1);
                let t1 = _mm256_unpackhi_ps(r0v, r1);
                let t2 = _mm256_unpacklo_ps(r2, r3);
                let t3 = _mm256_unpackhi_ps(r2, r3);
                let t4 = _mm256_unpacklo_ps(r4, r5);
                let t5 = _mm256_unpackhi_ps(r4, r5);
                let t6 = _mm256_unpacklo_ps(r6, r7);
                let t7 = _mm256_unpackhi_ps(r6, r7);
                let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let put = |c: usize, v| _mm256_storeu_ps(dst.add((c0 + c) * rows + r0), v);
                put(0, _mm256_permute2f128_ps::<0x20>(s0, s4));
                put(1, _mm256_permute2f128_ps::<0x20>(s1, s5));
                put(2, _mm256_permute2f128_ps::<0x20>(s2, s6));
                put(3, _mm256_permute2f128_ps::<0x20>(s3, s7));
                put(4, _mm256_permute2f128_ps::<0x31>(s0, s4));
                put(5, _mm256_permute2f128_ps::<0x31>(s1, s5));
                put(6, _mm256_permute2f128_ps::<0x31>(s2, s6));
                put(7, _mm256_permute2f128_ps::<0x31>(s3, s7));
            }
        }
    }
    // The right strip (all rows, columns past the last full block), then the bottom strip.
    for r in 0..rows {
        for c in full_c..cols {
            out[c * rows + r] = w[r * cols + c];
        }
    }
    for r in full_r..rows {
        for c in 0..full_c {
            out[c * rows + r] = w[r * cols + c];
        }
    }
}

/// `C = A B^T + start` for a narrow `C` (`n` up to a few columns, e.g. the logits or
/// the value of the last layer): each `C(i, j)` is a dot product of two contiguous rows,
/// vectorised along `k` and reduced at the end, four columns per pass over a row of A.
///
/// The tiled kernel would waste most lanes on such an `n` and wait on FMA latency.
///
/// # Safety
/// AVX-512F is available, `a.len() == m * k`, `b.len() == n * k`, `c.len() == m * n`,
/// and a bias holds `n` values.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gemm_abt_narrow(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    start: Start<'_>,
    c: &mut [f32],
) {
    debug_assert!(a.len() == m * k && b.len() == n * k && c.len() == m * n);
    let start = match start {
        Start::Scale(beta) => RawStart::Scale(beta),
        Start::Bias(bias) => {
            debug_assert!(bias.len() >= n);
            RawStart::Bias(bias.as_ptr())
        }
    };
    for i in 0..m {
        let mut j0 = 0;
        while j0 < n {
            let cols = (n - j0).min(4);
            // SAFETY: row i of A, rows j0..j0 + cols of B and C(i, j0..j0 + cols) are in
            // bounds (contract above).
            unsafe {
                let (ar, br) = (a.as_ptr().add(i * k), b.as_ptr().add(j0 * k));
                let (cr, st) = (c.as_mut_ptr().add(i * n + j0), start.at(j0));
                match cols {
                    4 => dots::<4>(k, ar, br, st, cr),
                    3 => dots::<3>(k, ar, br, st, cr),
                    2 => dots::<2>(k, ar, br, st, cr),
                    _ => dots::<1>(k, ar, br, st, cr),
                }
            }
            j0 += cols;
        }
    }
}

/// `c[j] = a . b_j + start[j]` for `j < N`, rows of length `k`, `b_j = b + j k`.
///
/// # Safety
/// AVX-512F is available; `a[..k]`, `b[..N k]`, `c[..N]` and a bias's `[..N]` are in
/// bounds.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn dots<const N: usize>(
    k: usize,
    a: *const f32,
    b: *const f32,
    start: RawStart,
    c: *mut f32,
) {
    use std::arch::x86_64::_mm512_reduce_add_ps;
    let mut acc = [_mm512_setzero_ps(); N];
    let mut p = 0;
    while p < k {
        let mask = lane_mask(k - p);
        // SAFETY: lanes p..p + 16 masked to k are in bounds of row a and of each row b_j.
        unsafe {
            let x = _mm512_maskz_loadu_ps(mask, a.add(p));
            for (j, acc_j) in acc.iter_mut().enumerate() {
                let y = _mm512_maskz_loadu_ps(mask, b.add(j * k + p));
                *acc_j = _mm512_fmadd_ps(x, y, *acc_j);
            }
        }
        p += 16;
    }
    for (j, &sum) in acc.iter().enumerate() {
        let d = _mm512_reduce_add_ps(sum);
        // SAFETY: c[j] and bias[j] are in bounds for j < N.
        unsafe {
            let cj = c.add(j);
            *cj = match start {
                RawStart::Scale(0.0) => d,
                RawStart::Scale(beta) => beta * *cj + d,
                RawStart::Bias(bias) => *bias.add(j) + d,
            };
        }
    }
}
