//! The two action heads: multi-categorical and diagonal Gaussian, with log-probabilities,
//! entropies, and their gradients.
//!
//! Where it sits: the actor [`crate::nn::Mlp`] outputs one row per sample; these functions
//! turn that row into the PPO quantities `log pi(a|s)` and `H(pi(.|s))` and, going back,
//! turn `dLoss/dlogp` and `dLoss/dH` per sample into `dLoss/d(actor output)` (and into
//! `dLoss/dlog_std` for the Gaussian).
//!
//! - Multi-categorical: the row is the concatenated logits of one softmax per head
//!   (`nvec[h]` options for head `h`). `log pi(a) = sum_h (z_{h,a_h} - logsumexp(z_h))`
//!   and `H = sum_h H_h`; the heads are independent. Gradients:
//!   `dlogp/dz_j = [j = a] - p_j` and `dH_h/dz_j = -p_j (log p_j + H_h)`.
//! - Diagonal Gaussian: the row is the mean `mu`; `log_std` is a state-independent
//!   parameter vector (CleanRL's `actor_logstd`). Per dimension
//!   `log N(a; mu, s) = -(a - mu)^2 / (2 s^2) - log s - ln(2 pi)/2` and
//!   `H = 1/2 + ln(2 pi)/2 + log s`, summed over dimensions. Gradients:
//!   `dlogp/dmu = (a - mu) / s^2`, `dlogp/dlog s = ((a - mu)/s)^2 - 1`, `dH/dlog s = 1`.

/// `ln(2 pi) / 2`.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// Writes `log pi(a|s)` and the entropy of each row of a multi-categorical head.
///
/// `logits` is `[batch][sum(nvec)]`, `actions` is `[batch][nvec.len()]`.
pub fn categorical_logp_entropy(
    logits: &[f32],
    nvec: &[usize],
    actions: &[u32],
    logp: &mut [f32],
    entropy: &mut [f32],
) {
    let width: usize = nvec.iter().sum();
    let heads = nvec.len();
    for (b, row) in logits.chunks_exact(width).enumerate() {
        let (mut lp, mut ent) = (0.0, 0.0);
        let mut off = 0;
        for (h, &n) in nvec.iter().enumerate() {
            let z = &row[off..off + n];
            let lse = logsumexp(z);
            let a = actions[b * heads + h] as usize;
            lp += z[a] - lse;
            // H = -sum p (z - lse) = lse - sum p z
            let pz: f32 = z.iter().map(|&zj| (zj - lse).exp() * zj).sum();
            ent += lse - pz;
            off += n;
        }
        logp[b] = lp;
        entropy[b] = ent;
    }
}

/// Gradient of `sum_b (dlogp[b] * logp[b] + dent[b] * H[b])` with respect to the logits.
pub fn categorical_backward(
    logits: &[f32],
    nvec: &[usize],
    actions: &[u32],
    dlogp: &[f32],
    dent: &[f32],
    dlogits: &mut [f32],
) {
    let width: usize = nvec.iter().sum();
    let heads = nvec.len();
    let rows = logits
        .chunks_exact(width)
        .zip(dlogits.chunks_exact_mut(width));
    for (b, (row, drow)) in rows.enumerate() {
        let mut off = 0;
        for (h, &n) in nvec.iter().enumerate() {
            let z = &row[off..off + n];
            let dz = &mut drow[off..off + n];
            let lse = logsumexp(z);
            let ent: f32 = lse - z.iter().map(|&zj| (zj - lse).exp() * zj).sum::<f32>();
            let a = actions[b * heads + h] as usize;
            for (j, (d, &zj)) in dz.iter_mut().zip(z).enumerate() {
                let logp = zj - lse;
                let p = logp.exp();
                let onehot = if j == a { 1.0 } else { 0.0 };
                *d = dlogp[b] * (onehot - p) - dent[b] * p * (logp + ent);
            }
            off += n;
        }
    }
}

