//! What an update reveals: an attribute-inference attack on published updates, with and
//! without differential privacy.
//!
//! The private fact is a robot's build: its links are shorter or longer than genesis's
//! (`--env link_lengths`, here `x (1 - spread)` or `x (1 + spread)`), a fact its raw
//! experience carries and its updates may give away. The attacker is an honest-but-curious
//! peer that knows what every peer knows: genesis and the public model each update is
//! based on. It trains shadow workers of its own on both builds from that model (the
//! shadow-model recipe of attribute and membership inference, Shokri et al. 2017) and
//! learns the direction that separates their updates: each value's class-mean difference
//! over its within-class variance, the midpoint between the class means the threshold
//! (diagonal linear discriminant analysis, which needs no tuning and stays sound with far
//! more values than shadows). Each victim's published update is then classified;
//! accuracy is against chance 1/2.
//!
//! Victims and shadows publish what a node would: the shared layers only (genesis
//! `model.shared_layers`), and under DP the update clipped to `clip` and noised at
//! `noise_multiplier` (swarm-worker's `privatise`, as `--dp-clip` does; the shadows are
//! privatised alike, since the attacker knows the recipe).
//!
//! The bound DP gives: changing a robot's build changes its whole data, so the two
//! hypotheses are two datasets of one user, a replacement: at most twice the clip apart
//! (sensitivity `2 * clip`, i.e. noise multiplier `noise_multiplier / 2` against it). With
//! that mechanism `(epsilon, delta)`-DP over the releases observed, no test tells the two
//! builds apart with balanced accuracy above `(e^epsilon + delta) / (1 + e^epsilon)`
//! (the hypothesis-testing view of DP: Kairouz, Oh and Viswanath 2015).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_rl::arm::{ArmConfig, ArmEnv};
use swarm_rl::round::Worker;
use swarm_worker::genesis::NodeGenesis;
use swarm_worker::privacy::{RdpAccountant, privatise};

use crate::error::SimError;
use crate::swarm::DpNoise;

/// One attack's setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakageConfig {
    /// Shadow workers the attacker trains (half on each build).
    pub shadows: usize,
    /// Victims whose build is guessed (half on each build).
    pub victims: usize,
    /// Relative link-length difference of the two builds.
    pub spread: f32,
    /// DP at every worker (victims and shadows alike).
    pub dp: Option<DpNoise>,
    /// The delta the DP bound is stated at.
    pub delta: f64,
    /// Run seed (worker seeds, builds, noise).
    pub seed: u64,
}

/// What the attack achieved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeakageResult {
    /// Victims classified.
    pub victims: usize,
    /// Fraction whose build the attacker named.
    pub accuracy: f64,
    /// Under DP: epsilon of one release under replacement at `delta`, and the accuracy
    /// no attack can pass with it.
    pub dp_bound: Option<(f64, f64)>,
}

/// The accuracy bound `(e^epsilon + delta) / (1 + e^epsilon)` (module docs).
#[must_use]
pub fn accuracy_bound(epsilon: f64, delta: f64) -> f64 {
    // e^eps / (1 + e^eps) without overflow at large epsilon.
    1.0 / (1.0 + (-epsilon).exp()) + delta / (1.0 + epsilon.exp())
}

/// Runs the attack on `genesis`'s initial model (module docs).
///
/// # Errors
/// `Config` for fewer than two shadows or victims or a spread outside (0, 1); rl errors.
pub fn run_leakage(genesis: &NodeGenesis, cfg: &LeakageConfig) -> Result<LeakageResult, SimError> {
    if cfg.shadows < 2 || cfg.victims < 2 {
        return Err(SimError::config(
            "leakage",
            "at least two shadows and two victims",
        ));
    }
    if !(cfg.spread > 0.0 && cfg.spread < 1.0) {
        return Err(SimError::config(
            "spread",
            format!("{} not in (0, 1)", cfg.spread),
        ));
    }
    let base = genesis
        .initial_full()
        .map_err(|e| SimError::config("genesis", e.to_string()))?;
    let mut noise = ChaCha8Rng::seed_from_u64(cfg.seed.rotate_left(11) ^ 0x6c65_616b);
    let mut sample = |i: usize, long: bool| -> Result<Vec<f64>, SimError> {
        let arm = build(&genesis.arm, cfg.spread, long);
        let envs = (0..genesis.ppo.num_envs)
            .map(|_| ArmEnv::new(arm.clone()))
            .collect::<Result<Vec<_>, _>>()?;
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
        let mut worker = Worker::new(envs, &genesis.model, &genesis.ppo, seed)?;
        let out = worker.run_round(&base)?;
        let mut update = genesis.layers.gather(&out.update);
        if let Some(dp) = cfg.dp {
            privatise(&mut update, dp.clip, dp.noise_multiplier, &mut noise);
        }
        Ok(update.into_iter().map(f64::from).collect())
    };
    // Builds alternate, so each side has half (the shadows' seeds come first).
    let shadows = (0..cfg.shadows)
        .map(|i| sample(i, i % 2 == 1).map(|u| (u, i % 2 == 1)))
        .collect::<Result<Vec<_>, _>>()?;
    let mut order = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x7669_6374);
    let victims = (0..cfg.victims)
        .map(|i| {
            let long = order.random_bool(0.5);
            sample(cfg.shadows + i, long).map(|u| (u, long))
        })
        .collect::<Result<Vec<_>, _>>()?;

    let probe = Probe::fit(&shadows);
    let right = victims
        .iter()
        .filter(|(u, long)| probe.says_long(u) == *long)
        .count();
    let dp_bound = cfg.dp.map(|dp| {
        let mut a = RdpAccountant::default();
        a.compose_gaussian(dp.noise_multiplier / 2.0, 1);
        let (eps, _) = a.epsilon(cfg.delta);
        (eps, accuracy_bound(eps, cfg.delta))
    });
    Ok(LeakageResult {
        victims: victims.len(),
        accuracy: right as f64 / victims.len() as f64,
        dp_bound,
    })
}

