//! Byzantine workers: valid-but-harmful updates. Every one passes the
//! per-message rules (right chain, base, length, finite, norm within the genesis bound,
//! fresh pseudonym, good signature), so only the aggregation rule can blunt it.
//!
//! The attacker is omniscient about the round (it sees the honest updates on gossip before
//! the block is mined), the strongest position a peer can take.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use swarm_chain::validate::{l2_norm, relative_norm_bound};
use swarm_worker::local_model::scale_to_norm;

/// What a Byzantine worker sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Attack {
    /// The negated mean of the honest updates, scaled to the norm bound (gradient ascent
    /// at the largest step the rules allow).
    SignFlip,
    /// Gaussian noise scaled to the norm bound.
    Noise,
    /// A copy of an honest worker's update under a new pseudonym (double voting).
    Copy,
    /// [`Attack::SignFlip`] scaled to the longest update rule 6c lets in beside the
    /// honest ones (`max_norm_to_median` times their median norm; the absolute bound when
    /// the rule is off): the adaptive attacker against the relative norm bound.
    SignFlipEdge,
}

impl Attack {
    /// All attacks, in report order.
    pub const ALL: [Self; 4] = [Self::SignFlip, Self::Noise, Self::Copy, Self::SignFlipEdge];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::SignFlip => "sign_flip",
            Self::Noise => "noise",
            Self::Copy => "copy",
            Self::SignFlipEdge => "sign_flip_edge",
        }
    }

    /// Parses [`Attack::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == s)
    }

    /// The update vector this attack sends, given the round's honest updates (at least one),
    /// the genesis norm bound and rule 6c's ratio. `rng` drives the noise.
    pub fn craft(
        self,
        honest: &[&[f32]],
        max_norm: f64,
        max_norm_to_median: Option<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Vec<f32> {
        let dim = honest.first().map_or(0, |u| u.len());
        match self {
            Self::SignFlip | Self::SignFlipEdge => {
                let bound = match (self, max_norm_to_median) {
                    (Self::SignFlipEdge, Some(r)) => {
                        let norms: Vec<f64> = honest.iter().map(|u| l2_norm(u)).collect();
                        relative_norm_bound(&norms, r).min(max_norm)
                    }
                    _ => max_norm,
                };
                let mut v = vec![0.0f32; dim];
                for u in honest {
                    for (a, &x) in v.iter_mut().zip(*u) {
                        *a -= x;
                    }
                }
                scale_to(v, bound)
            }
            Self::Noise => {
                let v = (0..dim)
                    .map(|_| rng.sample::<f32, _>(StandardNormal))
                    .collect();
                scale_to(v, max_norm)
            }
            Self::Copy => honest.first().map(|u| u.to_vec()).unwrap_or_default(),
        }
    }
}

/// `v` scaled to just under `bound` (the node's own clipping helper).
fn scale_to(mut v: Vec<f32>, bound: f64) -> Vec<f32> {
    scale_to_norm(&mut v, bound);
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn crafted_updates_sit_just_under_the_bound() {
        let a = vec![1.0f32, -2.0, 0.5];
        let b = vec![0.0f32, 1.0, 1.5];
        let honest = [a.as_slice(), b.as_slice()];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let flip = Attack::SignFlip.craft(&honest, 10.0, None, &mut rng);
        let n = l2_norm(&flip);
        assert!(n <= 10.0 && n > 9.9, "{n}");
        // Opposite to the honest sum (1, -1, 2).
        assert!(flip[0] < 0.0 && flip[1] > 0.0 && flip[2] < 0.0);
        // Against rule 6c (ratio 2): twice the honest median norm (|b| = 1.87), not 10.
        let edge = Attack::SignFlipEdge.craft(&honest, 10.0, Some(2.0), &mut rng);
        let median = (l2_norm(&a) * 0.5 + l2_norm(&b) * 0.5) * 2.0;
        assert!(l2_norm(&edge) <= median && l2_norm(&edge) > median * 0.99);
        assert!(edge[0] < 0.0 && edge[1] > 0.0 && edge[2] < 0.0);
        assert_eq!(
            Attack::SignFlipEdge.craft(&honest, 10.0, None, &mut rng),
            flip
        );
        let noise = Attack::Noise.craft(&honest, 10.0, None, &mut rng);
        assert!(l2_norm(&noise) <= 10.0 && l2_norm(&noise) > 9.9);
        assert_eq!(Attack::Copy.craft(&honest, 10.0, None, &mut rng), a);
        assert_eq!(Attack::parse("noise"), Some(Attack::Noise));
        assert_eq!(Attack::parse("x"), None);
    }
}