/// The most likely option of each head (deterministic evaluation).
pub fn categorical_argmax(logits_row: &[f32], nvec: &[usize], actions: &mut [u32]) {
    let mut off = 0;
    for (a, &n) in actions.iter_mut().zip(nvec) {
        let z = &logits_row[off..off + n];
        let mut best = 0;
        for j in 1..n {
            if z[j] > z[best] {
                best = j;
            }
        }
        *a = u32::try_from(best).unwrap_or(u32::MAX);
        off += n;
    }
}

/// Samples one option per head from `softmax(logits)` given one uniform `[0, 1)` per head.
pub fn categorical_sample(
    logits_row: &[f32],
    nvec: &[usize],
    uniforms: &[f32],
    actions: &mut [u32],
) {
    let mut off = 0;
    for ((a, &n), &u) in actions.iter_mut().zip(nvec).zip(uniforms) {
        let z = &logits_row[off..off + n];
        let lse = logsumexp(z);
        let mut acc = 0.0;
        let mut chosen = n - 1;
        for (j, &zj) in z.iter().enumerate() {
            acc += (zj - lse).exp();
            if u < acc {
                chosen = j;
                break;
            }
        }
        *a = u32::try_from(chosen).unwrap_or(u32::MAX);
        off += n;
    }
}

/// Writes `log pi(a|s)` and the entropy of each row of a diagonal Gaussian head.
pub fn gaussian_logp_entropy(
    mean: &[f32],
    log_std: &[f32],
    actions: &[f32],
    logp: &mut [f32],
    entropy: &mut [f32],
) {
    let d = log_std.len();
    let ent: f32 = log_std.iter().map(|&ls| 0.5 + HALF_LN_2PI + ls).sum();
    let inv_std: Vec<f32> = log_std.iter().map(|&ls| (-ls).exp()).collect();
    for (b, (mu, a)) in mean
        .chunks_exact(d)
        .zip(actions.chunks_exact(d))
        .enumerate()
    {
        let mut lp = 0.0;
        for i in 0..d {
            let z = (a[i] - mu[i]) * inv_std[i];
            lp += -0.5 * z * z - log_std[i] - HALF_LN_2PI;
        }
        logp[b] = lp;
        entropy[b] = ent;
    }
}

/// Gradients of `sum_b (dlogp[b] * logp[b] + dent[b] * H[b])` with respect to the means
/// (written) and to `log_std` (ADDED into `dlog_std`).
pub fn gaussian_backward(
    mean: &[f32],
    log_std: &[f32],
    actions: &[f32],
    dlogp: &[f32],
    dent: &[f32],
    dmean: &mut [f32],
    dlog_std: &mut [f32],
) {
    let d = log_std.len();
    let inv_std: Vec<f32> = log_std.iter().map(|&ls| (-ls).exp()).collect();
    let rows = mean
        .chunks_exact(d)
        .zip(actions.chunks_exact(d))
        .zip(dmean.chunks_exact_mut(d));
    for (b, ((mu, a), dmu)) in rows.enumerate() {
        for i in 0..d {
            let z = (a[i] - mu[i]) * inv_std[i];
            dmu[i] = dlogp[b] * z * inv_std[i];
            dlog_std[i] += dlogp[b] * (z * z - 1.0) + dent[b];
        }
    }
}

