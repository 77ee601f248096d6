//! Differential privacy of what a node publishes: the Gaussian mechanism on each update
//! and the Renyi-DP accountant that composes every update the node has sent.
//!
//! The recipe is DP-FedAvg's (McMahan et al. 2018) at the level of one node: the node is
//! the user, its whole experience the data, and each published update one release. The
//! update (the node's progress since its last one, error feedback included) is clipped to
//! L2 norm `clip` and Gaussian noise of standard deviation `noise_multiplier * clip` is
//! added to every value before signing. With add/remove adjacency (the node's data
//! present or absent) each release is a Gaussian mechanism of sensitivity `clip`, and each
//! depends on the earlier releases only through what was published, so adaptive
//! composition holds. Every node takes part in every round (no client sampling), so there
//! is no amplification: `T` releases at noise multiplier `sigma` are Renyi-DP of order
//! `a` with `T * a / (2 sigma^2)` (Mironov 2017, Proposition 7 and 1), converted to
//! `(epsilon, delta)` by the bound of Canonne, Kamath and Steinke 2020 (Proposition 12 of
//! arXiv:2004.00010 v4) minimised over [`RDP_ORDERS`], exactly as Google's
//! `dp_accounting` `RdpAccountant` does (checked against its values in the tests).
//!
//! The noise is what makes this cost learning: its norm is `sigma * clip * sqrt(n)` for n
//! parameters, against the clipped signal's `clip`.
//!
//! The noise stays out of error feedback: the local model counts a release as the clipped
//! update plus only the codec's rounding of it ([`Privatised::without_noise`]). Counting
//! the noise as sent would make the next update carry its negative back, spending that
//! update's whole clip norm on cancelling noise (`sigma * clip * sqrt(n)` is far longer
//! than `clip`) instead of on progress.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// The Renyi orders the accountant minimises over: `dp_accounting`'s default list
/// (1.1 to 10.9 by 0.1, 11 to 63, then 128, 256, 512, 1024).
pub static RDP_ORDERS: std::sync::LazyLock<Vec<f64>> = std::sync::LazyLock::new(|| {
    let fine = (1..100).map(|x| 1.0 + f64::from(x) / 10.0);
    let whole = (11..64).map(f64::from);
    let high = [128.0, 256.0, 512.0, 1024.0];
    fine.chain(whole).chain(high).collect()
});

/// A node's privacy settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DpConfig {
    /// L2 norm each update is clipped to (the mechanism's sensitivity).
    pub clip: f64,
    /// Noise standard deviation over `clip`.
    pub noise_multiplier: f64,
    /// The `delta` epsilon is reported at.
    pub delta: f64,
    /// Stop publishing before epsilon would pass this.
    pub epsilon_budget: Option<f64>,
}

impl DpConfig {
    /// Checks the ranges the mechanism and the accountant need.
    ///
    /// # Errors
    /// A message naming the setting out of range.
    pub fn check(&self) -> Result<(), String> {
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return Err(format!("dp clip must be > 0, got {}", self.clip));
        }
        if !(self.noise_multiplier.is_finite() && self.noise_multiplier > 0.0) {
            return Err(format!(
                "dp noise multiplier must be > 0, got {}",
                self.noise_multiplier
            ));
        }
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return Err(format!("dp delta must be in (0, 1), got {}", self.delta));
        }
        if let Some(b) = self.epsilon_budget
            && !(b.is_finite() && b > 0.0)
        {
            return Err(format!("dp epsilon budget must be > 0, got {b}"));
        }
        Ok(())
    }
}

/// What [`privatise`] did to an update.
#[derive(Debug, Clone, PartialEq)]
pub struct Privatised {
    /// The update's norm before clipping.
    pub norm: f64,
    /// The noise added to each value (noised minus clipped, in f32).
    pub noise: Vec<f32>,
}

impl Privatised {
    /// What the local model should count as sent when the chain reads `decoded` (the
    /// codec's decoding of the noised update): `decoded` minus the noise, i.e. the clipped
    /// update and the codec's rounding.
    #[must_use]
    pub fn without_noise(&self, decoded: &[f32]) -> Vec<f32> {
        decoded
            .iter()
            .zip(&self.noise)
            .map(|(d, z)| d - z)
            .collect()
    }
}

