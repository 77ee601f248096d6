//! Element-wise kernels of the MLP and Adam, compiled twice: for the x86_64 baseline
//! (SSE2) and with AVX2 enabled, picked at run time.
//!
//! Where it sits: [`crate::nn`] (tanh, dot products of small batches) and
//! [`crate::adam`] call these. The crate is built for the baseline target, so without
//! this the compiler vectorises these loops 4 lanes wide; AVX2 doubles that. FMA is NOT
//! enabled: both versions perform the same IEEE operations in the same order (Rust never
//! contracts `a * b + c`), so they give bit-identical results and the choice of version
//! cannot change a training run.
#![allow(unsafe_code)]

use crate::nn::tanh_fast;

/// Eight-lane partial sums, so the loop vectorises; the summation order is fixed.
#[inline(always)]
fn dot_body(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0_f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ac
        .remainder()
        .iter()
        .zip(bc.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[inline(always)]
fn tanh_body(z: &mut [f32]) {
    z.iter_mut().for_each(|v| *v = tanh_fast(*v));
}

/// The Adam element update (see [`crate::adam`] for the formula).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn adam_body(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    b1: f32,
    b2: f32,
    step: f32,
    bc2_sqrt: f32,
    eps: f32,
) {
    let it = p.iter_mut().zip(g).zip(m.iter_mut().zip(v.iter_mut()));
    for ((p, &g), (m, v)) in it {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= step * *m / (v.sqrt() / bc2_sqrt + eps);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    #[target_feature(enable = "avx2")]
    pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
        super::dot_body(a, b)
    }

    #[target_feature(enable = "avx2")]
    pub(super) fn tanh(z: &mut [f32]) {
        super::tanh_body(z);
    }

    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn adam(
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32],
        b1: f32,
        b2: f32,
        step: f32,
        bc2_sqrt: f32,
        eps: f32,
    ) {
        super::adam_body(p, g, m, v, b1, b2, step, bc2_sqrt, eps);
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// `sum a_i b_i` over the common length.
#[inline]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of a
        // `#[target_feature(enable = "avx2")]` function; the body is safe code.
        return unsafe { avx2::dot(a, b) };
    }
    dot_body(a, b)
}

/// `z_i <- tanh_fast(z_i)`.
#[inline]
pub(crate) fn tanh_in_place(z: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 is present (checked); the body is safe code.
        unsafe { avx2::tanh(z) };
        return;
    }
    tanh_body(z);
}

/// One Adam update over whole slices.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn adam(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    b1: f32,
    b2: f32,
    step: f32,
    bc2_sqrt: f32,
    eps: f32,
) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 is present (checked); the body is safe code.
        unsafe { avx2::adam(p, g, m, v, b1, b2, step, bc2_sqrt, eps) };
        return;
    }
    adam_body(p, g, m, v, b1, b2, step, bc2_sqrt, eps);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dispatched_kernels_match_the_baseline_bit_for_bit() {
        let a: Vec<f32> = (0..1003)
            .map(|i| ((i as f32) * 0.013).sin() * 9.0)
            .collect();
        let b: Vec<f32> = (0..1003).map(|i| ((i as f32) * 0.029).cos()).collect();
        assert_eq!(dot(&a, &b).to_bits(), dot_body(&a, &b).to_bits());
        let (mut x, mut y) = (a.clone(), a.clone());
        let a0 = a[0];
        tanh_in_place(&mut x);
        tanh_body(&mut y);
        assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()));
        let (mut p1, mut m1, mut v1) = (a, b.clone(), vec![0.5; 1003]);
        assert_eq!(p1[0], a0);
        let (mut p2, mut m2, mut v2) = (p1.clone(), m1.clone(), v1.clone());
        adam(&mut p1, &b, &mut m1, &mut v1, 0.9, 0.999, 1e-3, 0.03, 1e-5);
        adam_body(&mut p2, &b, &mut m2, &mut v2, 0.9, 0.999, 1e-3, 0.03, 1e-5);
        assert!(p1.iter().zip(&p2).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
}
