//! The direction attacker on pseudonyms, with the truth the simulation knows: given a
//! worker's published update of one round, which of the next round's updates is the same
//! worker's? Two guesses, as `swarm-cli linkage` makes them on the devnet: the update with
//! the highest cosine to it, and the one with the lowest (a worker whose consecutive
//! updates point apart; an attacker learns the sign from its own updates); ties share the
//! credit. Chance is 1 / the next round's senders. A quick bench for defences that the
//! devnet then confirms.

use swarm_worker::linkage::{cosine, credit};

/// Running score over a run's rounds.
#[derive(Debug, Clone, Default)]
pub struct Linkage {
    /// Each worker's last published vector (None before its first).
    prev: Vec<Option<Vec<f32>>>,
    /// Credit of the highest-cosine guess, then of the lowest.
    credit: [f64; 2],
    trials: u64,
    /// Sum of 1 / candidates over the trials: what guessing gets.
    chance: f64,
}

impl Linkage {
    /// Scores this round's `published` (worker index, vector) against the last round's,
    /// then remembers them.
    pub fn observe(&mut self, published: &[(usize, Vec<f32>)]) {
        for (truth, (i, _)) in published.iter().enumerate() {
            let Some(Some(p)) = self.prev.get(*i) else {
                continue;
            };
            let scores: Vec<f64> = published.iter().map(|(_, u)| cosine(p, u)).collect();
            let lowest: Vec<f64> = scores.iter().map(|s| -s).collect();
            self.credit[0] += credit(&scores, truth);
            self.credit[1] += credit(&lowest, truth);
            self.trials += 1;
            self.chance += 1.0 / published.len() as f64;
        }
        for (i, v) in published {
            if self.prev.len() <= *i {
                self.prev.resize(*i + 1, None);
            }
            if let Some(slot) = self.prev.get_mut(*i) {
                *slot = Some(v.clone());
            }
        }
    }

    /// Accuracy of the highest-cosine and of the lowest-cosine guess, and chance, over
    /// every scored update; `None` before any.
    pub fn accuracy(&self) -> Option<LinkScore> {
        (self.trials > 0).then(|| {
            let t = self.trials as f64;
            LinkScore {
                cosine: self.credit[0] / t,
                anti_cosine: self.credit[1] / t,
                chance: self.chance / t,
            }
        })
    }
}

/// What the direction attacker achieved over a run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LinkScore {
    /// The highest-cosine guess's accuracy.
    pub cosine: f64,
    /// The lowest-cosine guess's accuracy.
    pub anti_cosine: f64,
    /// Guessing's.
    pub chance: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_a_worker_that_keeps_its_direction_and_scores_chance_otherwise() {
        let score = |c: f64, a: f64| {
            Some(LinkScore {
                cosine: c,
                anti_cosine: a,
                chance: 0.5,
            })
        };
        let mut l = Linkage::default();
        // Worker 0 keeps pointing along x, worker 1 along y: always linked by the highest
        // cosine, never by the lowest.
        l.observe(&[(0, vec![1.0, 0.1]), (1, vec![0.1, 1.0])]);
        assert_eq!(l.accuracy(), None);
        l.observe(&[(0, vec![2.0, 0.3]), (1, vec![0.2, 3.0])]);
        assert_eq!(l.accuracy(), score(1.0, 0.0));
        // Both turn the same way: ties, shared credit for both guesses.
        l.observe(&[(0, vec![1.0, 1.0]), (1, vec![1.0, 1.0])]);
        assert_eq!(l.accuracy(), score(3.0 / 4.0, 1.0 / 4.0));
        // From the diagonal both are ties again (1 of 2 more each), then the two swap
        // directions: the highest cosine is always wrong, the lowest always right.
        l.observe(&[(0, vec![0.0, 1.0]), (1, vec![1.0, 0.0])]);
        l.observe(&[(0, vec![1.0, 0.0]), (1, vec![0.0, 1.0])]);
        assert_eq!(l.accuracy(), score(4.0 / 8.0, 4.0 / 8.0));
    }
}