/// Clips `update` to L2 norm `clip` and adds N(0, (noise_multiplier * clip)^2) to every
/// value.
pub fn privatise(
    update: &mut [f32],
    clip: f64,
    noise_multiplier: f64,
    rng: &mut impl Rng,
) -> Privatised {
    let norm = swarm_chain::validate::l2_norm(update);
    let scale = if norm > clip { clip / norm } else { 1.0 };
    let std = noise_multiplier * clip;
    let noise = update
        .iter_mut()
        .map(|x| {
            let z: f64 = StandardNormal.sample(rng);
            let clipped = (f64::from(*x) * scale) as f32;
            *x = (f64::from(*x) * scale + std * z) as f32;
            *x - clipped
        })
        .collect();
    Privatised { norm, noise }
}

/// The Renyi-DP ledger of a sequence of Gaussian releases.
#[derive(Debug, Clone, PartialEq)]
pub struct RdpAccountant {
    /// Accumulated RDP at each of [`RDP_ORDERS`].
    rdp: Vec<f64>,
    /// Releases composed.
    releases: u64,
}

impl Default for RdpAccountant {
    fn default() -> Self {
        Self {
            rdp: vec![0.0; RDP_ORDERS.len()],
            releases: 0,
        }
    }
}

impl RdpAccountant {
    /// Composes `count` Gaussian releases at `noise_multiplier`.
    pub fn compose_gaussian(&mut self, noise_multiplier: f64, count: u64) {
        let var2 = 2.0 * noise_multiplier * noise_multiplier;
        for (r, a) in self.rdp.iter_mut().zip(RDP_ORDERS.iter()) {
            *r += count as f64 * (a / var2);
        }
        self.releases = self.releases.saturating_add(count);
    }

    /// Releases composed so far.
    #[must_use]
    pub const fn releases(&self) -> u64 {
        self.releases
    }

    /// The smallest epsilon the ledger proves at `delta`, and the order that gives it.
    #[must_use]
    pub fn epsilon(&self, delta: f64) -> (f64, f64) {
        epsilon_of(&self.rdp, delta)
    }

    /// Epsilon at `delta` after `count` more releases at `noise_multiplier` (what the
    /// budget is checked against before a release).
    #[must_use]
    pub fn epsilon_after(&self, noise_multiplier: f64, count: u64, delta: f64) -> f64 {
        let mut next = self.clone();
        next.compose_gaussian(noise_multiplier, count);
        next.epsilon(delta).0
    }
}

/// Whether updates clipped to `clip` and noised at `noise_multiplier` can stay within
/// genesis `max_update_norm` over `param_count` values (the noise's norm is
/// `noise_multiplier * clip * sqrt(n)` within a percent); `Err` carries that norm. With
/// too much noise every update would be invalid and the node could never publish.
///
/// # Errors
/// The noise's expected norm when `clip` plus it passes `max_update_norm`.
pub fn noise_fits(
    clip: f64,
    noise_multiplier: f64,
    param_count: u32,
    max_update_norm: f64,
) -> Result<(), f64> {
    let noise = noise_multiplier * clip * f64::from(param_count).sqrt();
    if clip + 1.01 * noise > max_update_norm {
        Err(noise)
    } else {
        Ok(())
    }
}

