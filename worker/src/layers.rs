//! Private local layers: the chain carries only the layers genesis shares
//! (`model.shared_layers`); every robot keeps the others to itself, trains them with the
//! rest and never sends them (DESIGN.md §3.9, "Shared layers").
//!
//! Data flow: the chain's vector (the shared layers, concatenated in layout order) ->
//! [`OwnModel::with_shared`] writes it into the robot's full rl vector -> a PPO round on the
//! full vector -> [`OwnModel::trained`] keeps the result and returns its shared part, which
//! the worker's [`crate::local_model::LocalModel`] turns into the next update. With every
//! layer shared (genesis without `shared_layers`) the two vectors are the same and both
//! steps are copies.

use std::ops::Range;
use std::sync::Arc;

use swarm_rl::policy::Policy;

use crate::GenesisError;

/// Which ranges of rl's full parameter vector the chain carries.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SharedLayers {
    ranges: Vec<Range<usize>>,
    full_len: usize,
    shared_len: usize,
    shared_actor_len: usize,
}

impl SharedLayers {
    /// The split genesis `model.shared_layers` names for `policy` (`None`: every layer).
    ///
    /// # Errors
    /// `Field { field: "model.shared_layers", .. }` for a list rl's layout cannot take.
    pub fn new(policy: &Policy, shared: Option<&[u32]>) -> Result<Self, GenesisError> {
        let full_len = policy.param_count();
        let ranges = match shared {
            None => std::iter::once(0..full_len).collect(),
            Some(list) => {
                let list = list
                    .iter()
                    .map(|&l| usize::try_from(l).unwrap_or(usize::MAX))
                    .collect::<Vec<_>>();
                policy
                    .layer_ranges(&list)
                    .map_err(|e| GenesisError::Field {
                        field: "model.shared_layers".into(),
                        problem: e.to_string(),
                    })?
            }
        };
        let actor = policy.actor_len();
        let shared_len = ranges.iter().map(ExactSizeIterator::len).sum();
        let shared_actor_len = ranges
            .iter()
            .map(|r| r.end.min(actor).saturating_sub(r.start))
            .sum();
        Ok(Self {
            ranges,
            full_len,
            shared_len,
            shared_actor_len,
        })
    }

    /// Whether every layer is shared (the chain's vector is the full one).
    #[must_use]
    pub fn is_all(&self) -> bool {
        self.shared_len == self.full_len
    }

    /// Length of rl's full vector.
    #[must_use]
    pub fn full_len(&self) -> usize {
        self.full_len
    }

    /// Length of the chain's vector (`model.param_count`).
    #[must_use]
    pub fn shared_len(&self) -> usize {
        self.shared_len
    }

    /// How many of the shared values are the actor's (`model.actor_params`).
    #[must_use]
    pub fn shared_actor_len(&self) -> usize {
        self.shared_actor_len
    }

    /// The shared part of a full vector, concatenated in layout order.
    ///
    /// # Panics
    /// `full` is not [`Self::full_len`] long (an internal error: every caller builds it
    /// from the same genesis).
    #[must_use]
    pub fn gather(&self, full: &[f32]) -> Vec<f32> {
        assert_eq!(full.len(), self.full_len, "full vector length");
        let mut out = Vec::with_capacity(self.shared_len);
        for r in &self.ranges {
            out.extend_from_slice(&full[r.clone()]);
        }
        out
    }

    /// Writes a shared vector into its ranges of `full`, leaving the private layers.
    ///
    /// # Panics
    /// Lengths other than [`Self::shared_len`] and [`Self::full_len`] (internal error).
    pub fn scatter(&self, shared: &[f32], full: &mut [f32]) {
        assert_eq!(shared.len(), self.shared_len, "shared vector length");
        assert_eq!(full.len(), self.full_len, "full vector length");
        let mut at = 0;
        for r in &self.ranges {
            let n = r.len();
            full[r.clone()].copy_from_slice(&shared[at..at + n]);
            at += n;
        }
    }

    /// The private part of a full vector (every value outside the shared ranges, in
    /// order): what a node stores of its own layers.
    #[must_use]
    pub fn private_part(&self, full: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.full_len - self.shared_len);
        let mut at = 0;
        for r in self
            .ranges
            .iter()
            .chain(std::iter::once(&(self.full_len..self.full_len)))
        {
            out.extend_from_slice(&full[at..r.start]);
            at = r.end;
        }
        out
    }

    /// Writes a private part (from [`Self::private_part`]) back into `full`.
    ///
    /// # Errors
    /// `private` has the wrong length (a stored file of another genesis).
    pub fn set_private(&self, private: &[f32], full: &mut [f32]) -> Result<(), GenesisError> {
        let want = self.full_len - self.shared_len;
        if private.len() != want || full.len() != self.full_len {
            return Err(GenesisError::Field {
                field: "private layers".into(),
                problem: format!("got {} values, expected {want}", private.len()),
            });
        }
        let mut from = 0;
        let mut at = 0;
        for r in self
            .ranges
            .iter()
            .chain(std::iter::once(&(self.full_len..self.full_len)))
        {
            let n = r.start - at;
            full[at..r.start].copy_from_slice(&private[from..from + n]);
            from += n;
            at = r.end;
        }
        Ok(())
    }
}

