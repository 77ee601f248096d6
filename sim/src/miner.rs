//! The Byzantine miner: a block built from nothing but the attacker's own updates, through
//! the real template, so it passes every validity rule. What such a block can do to the
//! model is bounded only by the rules themselves (the per-update norm bound, the block
//! size, and `limits.max_step_norm` when genesis sets it).
//!
//! The attacker picks the aggregate it wants (`g_bar`), then signs `max_updates` copies of
//! `g_bar / gain` under fresh pseudonyms, `gain` being what the genesis rule makes of that
//! many identical updates (`sqrt(k)` for `sqrt_scaled_mean`, 1 for the means, median and
//! krum), each copy clipped to the per-update norm bound.

use swarm_chain::aggregate::{AggregationRule, UpdateView, aggregate};
use swarm_worker::local_model::scale_to_norm;

/// What a Byzantine miner's block aims at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MinerAttack {
    /// The negated mean of the round's honest updates, as long as the rules allow.
    SignFlip,
    /// The negated honest aggregate at the honest block's own length: the block looks
    /// like an honest one by its step size and undoes one.
    SignFlipEdge,
    /// Back toward the genesis model, as far as the rules allow.
    Reset,
}

impl MinerAttack {
    /// All attacks, in report order.
    pub const ALL: [Self; 3] = [Self::SignFlip, Self::SignFlipEdge, Self::Reset];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::SignFlip => "sign_flip",
            Self::SignFlipEdge => "sign_flip_edge",
            Self::Reset => "reset",
        }
    }

    /// Parses [`MinerAttack::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|a| a.name() == s)
    }

    /// The update vector each of the block's `copies` messages carries, given the round's
    /// honest updates, the current and the genesis params, the genesis rule and the
    /// per-update norm bound. Empty when there is nothing to aim at (no honest update for
    /// a flip).
    pub fn craft(
        self,
        honest: &[&[f32]],
        params: &[f32],
        genesis_params: &[f32],
        rule: AggregationRule,
        copies: usize,
        max_norm: f64,
    ) -> Vec<f32> {
        let gain = copies_gain(rule, copies);
        match self {
            Self::SignFlip | Self::SignFlipEdge => {
                let Some(first) = honest.first() else {
                    return Vec::new();
                };
                let mut v = vec![0.0f32; first.len()];
                for u in honest {
                    for (a, &x) in v.iter_mut().zip(*u) {
                        *a -= x;
                    }
                }
                if self == Self::SignFlip {
                    // As long as one copy may be: the block's aggregate is gain times it.
                    scale_to_norm(&mut v, max_norm);
                    return v;
                }
                // The honest aggregate's own length, negated: `-agg(honest)`.
                let views: Vec<UpdateView<'_>> = honest
                    .iter()
                    .map(|u| UpdateView {
                        values: u,
                        samples: 1,
                        weight: 1,
                    })
                    .collect();
                let honest_step = aggregate(rule, &views)
                    .map(|g| swarm_chain::validate::l2_norm(&g))
                    .unwrap_or(0.0);
                scale_to_norm(&mut v, honest_step / gain);
                v
            }
            // w - g_bar = w0  =>  g_bar = w - w0, clipped to the bound if longer.
            Self::Reset => {
                #[allow(clippy::cast_possible_truncation)] // a small gain, exact enough
                let gain = gain as f32;
                let mut v: Vec<f32> = params
                    .iter()
                    .zip(genesis_params)
                    .map(|(&w, &w0)| (w - w0) / gain)
                    .collect();
                if swarm_chain::validate::l2_norm(&v) > max_norm {
                    scale_to_norm(&mut v, max_norm);
                }
                v
            }
        }
    }
}

/// What `rule` makes of `copies` identical unit updates (1 when undefined).
fn copies_gain(rule: AggregationRule, copies: usize) -> f64 {
    let one = [1.0f32];
    let views = vec![
        UpdateView {
            values: &one,
            samples: 1,
            weight: 1,
        };
        copies
    ];
    aggregate(rule, &views)
        .ok()
        .and_then(|g| g.first().copied())
        .map_or(1.0, f64::from)
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_chain::validate::l2_norm;

    #[test]
    fn copies_of_the_crafted_vector_aggregate_to_the_aim() {
        let honest = [vec![0.3f32, -0.4], vec![0.3, -0.4]];
        let views: Vec<&[f32]> = honest.iter().map(Vec::as_slice).collect();
        let rule = AggregationRule::SqrtScaledMean;
        // Reset: 4 copies under sqrt_scaled_mean step w back to w0 exactly.
        let (w, w0) = ([1.0f32, 2.0], [0.5f32, 1.0]);
        let v = MinerAttack::Reset.craft(&views, &w, &w0, rule, 4, 100.0);
        assert_eq!(v, vec![0.25, 0.5]);
        // The edge flip has the honest aggregate's length: |sum| / sqrt(2) = 1.0 / 1.414.
        let e = MinerAttack::SignFlipEdge.craft(&views, &w, &w0, rule, 4, 100.0);
        let honest_step = 1.0 / 2f64.sqrt();
        assert!(
            (l2_norm(&e) * 2.0 / honest_step - 1.0).abs() < 2e-3,
            "{e:?}"
        );
        assert!(e[0] < 0.0 && e[1] > 0.0);
        // The flip sits at the per-update bound.
        let f = MinerAttack::SignFlip.craft(&views, &w, &w0, rule, 4, 3.0);
        assert!((l2_norm(&f) / 3.0 - 1.0).abs() < 2e-3, "{f:?}");
    }
}