/// The smallest noise multiplier (to 0.1 %) at which `releases` Gaussian releases stay
/// within `epsilon` at `delta`: what a node that will publish at most `releases` updates
/// must use. `None` for a target out of range.
#[must_use]
pub fn noise_for_epsilon(epsilon: f64, delta: f64, releases: u64) -> Option<f64> {
    if !(epsilon.is_finite() && epsilon > 0.0 && delta > 0.0 && delta < 1.0 && releases > 0) {
        return None;
    }
    let eps_at = |sigma: f64| RdpAccountant::default().epsilon_after(sigma, releases, delta);
    let (mut lo, mut hi) = (1e-3, 1.0);
    while eps_at(hi) > epsilon {
        hi *= 2.0;
        if hi > 1e9 {
            return None;
        }
    }
    while hi - lo > 1e-3 * hi {
        let mid = 0.5 * (lo + hi);
        if eps_at(mid) > epsilon {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(hi)
}

/// `(epsilon, order)` from RDP values at [`RDP_ORDERS`] (`dp_accounting.rdp.
/// compute_epsilon`, line for line).
fn epsilon_of(rdp: &[f64], delta: f64) -> (f64, f64) {
    if delta <= 0.0 {
        let e = if rdp.iter().all(|&r| r == 0.0) {
            0.0
        } else {
            f64::INFINITY
        };
        return (e, 0.0);
    }
    let mut best = (f64::INFINITY, 0.0);
    for (&r, &a) in rdp.iter().zip(RDP_ORDERS.iter()) {
        let e = if r < 0.0 || delta * delta + (-r).exp_m1() > 0.0 {
            0.0
        } else if a > 1.01 {
            r + (-1.0 / a).ln_1p() - (delta * a).ln() / (a - 1.0)
        } else {
            f64::INFINITY
        };
        if e < best.0 {
            best = (e, a);
        }
    }
    (best.0.max(0.0), best.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// (noise multiplier, releases, dp_accounting 0.4's RdpAccountant epsilon at delta
    /// 1e-5, its PLDAccountant's (near exact) epsilon for the same composition).
    /// Printed by: `RdpAccountant(); compose(GaussianDpEvent(sigma), T);
    /// get_epsilon(1e-5)` and `PLDAccountant(value_discretization_interval=1e-3);
    /// compose(GaussianDpEvent(sigma / sqrt(T)), 1); get_epsilon(1e-5)`.
    const REFERENCE: [(f64, u64, f64, f64); 30] = [
        (0.8, 1, 6.122757864599008, 5.679587373852325),
        (0.8, 10, 25.51842095026798, 23.99535922477703),
        (0.8, 100, 136.06337010237715, 130.57670637791642),
        (0.8, 1000, 971.1532575788605, 949.8350000035164),
        (0.8, 10000, 8705.528257578859, 8345.610999904198),
        (1.0, 1, 4.728507067217623, 4.377178466841999),
        (1.0, 10, 19.05359753163139, 17.856587112273928),
        (1.0, 100, 96.11630842505602, 91.81728977111597),
        (1.0, 1000, 654.8612600716533, 633.929851410224),
        (1.0, 10000, 5611.778257578861, 5426.488999923358),
        (2.0, 1, 2.165715659029443, 1.9930917746321917),
        (2.0, 10, 8.079406222420491, 7.511276261699832),
        (2.0, 100, 35.08175401905626, 33.10373251681154),
        (2.0, 1000, 198.53553359954904, 191.54920153454148),
        (2.0, 10000, 1486.7782575788606, 1463.245000004448),
        (5.0, 1, 0.794522032537103, 0.7255242248699836),
        (5.0, 10, 2.8136532471298397, 2.594384245355031),
        (5.0, 100, 10.725509696418232, 9.997256439824453),
        (5.0, 1000, 48.80169282486775, 46.21121032989108),
        (5.0, 10000, 294.8612600716533, 284.39184957704805),
        (20.0, 1, 0.18161725121127978, 0.16004345885652146),
        (20.0, 10, 0.6158015412081491, 0.561287433465424),
        (20.0, 100, 2.165715659029443, 1.9930917746321917),
        (20.0, 1000, 8.079406222420491, 7.511276261699832),
        (20.0, 10000, 35.08175401905626, 33.10373251681154),
        (100.0, 1, 0.03228903409255256, 0.027246224599128954),
        (100.0, 10, 0.10860481624803403, 0.09698017559356965),
        (100.0, 100, 0.37529122236627654, 0.34067346060763687),
        (100.0, 1000, 1.3084972690274297, 1.1993711142075059),
        (100.0, 10000, 4.728507067217623, 4.377178466841999),
    ];

    #[test]
    fn epsilon_matches_the_reference_accountant() {
        for (sigma, t, rdp_ref, exact) in REFERENCE {
            let mut a = RdpAccountant::default();
            a.compose_gaussian(sigma, t);
            let (e, _) = a.epsilon(1e-5);
            assert!(
                (e - rdp_ref).abs() <= 1e-9 * rdp_ref,
                "sigma {sigma} T {t}: {e} against dp_accounting's {rdp_ref}"
            );
            // An upper bound on the true epsilon, and not a loose one.
            assert!(
                e >= exact,
                "sigma {sigma} T {t}: {e} below the exact {exact}"
            );
            assert!(
                e <= exact * 1.2,
                "sigma {sigma} T {t}: {e} vs exact {exact}"
            );
        }
    }

    #[test]
    fn one_release_at_a_time_composes_as_a_batch() {
        let mut one = RdpAccountant::default();
        for _ in 0..1000 {
            one.compose_gaussian(5.0, 1);
        }
        let mut batch = RdpAccountant::default();
        batch.compose_gaussian(5.0, 1000);
        assert_eq!(one.releases(), 1000);
        let (a, b) = (one.epsilon(1e-5).0, batch.epsilon(1e-5).0);
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
        assert!(
            (one.epsilon_after(5.0, 1, 1e-5) - {
                let mut n = batch.clone();
                n.compose_gaussian(5.0, 1);
                n.epsilon(1e-5).0
            })
            .abs()
                < 1e-9
        );
    }

    #[test]
    fn nothing_released_is_zero_epsilon() {
        let a = RdpAccountant::default();
        assert_eq!(a.epsilon(1e-5).0, 0.0);
        assert_eq!(a.epsilon(0.0).0, 0.0);
    }

    #[test]
    fn privatise_clips_then_adds_noise_of_the_set_scale() {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(7);
        // Far over the clip: after clipping the signal is 1.0 long.
        let n = 100_000;
        let mut v = vec![0.0f32; n];
        v[0] = 50.0;
        let out = privatise(&mut v, 1.0, 0.01, &mut rng);
        assert!((out.norm - 50.0).abs() < 1e-9);
        // Without the noise, what is left is the clipped update.
        let clean = out.without_noise(&v);
        assert!((clean[0] - 1.0).abs() < 1e-6, "{}", clean[0]);
        assert!(clean[1..].iter().all(|x| x.abs() < 1e-6));
        assert!(
            (f64::from(v[0]) - 1.0).abs() < 0.05,
            "clipped to 1: {}",
            v[0]
        );
        let rest: Vec<f64> = v[1..].iter().map(|&x| f64::from(x)).collect();
        let mean = rest.iter().sum::<f64>() / rest.len() as f64;
        let var = rest.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / rest.len() as f64;
        assert!(mean.abs() < 1e-3 * 0.01 * 10.0, "noise mean {mean}");
        assert!(
            (var.sqrt() - 0.01).abs() < 0.01 * 0.02,
            "noise std {} against 0.01",
            var.sqrt()
        );
        // Under the clip nothing is scaled.
        let mut w = vec![0.3f32, 0.4];
        let norm = privatise(&mut w, 1.0, 0.0, &mut rng).norm;
        assert!((norm - 0.5).abs() < 1e-6);
        assert_eq!(w, vec![0.3, 0.4]);
    }

    #[test]
    fn the_noise_for_an_epsilon_spends_just_that_epsilon() {
        for (eps, t) in [(8.0, 195), (2.0, 195), (1.0, 1)] {
            let sigma = noise_for_epsilon(eps, 1e-5, t).unwrap();
            let at = RdpAccountant::default().epsilon_after(sigma, t, 1e-5);
            assert!(
                at <= eps && at > eps * 0.99,
                "eps {eps}: sigma {sigma} gives {at}"
            );
        }
        assert!(noise_for_epsilon(0.0, 1e-5, 10).is_none());
        assert!(noise_for_epsilon(8.0, 1e-5, 0).is_none());
    }

    #[test]
    fn settings_out_of_range_are_refused() {
        let ok = DpConfig {
            clip: 1.0,
            noise_multiplier: 1.0,
            delta: 1e-5,
            epsilon_budget: Some(8.0),
        };
        assert!(ok.check().is_ok());
        for bad in [
            DpConfig { clip: 0.0, ..ok },
            DpConfig {
                noise_multiplier: f64::NAN,
                ..ok
            },
            DpConfig { delta: 1.0, ..ok },
            DpConfig {
                epsilon_budget: Some(-1.0),
                ..ok
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
