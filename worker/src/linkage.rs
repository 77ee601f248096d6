//! The direction attacker's scoring, shared by `swarm-cli linkage` (on a devnet's logs)
//! and the simulation (with the truth it knows), so both score a guess the same way.

/// Cosine of two update vectors in f64 (0 when either is zero).
#[must_use]
pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (f64::from(*x), f64::from(*y));
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa == 0.0 || bb == 0.0 {
        0.0
    } else {
        ab / (aa.sqrt() * bb.sqrt())
    }
}

/// Credit of picking the maximum of `scores` when `truth` is the right index: 1 / ties
/// when the truth is among the best, else 0.
#[must_use]
pub fn credit(scores: &[f64], truth: usize) -> f64 {
    let best = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ties = scores.iter().filter(|s| **s >= best).count();
    match scores.get(truth) {
        #[allow(clippy::cast_precision_loss)]
        Some(s) if *s >= best && ties > 0 => 1.0 / ties as f64,
        _ => 0.0,
    }
}