/// A robot's own full model: its private layers, trained and kept here, and the shared
/// layers as last taken from the chain and trained since.
#[derive(Debug, Clone)]
pub struct OwnModel {
    layers: Arc<SharedLayers>,
    full: Vec<f32>,
}

impl OwnModel {
    /// Starts from a full vector (rl's initial one: private layers start where genesis's
    /// init puts them, the same on every robot).
    ///
    /// # Panics
    /// `init` is not the full length (internal error).
    #[must_use]
    pub fn new(layers: Arc<SharedLayers>, init: Vec<f32>) -> Self {
        assert_eq!(init.len(), layers.full_len(), "full vector length");
        Self { layers, full: init }
    }

    /// The full vector to train from: `shared` (the worker's local model of the chain's
    /// layers) with this robot's private layers.
    pub fn with_shared(&mut self, shared: &[f32]) -> &[f32] {
        self.layers.scatter(shared, &mut self.full);
        &self.full
    }

    /// A round trained `full`: keeps it, and returns its shared part.
    pub fn trained(&mut self, full: Vec<f32>) -> Vec<f32> {
        let shared = if self.layers.is_all() {
            full.clone()
        } else {
            self.layers.gather(&full)
        };
        self.full = full;
        shared
    }

    /// The full vector with the shared layers as last written or trained.
    #[must_use]
    pub fn full(&self) -> &[f32] {
        &self.full
    }

    /// The split this model follows.
    #[must_use]
    pub fn layers(&self) -> &Arc<SharedLayers> {
        &self.layers
    }
}

#[cfg(test)]
mod tests {
    use swarm_rl::config::ModelConfig;
    use swarm_rl::env::{ActionSpace, EnvSpec};

    use super::*;

    fn policy() -> Policy {
        let spec = EnvSpec {
            obs_dim: 2,
            action: ActionSpace::Discrete(vec![2]),
        };
        let cfg = ModelConfig {
            hidden: vec![4],
            ..ModelConfig::default()
        };
        Policy::new(&spec, &cfg).unwrap()
    }

    #[test]
    fn gather_scatter_and_private_part_partition_the_vector() {
        let p = policy();
        // Shared: the output layers, [12, 22) and [34, 39) of 39.
        let l = SharedLayers::new(&p, Some(&[1])).unwrap();
        assert_eq!(
            (l.full_len(), l.shared_len(), l.shared_actor_len()),
            (39, 15, 10)
        );
        assert!(!l.is_all());
        let full: Vec<f32> = (0..39).map(|i| i as f32).collect();
        let shared = l.gather(&full);
        let want: Vec<f32> = (12..22).chain(34..39).map(|i| i as f32).collect();
        assert_eq!(shared, want);
        let private = l.private_part(&full);
        let want: Vec<f32> = (0..12).chain(22..34).map(|i| i as f32).collect();
        assert_eq!(private, want);

        let mut other = vec![-1.0; 39];
        l.scatter(&shared, &mut other);
        l.set_private(&private, &mut other).unwrap();
        assert_eq!(other, full, "shared and private parts rebuild the vector");
        assert!(l.set_private(&private[1..], &mut other).is_err());
    }

    #[test]
    fn an_own_model_keeps_its_private_layers_and_returns_the_shared_part() {
        let p = policy();
        let l = Arc::new(SharedLayers::new(&p, Some(&[1])).unwrap());
        let mut own = OwnModel::new(Arc::clone(&l), vec![0.5; 39]);
        let full = own.with_shared(&[2.0; 15]).to_vec();
        assert_eq!(l.private_part(&full), vec![0.5; 24], "private layers kept");
        assert_eq!(l.gather(&full), vec![2.0; 15]);
        let trained: Vec<f32> = (0..39).map(|i| i as f32).collect();
        let shared = own.trained(trained.clone());
        assert_eq!(shared, l.gather(&trained));
        // The next round's shared layers come from the chain; the private ones stay trained.
        let next = own.with_shared(&[7.0; 15]).to_vec();
        assert_eq!(l.private_part(&next), l.private_part(&trained));

        let all = Arc::new(SharedLayers::new(&p, None).unwrap());
        assert!(all.is_all());
        let mut own = OwnModel::new(all, vec![0.0; 39]);
        assert_eq!(own.with_shared(&trained), &trained[..]);
        assert_eq!(own.trained(trained.clone()), trained);
    }

    #[test]
    fn bad_lists_name_the_field() {
        let p = policy();
        for bad in [&[][..], &[2], &[1, 0]] {
            let err = SharedLayers::new(&p, Some(bad)).unwrap_err();
            assert!(
                matches!(&err, GenesisError::Field { field, .. } if field == "model.shared_layers"),
                "{bad:?}: {err}"
            );
        }
    }
}
