//! The local worker's last rounds, for the dashboard's own-rounds curve (`/rounds`).
//!
//! The chain records what every update reported, but not which of them were this node's:
//! its rounds are known only here. The worker pushes one point a round; the RPC copies
//! the list out. Bounded at [`RECENT_ROUNDS`] so a node left running for days holds the
//! same ~100 KB.

use std::collections::VecDeque;
use std::sync::{Mutex, PoisonError};

use swarm_api::view::{RECENT_ROUNDS, RoundPoint};

/// A ring of the last [`RECENT_ROUNDS`] rounds, oldest first.
#[derive(Debug, Default)]
pub struct RoundLog {
    rounds: Mutex<VecDeque<RoundPoint>>,
}

impl RoundLog {
    /// Appends `point`, dropping the oldest round once the ring is full.
    pub fn push(&self, point: RoundPoint) {
        let mut r = self.rounds.lock().unwrap_or_else(PoisonError::into_inner);
        if r.len() >= RECENT_ROUNDS {
            r.pop_front();
        }
        r.push_back(point);
    }

    /// The rounds held, oldest first.
    #[must_use]
    pub fn snapshot(&self) -> Vec<RoundPoint> {
        let r = self.rounds.lock().unwrap_or_else(PoisonError::into_inner);
        r.iter().cloned().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(round: u64) -> RoundPoint {
        RoundPoint {
            round,
            height: round,
            episodes: 1,
            mean_return: 0.0,
            success_rate: 0.0,
            time_ms: 0,
        }
    }

    #[test]
    fn keeps_the_last_rounds_in_order() {
        let log = RoundLog::default();
        let n = RECENT_ROUNDS as u64 + 5;
        for r in 1..=n {
            log.push(point(r));
        }
        let held = log.snapshot();
        assert_eq!(held.len(), RECENT_ROUNDS);
        assert_eq!(held.first().map(|p| p.round), Some(6));
        assert_eq!(held.last().map(|p| p.round), Some(n));
        assert!(held.windows(2).all(|w| w[0].round + 1 == w[1].round));
    }
}
