//! What a block's body reported, kept after the body is pruned: the chain's learning curve.
//!
//! Every update carries its round's self-reported statistics (episodes, mean return,
//! success rate). A pruned node deletes old bodies, but the curve of the whole chain is
//! what an operator reads first, so the store keeps these sums for every block on every
//! branch (36 bytes a block, written in the block's own commit). They are reports, not
//! consensus: nothing validates them beyond the update's range checks.

use crate::ChainError;
use crate::block::{Block, Checked};

/// The sums over one block's updates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodySummary {
    /// Updates in the block.
    pub updates: u32,
    /// Their env steps (`samples`), saturating.
    pub env_steps: u64,
    /// Episodes their rounds finished, saturating.
    pub episodes: u64,
    /// `sum mean_return * episodes` (f64, block order).
    pub return_sum: f64,
    /// `sum success_rate * episodes` (f64, block order).
    pub success_sum: f64,
}

/// Encoded length: u32 + u64 + u64 + f64 + f64, little-endian.
pub const SUMMARY_LEN: usize = 36;

impl BodySummary {
    /// The sums of a checked block's updates.
    #[must_use]
    #[allow(clippy::arithmetic_side_effects)] // f64 arithmetic; integer sums saturate
    pub fn of(block: &Block<Checked>) -> Self {
        let mut s = Self {
            updates: u32::try_from(block.msgs().len()).unwrap_or(u32::MAX),
            ..Self::default()
        };
        for m in block.msgs() {
            let st = m.stats();
            s.env_steps = s.env_steps.saturating_add(m.samples());
            s.episodes = s.episodes.saturating_add(u64::from(st.episodes));
            s.return_sum += f64::from(st.mean_return) * f64::from(st.episodes);
            s.success_sum += f64::from(st.success_rate) * f64::from(st.episodes);
        }
        s
    }

    /// Mean return per finished episode; `None` if none finished.
    #[must_use]
    #[allow(clippy::cast_precision_loss, clippy::arithmetic_side_effects)] // counts << 2^52
    pub fn mean_return(&self) -> Option<f64> {
        (self.episodes > 0).then(|| self.return_sum / self.episodes as f64)
    }

    /// Success rate per finished episode; `None` if none finished.
    #[must_use]
    #[allow(clippy::cast_precision_loss, clippy::arithmetic_side_effects)] // counts << 2^52
    pub fn success_rate(&self) -> Option<f64> {
        (self.episodes > 0).then(|| self.success_sum / self.episodes as f64)
    }

    /// The stored form.
    #[must_use]
    pub fn to_bytes(&self) -> [u8; SUMMARY_LEN] {
        let mut out = [0u8; SUMMARY_LEN];
        let parts: [&[u8]; 5] = [
            &self.updates.to_le_bytes(),
            &self.env_steps.to_le_bytes(),
            &self.episodes.to_le_bytes(),
            &self.return_sum.to_le_bytes(),
            &self.success_sum.to_le_bytes(),
        ];
        let mut at = 0usize;
        for p in parts {
            if let Some(dst) = out.get_mut(at..at.saturating_add(p.len())) {
                dst.copy_from_slice(p);
            }
            at = at.saturating_add(p.len());
        }
        out
    }

    /// Reads the stored form.
    ///
    /// # Errors
    /// `StoreCorrupt` for any other length.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ChainError> {
        let corrupt = || ChainError::StoreCorrupt(format!("summary of {} bytes", bytes.len()));
        if bytes.len() != SUMMARY_LEN {
            return Err(corrupt());
        }
        let (u, rest) = bytes.split_at(4);
        let (steps, rest) = rest.split_at(8);
        let (eps, rest) = rest.split_at(8);
        let (ret, succ) = rest.split_at(8);
        let u64_of = |b: &[u8]| b.try_into().map(u64::from_le_bytes).map_err(|_| corrupt());
        let f64_of = |b: &[u8]| b.try_into().map(f64::from_le_bytes).map_err(|_| corrupt());
        Ok(Self {
            updates: u
                .try_into()
                .map(u32::from_le_bytes)
                .map_err(|_| corrupt())?,
            env_steps: u64_of(steps)?,
            episodes: u64_of(eps)?,
            return_sum: f64_of(ret)?,
            success_sum: f64_of(succ)?,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn bytes_roundtrip_and_other_lengths_are_corrupt() {
        let s = BodySummary {
            updates: 7,
            env_steps: 3584,
            episodes: 41,
            return_sum: -12.25,
            success_sum: 30.5,
        };
        assert_eq!(BodySummary::from_bytes(&s.to_bytes()).unwrap(), s);
        assert_eq!(s.success_rate(), Some(30.5 / 41.0));
        assert!(BodySummary::from_bytes(&[0; 35]).is_err());
        assert_eq!(BodySummary::default().mean_return(), None);
    }
}
