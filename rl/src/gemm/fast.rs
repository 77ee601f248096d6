//! The own kernel behind the same shape-checked signatures as [`super::reference`]: on
//! the CPU (`super::avx512`) or in its bit-exact portable model ([`super::model`]), as
//! [`super::kernel::selected`] decides; where neither is selected these functions are
//! the reference.

use std::cell::RefCell;

use super::kernel::{self, Kernel};
use super::{Start, Strides, check, model, reference};

#[cfg(target_arch = "x86_64")]
use super::avx512;

/// Where the own kernel's arithmetic runs.
#[derive(Debug, Clone, Copy)]
enum Own {
    /// On AVX-512F (only selected when the CPU has it).
    Cpu,
    /// In [`model`].
    Model,
}

/// The own kernel, if the selected kernel is one of its two forms.
fn own() -> Option<Own> {
    match kernel::selected() {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => Some(Own::Cpu),
        #[cfg(not(target_arch = "x86_64"))]
        Kernel::Avx512 => None,
        Kernel::Avx512Model => Some(Own::Model),
        Kernel::Portable => None,
    }
}

/// Whether these functions run the own kernel (otherwise they are the reference).
pub fn available() -> bool {
    own().is_some()
}

impl Own {
    /// The tiled product `C = A B + start` (see `avx512::gemm` for the index contract,
    /// which the callers below establish by checking slice lengths against the shapes).
    #[allow(clippy::too_many_arguments)]
    fn gemm(
        self,
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        sa: Strides,
        b: &[f32],
        start: Start<'_>,
        c: &mut [f32],
    ) {
        match self {
            // SAFETY: `Cpu` is only chosen when the CPU has AVX-512F (`kernel::selected`),
            // and every caller checked that the strided indices stay inside the slices.
            #[cfg(target_arch = "x86_64")]
            Self::Cpu => unsafe { avx512::gemm(m, k, n, a, sa, b, start, c) },
            #[cfg(not(target_arch = "x86_64"))]
            Self::Cpu => model::gemm(m, k, n, a, sa, b, start, c),
            Self::Model => model::gemm(m, k, n, a, sa, b, start, c),
        }
    }

    /// `C = A B^T + start` for `n` up to [`NARROW`], as dot products.
    #[allow(clippy::too_many_arguments)]
    fn abt_narrow(
        self,
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        b: &[f32],
        start: Start<'_>,
        c: &mut [f32],
    ) {
        match self {
            // SAFETY: AVX-512F is present (as above); the caller checked the lengths.
            #[cfg(target_arch = "x86_64")]
            Self::Cpu => unsafe { avx512::gemm_abt_narrow(m, k, n, a, b, start, c) },
            #[cfg(not(target_arch = "x86_64"))]
            Self::Cpu => model::gemm_abt_narrow(m, k, n, a, b, start, c),
            Self::Model => model::gemm_abt_narrow(m, k, n, a, b, start, c),
        }
    }

    /// `out = w^T` for `w: rows x cols`, into scratch resized to fit.
    fn transpose(self, rows: usize, cols: usize, w: &[f32], out: &mut Vec<f32>) {
        // Every element is overwritten, so old contents need no clearing.
        out.resize(rows * cols, 0.0);
        check("W", w.len(), rows, cols);
        match self {
            // SAFETY: AVX-512F is present and both slices hold rows * cols values.
            #[cfg(target_arch = "x86_64")]
            Self::Cpu => unsafe { avx512::transpose(rows, cols, w, out) },
            #[cfg(not(target_arch = "x86_64"))]
            Self::Cpu => model::transpose(rows, cols, w, out),
            Self::Model => model::transpose(rows, cols, w, out),
        }
    }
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
    abt_on(own(), m, k, n, a, b, Start::Scale(beta), c);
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
    abt_on(own(), m, k, n, a, b, start, c);
}