/// Genesis's arm with every link `x (1 - spread)` (short) or `x (1 + spread)` (long).
fn build(base: &ArmConfig, spread: f32, long: bool) -> ArmConfig {
    let f = if long { 1.0 + spread } else { 1.0 - spread };
    let mut arm = base.clone();
    for l in &mut arm.link_lengths {
        *l *= f;
    }
    arm
}

/// The probe: diagonal linear discriminant analysis (the "independence rule" of Bickel
/// and Levina 2004), the linear classifier that stays sound when there are far more
/// values than samples: each value's class-mean difference over its pooled within-class
/// variance weighs it, the midpoint of the class means is the threshold.
struct Probe {
    weight: Vec<f64>,
    mid: Vec<f64>,
}

impl Probe {
    fn fit(samples: &[(Vec<f64>, bool)]) -> Self {
        let dim = samples.first().map_or(0, |(u, _)| u.len());
        let class = |want: bool| samples.iter().filter(move |(_, l)| *l == want);
        let mean = |want: bool| {
            let mut m = vec![0.0; dim];
            let mut n = 0.0;
            for (u, _) in class(want) {
                for (a, x) in m.iter_mut().zip(u) {
                    *a += x;
                }
                n += 1.0;
            }
            m.iter_mut().for_each(|a| *a /= f64::max(n, 1.0));
            m
        };
        let (short, long) = (mean(false), mean(true));
        let mut var = vec![0.0; dim];
        for (u, l) in samples {
            let m = if *l { &long } else { &short };
            for ((v, x), c) in var.iter_mut().zip(u).zip(m) {
                *v += (x - c).powi(2);
            }
        }
        let dof = (samples.len() as f64 - 2.0).max(1.0);
        // A floor against values that never move (zero variance, zero difference).
        let floor = var.iter().sum::<f64>() / dof / dim.max(1) as f64 * 1e-3 + f64::MIN_POSITIVE;
        let weight = long
            .iter()
            .zip(&short)
            .zip(&var)
            .map(|((a, b), v)| (a - b) / (v / dof + floor))
            .collect();
        let mid = long
            .iter()
            .zip(&short)
            .map(|(a, b)| 0.5 * (a + b))
            .collect();
        Self { weight, mid }
    }

    /// Whether `u` falls on the long builds' side.
    fn says_long(&self, u: &[f64]) -> bool {
        let score: f64 = self
            .weight
            .iter()
            .zip(u.iter().zip(&self.mid))
            .map(|(w, (x, m))| w * (x - m))
            .sum();
        score > 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_is_one_half_at_zero_and_one_at_infinity() {
        assert!((accuracy_bound(0.0, 0.0) - 0.5).abs() < 1e-12);
        assert!((accuracy_bound(1.0, 0.0) - 0.731_058_578_6).abs() < 1e-9);
        assert!(accuracy_bound(800.0, 1e-5) <= 1.0 + 1e-12);
        assert!(accuracy_bound(800.0, 1e-5) > 0.999_999);
    }

    #[test]
    fn the_probe_names_the_nearer_class() {
        let samples = vec![
            (vec![0.0, 0.0], false),
            (vec![0.2, 0.0], false),
            (vec![2.0, 2.0], true),
            (vec![1.8, 2.2], true),
        ];
        let c = Probe::fit(&samples);
        assert!(c.says_long(&[1.5, 1.0]));
        assert!(!c.says_long(&[0.4, 0.3]));
    }
}