/// Numerically stable `ln(sum exp z)`.
fn logsumexp(z: &[f32]) -> f32 {
    let m = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    m + z.iter().map(|&v| (v - m).exp()).sum::<f32>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Loss = sum_b (c1[b] logp[b] + c2[b] H[b]), checked against central differences in f64.
    #[test]
    fn categorical_gradients_match_finite_differences() {
        let nvec = [3, 2, 4];
        let batch = 3;
        let mut logits: Vec<f32> = (0..batch * 9)
            .map(|i| (i as f32 * 0.83).sin() * 2.0)
            .collect();
        let actions: Vec<u32> = vec![0, 1, 3, 2, 0, 1, 1, 1, 0];
        let c1 = [0.7_f32, -1.2, 0.4];
        let c2 = [-0.3_f32, 0.9, 1.5];
        let loss = |z: &[f32]| -> f64 {
            let (mut lp, mut ent) = (vec![0.0; batch], vec![0.0; batch]);
            categorical_logp_entropy(z, &nvec, &actions, &mut lp, &mut ent);
            (0..batch)
                .map(|b| f64::from(c1[b] * lp[b] + c2[b] * ent[b]))
                .sum()
        };
        let mut grad = vec![0.0; logits.len()];
        categorical_backward(&logits, &nvec, &actions, &c1, &c2, &mut grad);
        let eps = 1e-3;
        for i in 0..logits.len() {
            let o = logits[i];
            logits[i] = o + eps;
            let up = loss(&logits);
            logits[i] = o - eps;
            let down = loss(&logits);
            logits[i] = o;
            let num = (up - down) / (2.0 * f64::from(eps));
            assert!(
                (num - f64::from(grad[i])).abs() < 2e-3,
                "logit {i}: {num} vs {}",
                grad[i]
            );
        }
    }

    #[test]
    fn categorical_values_match_closed_form() {
        // Uniform logits: logp = -ln 3 - ln 2, entropy = ln 3 + ln 2.
        let (mut lp, mut ent) = ([0.0], [0.0]);
        categorical_logp_entropy(&[0.5; 5], &[3, 2], &[2, 0], &mut lp, &mut ent);
        let want = 6.0_f32.ln();
        assert!((lp[0] + want).abs() < 1e-6 && (ent[0] - want).abs() < 1e-6);
        let mut a = [9, 9];
        categorical_argmax(&[0.0, 2.0, 1.0, -1.0, 3.0], &[3, 2], &mut a);
        assert_eq!(a, [1, 1]);
        categorical_sample(&[0.0, 0.0, 0.0, 0.0, 0.0], &[3, 2], &[0.1, 0.99], &mut a);
        assert_eq!(a, [0, 1]);
    }

    #[test]
    fn gaussian_gradients_match_finite_differences() {
        let d = 3;
        let batch = 4;
        let mut mean: Vec<f32> = (0..batch * d).map(|i| (i as f32 * 0.5).cos()).collect();
        let mut log_std = vec![-0.3_f32, 0.2, 0.0];
        let actions: Vec<f32> = (0..batch * d).map(|i| (i as f32 * 1.7).sin()).collect();
        let c1 = [0.7_f32, -1.2, 0.4, 2.0];
        let c2 = [-0.3_f32, 0.9, 1.5, 0.1];
        let loss = |mu: &[f32], ls: &[f32]| -> f64 {
            let (mut lp, mut ent) = (vec![0.0; batch], vec![0.0; batch]);
            gaussian_logp_entropy(mu, ls, &actions, &mut lp, &mut ent);
            (0..batch)
                .map(|b| f64::from(c1[b] * lp[b] + c2[b] * ent[b]))
                .sum()
        };
        let mut dmean = vec![0.0; mean.len()];
        let mut dls = vec![0.0; d];
        gaussian_backward(&mean, &log_std, &actions, &c1, &c2, &mut dmean, &mut dls);
        let eps = 1e-3;
        for i in 0..mean.len() {
            let o = mean[i];
            mean[i] = o + eps;
            let up = loss(&mean, &log_std);
            mean[i] = o - eps;
            let down = loss(&mean, &log_std);
            mean[i] = o;
            let num = (up - down) / (2.0 * f64::from(eps));
            assert!(
                (num - f64::from(dmean[i])).abs() < 3e-3,
                "mean {i}: {num} vs {}",
                dmean[i]
            );
        }
        for i in 0..d {
            let o = log_std[i];
            log_std[i] = o + eps;
            let up = loss(&mean, &log_std);
            log_std[i] = o - eps;
            let down = loss(&mean, &log_std);
            log_std[i] = o;
            let num = (up - down) / (2.0 * f64::from(eps));
            assert!(
                (num - f64::from(dls[i])).abs() < 3e-3,
                "log_std {i}: {num} vs {}",
                dls[i]
            );
        }
    }

    #[test]
    fn gaussian_values_match_closed_form() {
        let (mut lp, mut ent) = ([0.0], [0.0]);
        gaussian_logp_entropy(&[1.0], &[0.0], &[1.0], &mut lp, &mut ent);
        assert!((lp[0] + HALF_LN_2PI).abs() < 1e-6);
        assert!((ent[0] - 0.5 - HALF_LN_2PI).abs() < 1e-6);
    }
}