/// [`abt_from`] on the given form of the own kernel, or the reference for `None`.
#[allow(clippy::too_many_arguments)]
fn abt_on(
    own: Option<Own>,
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
    if let Some(own) = own.filter(|_| m > 0 && n > 0) {
        if n <= NARROW {
            own.abt_narrow(m, k, n, a, b, start, c);
            return;
        }
        with_scratch(&TRANSPOSED, |bt| {
            own.transpose(n, k, b, bt);
            // A(i, p) = a[i k + p] < m k = a.len(), B(p, j) = bt[p n + j] < k n =
            // bt.len(), C(i, j) = c[i n + j] < m n and bias[j] < n (checked above).
            own.gemm(m, k, n, a, Strides { row: k, col: 1 }, bt, start, c);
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
    atb_on(own(), m, k, n, a, b, beta, c);
}

/// [`atb`] on the given form of the own kernel, or the reference for `None`.
#[allow(clippy::too_many_arguments)]
fn atb_on(
    own: Option<Own>,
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
    let Some(own) = own else {
        reference::atb(m, k, n, a, b, beta, c);
        return;
    };
    if 0 < n && n <= NARROW && n < m {
        // A narrow C (the first layer's weight gradient, n = observation size) would
        // fill few lanes of each tile; C^T = B^T A is wide, so compute that and add it
        // back transposed (n m moves against k m n multiply-adds).
        with_scratch(&PRODUCT_T, |ct| {
            ct.resize(n * m, 0.0);
            // A'(j, p) = b[j + p n] < k n = b.len(), B'(p, i) = a[p m + i] < k m =
            // a.len(), C'(j, i) = ct[j m + i] < n m.
            let sa = Strides { row: 1, col: n };
            own.gemm(n, k, m, b, sa, a, Start::Scale(0.0), ct);
            for (i, c_row) in c.chunks_exact_mut(n).enumerate() {
                for (j, c_ij) in c_row.iter_mut().enumerate() {
                    let s = ct[j * m + i];
                    *c_ij = if beta == 0.0 { s } else { beta * *c_ij + s };
                }
            }
        });
        return;
    }
    // A(i, p) = a[i + p m] < k m = a.len(), B(p, j) = b[p n + j] < k n, C(i, j) =
    // c[i n + j] < m n (checked above).
    own.gemm(
        m,
        k,
        n,
        a,
        Strides { row: 1, col: m },
        b,
        Start::Scale(beta),
        c,
    );
}

/// `C = A B + beta C` with `A: m x k`, `B: k x n`, `C: m x n`.
pub fn ab(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], beta: f32, c: &mut [f32]) {
    ab_on(own(), m, k, n, a, b, beta, c);
}

/// [`ab`] on the given form of the own kernel, or the reference for `None`.
#[allow(clippy::too_many_arguments)]
fn ab_on(
    own: Option<Own>,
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
    match own {
        // A(i, p) = a[i k + p] < m k = a.len(), B(p, j) = b[p n + j] < k n, C(i, j) =
        // c[i n + j] < m n (checked above).
        Some(own) => own.gemm(
            m,
            k,
            n,
            a,
            Strides { row: k, col: 1 },
            b,
            Start::Scale(beta),
            c,
        ),
        None => reference::ab(m, k, n, a, b, beta, c),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic values in [-1, 1), with some exact zeros and a wide exponent range,
    /// so sums cancel, round and flush as training values do.
    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                let h = (i as u32 ^ seed.rotate_left(11)).wrapping_mul(2_654_435_761) ^ seed;
                let v = (h >> 8) as f32 / (1 << 23) as f32 - 1.0;
                match h % 7 {
                    0 => 0.0,
                    1 => v * 1e-3,
                    _ => v,
                }
            })
            .collect()
    }

    type Run = fn(Option<Own>, usize, usize, usize, &[f32], &[f32], f32, &mut [f32]);

    #[allow(clippy::too_many_arguments)]
    fn abt_scaled(
        own: Option<Own>,
        m: usize,
        k: usize,
        n: usize,
        a: &[f32],
        b: &[f32],
        beta: f32,
        c: &mut [f32],
    ) {
        abt_on(own, m, k, n, a, b, Start::Scale(beta), c);
    }

    /// The lengths of `A` and `B` for `(m, k, n)`.
    type OperandLens = fn(usize, usize, usize) -> (usize, usize);

    /// Every product shape the MLPs use and the edges of the tiles and depth blocks.
    const SIZES: [usize; 10] = [1, 5, 16, 17, 20, 63, 64, 65, 128, 256];

    /// Runs `f` over shapes and betas with inputs (a, b, c0), on `own` and on the model.
    fn each_case(mut f: impl FnMut(&str, Run, usize, usize, usize, f32, [Vec<f32>; 3])) {
        let runs: [(&str, Run, OperandLens); 3] = [
            ("abt", abt_scaled, |m, k, n| (m * k, n * k)),
            ("atb", atb_on, |m, k, n| (k * m, k * n)),
            ("ab", ab_on, |m, k, n| (m * k, k * n)),
        ];
        let mut seed = 7_u32;
        for &m in &SIZES {
            for &n in &SIZES {
                for k in [SIZES[(m + n) % SIZES.len()], 129] {
                    for (name, run, lens) in runs {
                        let (la, lb) = lens(m, k, n);
                        let beta = [0.0, 1.0, -0.5][seed as usize % 3];
                        let inputs = [
                            values(la, seed),
                            values(lb, seed + 1),
                            values(m * n, seed + 2),
                        ];
                        f(name, run, m, k, n, beta, inputs);
                        seed += 3;
                    }
                }
            }
        }
    }

    #[test]
    fn the_model_is_the_avx512_kernel_bit_for_bit() {
        if !kernel::cpu_has_avx512() {
            eprintln!("no AVX-512F on this CPU: the model is checked against matrixmultiply only");
            return;
        }
        each_case(|name, run, m, k, n, beta, [a, b, c0]| {
            let (mut cpu, mut modeled) = (c0.clone(), c0);
            run(Some(Own::Cpu), m, k, n, &a, &b, beta, &mut cpu);
            run(Some(Own::Model), m, k, n, &a, &b, beta, &mut modeled);
            for (i, (x, y)) in cpu.iter().zip(&modeled).enumerate() {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "{name} {m}x{k}x{n} beta {beta} at {i}"
                );
            }
        });
        for (m, n) in [(256, 128), (5, 4), (64, 1), (17, 129)] {
            let k = 20;
            let (a, b, bias) = (values(m * k, 1), values(n * k, 2), values(n, 3));
            let run = |own| {
                let mut c = vec![0.0; m * n];
                abt_on(Some(own), m, k, n, &a, &b, Start::Bias(&bias), &mut c);
                c
            };
            let (cpu, modeled) = (run(Own::Cpu), run(Own::Model));
            assert!(
                cpu.iter()
                    .zip(&modeled)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
    }

    #[test]
    fn the_model_matches_matrixmultiply_to_rounding() {
        each_case(|name, run, m, k, n, beta, [a, b, c0]| {
            let (mut want, mut got) = (c0.clone(), c0.clone());
            run(None, m, k, n, &a, &b, beta, &mut want);
            run(Some(Own::Model), m, k, n, &a, &b, beta, &mut got);
            // Any summation order stays within k ulps of sum |a b| + |beta c|.
            let abs = |v: &[f32]| v.iter().map(|x| x.abs()).collect::<Vec<_>>();
            let mut scale = abs(&c0);
            run(None, m, k, n, &abs(&a), &abs(&b), beta.abs(), &mut scale);
            for (i, ((g, w), s)) in got.iter().zip(&want).zip(&scale).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-5 * s + 1e-30,
                    "{name} {m}x{k}x{n} beta {beta} at {i}: {g} vs {w}"
                );
            }
        });
    }

    #[test]
    fn transpose_moves_every_element() {
        for own in [Own::Cpu, Own::Model] {
            if matches!(own, Own::Cpu) && !kernel::cpu_has_avx512() {
                continue;
            }
            for (rows, cols) in [(19, 37), (8, 1), (1, 5), (16, 16), (7, 9)] {
                let w: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
                let mut t = vec![-1.0; 3];
                own.transpose(rows, cols, &w, &mut t);
                assert_eq!(t.len(), rows * cols);
                for r in 0..rows {
                    for c in 0..cols {
                        assert_eq!(t[c * rows + r], w[r * cols + c], "{rows}x{cols} at {r},{c}");
                    }
                }
            }
        }
    }
}
