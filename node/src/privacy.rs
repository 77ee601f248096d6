//! The node's privacy ledger: every update it publishes under `--dp-clip`/`--dp-noise`
//! goes through [`Privacy::release`], which clips and noises it (swarm-worker's
//! [`privatise`]) and records the release in the data dir before the update is signed,
//! so epsilon counts every update the node ever sent, across restarts, and a crash can
//! only over-count. Once one more release would take epsilon past `--dp-epsilon-budget`
//! the node stops contributing (it keeps following and mining the chain).
//!
//! The noise comes from ChaCha20 seeded by the OS, never from `--seed`: noise a peer could
//! reproduce would protect nothing.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use serde::{Deserialize, Serialize};
use swarm_api::view::PrivacyView;
use swarm_worker::privacy::{DpConfig, Privatised, RdpAccountant, privatise};

use crate::NodeError;

/// The ledger's file in the data dir.
pub const LEDGER_FILE: &str = "privacy-ledger.json";

/// Releases at one noise multiplier (a node restarted with another keeps both).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Releases {
    noise_multiplier: f64,
    count: u64,
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct Ledger {
    releases: Vec<Releases>,
}

/// What a release decided.
#[derive(Debug, Clone, PartialEq)]
pub enum Release {
    /// The update was clipped and noised and the release recorded: publish it (the noise
    /// must stay out of the local model's error feedback).
    Publish(Privatised),
    /// One more release would pass the budget: the update must not leave the node.
    BudgetSpent,
}

/// The mechanism, its ledger and the noise source.
#[derive(Debug)]
pub struct Privacy {
    cfg: DpConfig,
    ledger: Ledger,
    accountant: RdpAccountant,
    path: PathBuf,
    rng: ChaCha20Rng,
}

impl Privacy {
    /// The ledger in `data_dir` (empty if the node never released an update) under `cfg`.
    ///
    /// # Errors
    /// `Usage` for settings out of range; `Io` if the ledger cannot be read or the OS
    /// has no randomness; `Usage` for a ledger file that does not parse (never silently
    /// reset: that would forget what was spent).
    pub fn open(data_dir: &Path, cfg: DpConfig) -> Result<Self, NodeError> {
        cfg.check().map_err(NodeError::Usage)?;
        let path = data_dir.join(LEDGER_FILE);
        let ledger: Ledger = match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes).map_err(|e| {
                NodeError::Usage(format!(
                    "{}: not a privacy ledger ({e}); refusing to start with what was spent unknown",
                    path.display()
                ))
            })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ledger::default(),
            Err(e) => {
                return Err(NodeError::Io {
                    context: format!("reading {}", path.display()),
                    source: e,
                });
            }
        };
        let mut accountant = RdpAccountant::default();
        for r in &ledger.releases {
            if !(r.noise_multiplier.is_finite() && r.noise_multiplier > 0.0) {
                return Err(NodeError::Usage(format!(
                    "{}: noise multiplier {} in the ledger",
                    path.display(),
                    r.noise_multiplier
                )));
            }
            accountant.compose_gaussian(r.noise_multiplier, r.count);
        }
        let mut seed = [0u8; 32];
        getrandom::fill(&mut seed).map_err(|e| NodeError::Io {
            context: "reading the OS random number generator".to_owned(),
            source: std::io::Error::other(e.to_string()),
        })?;
        let rng = ChaCha20Rng::from_seed(seed);
        seed.fill(0);
        Ok(Self {
            cfg,
            ledger,
            accountant,
            path,
            rng,
        })
    }

    /// Clips and noises `update` in place and records the release, unless it would pass
    /// the budget (then `update` is left alone and must not be published).
    ///
    /// # Errors
    /// `Io` if the ledger cannot be written: the update must not be published then either.
    pub fn release(&mut self, update: &mut [f32]) -> Result<Release, NodeError> {
        let sigma = self.cfg.noise_multiplier;
        if let Some(budget) = self.cfg.epsilon_budget
            && self.accountant.epsilon_after(sigma, 1, self.cfg.delta) > budget
        {
            return Ok(Release::BudgetSpent);
        }
        match self.ledger.releases.last_mut() {
            Some(r) if r.noise_multiplier.to_bits() == sigma.to_bits() => r.count += 1,
            _ => self.ledger.releases.push(Releases {
                noise_multiplier: sigma,
                count: 1,
            }),
        }
        self.write()?;
        self.accountant.compose_gaussian(sigma, 1);
        Ok(Release::Publish(privatise(
            update,
            self.cfg.clip,
            sigma,
            &mut self.rng,
        )))
    }

    /// Writes the ledger whole to a temporary file, syncs it and renames it over the old
    /// one: a crash leaves either ledger, never half of one.
    fn write(&self) -> Result<(), NodeError> {
        let bytes = serde_json::to_vec(&self.ledger).map_err(|e| NodeError::Io {
            context: format!("writing {}", self.path.display()),
            source: std::io::Error::other(e),
        })?;
        crate::atomic_file::write(&self.path, "json.tmp", &bytes)
    }

    /// Where the budget stands (for `/status`, the progress line and `swarm-cli status`).
    #[must_use]
    pub fn view(&self) -> PrivacyView {
        let (epsilon, _) = self.accountant.epsilon(self.cfg.delta);
        let spent = self.cfg.epsilon_budget.is_some_and(|b| {
            self.accountant
                .epsilon_after(self.cfg.noise_multiplier, 1, self.cfg.delta)
                > b
        });
        PrivacyView {
            epsilon,
            delta: self.cfg.delta,
            releases: self.accountant.releases(),
            clip: self.cfg.clip,
            noise_multiplier: self.cfg.noise_multiplier,
            epsilon_budget: self.cfg.epsilon_budget,
            budget_spent: spent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(budget: Option<f64>) -> DpConfig {
        DpConfig {
            clip: 1.0,
            noise_multiplier: 5.0,
            delta: 1e-5,
            epsilon_budget: budget,
        }
    }

    #[test]
    fn the_ledger_survives_a_restart_and_the_budget_stops_releases() {
        let dir = tempfile::tempdir().unwrap();
        // sigma 5: epsilon 2.81 after 10 releases, 10.7 after 100 (dp_accounting).
        let mut p = Privacy::open(dir.path(), cfg(Some(3.0))).unwrap();
        let mut v = vec![0.1f32; 16];
        let mut published = 0;
        while matches!(p.release(&mut v).unwrap(), Release::Publish(_)) {
            published += 1;
            assert!(published < 1000);
        }
        let spent = p.view();
        assert!(spent.budget_spent);
        assert!(spent.epsilon <= 3.0 && spent.epsilon > 2.8, "{spent:?}");
        assert_eq!(spent.releases, published);
        // A restart reads what was spent: still over the budget, nothing more leaves.
        let mut again = Privacy::open(dir.path(), cfg(Some(3.0))).unwrap();
        assert_eq!(again.view().releases, published);
        assert_eq!(again.release(&mut v).unwrap(), Release::BudgetSpent);
        // With no budget it goes on counting from there.
        let mut open = Privacy::open(dir.path(), cfg(None)).unwrap();
        assert!(matches!(open.release(&mut v).unwrap(), Release::Publish(_)));
        assert_eq!(open.view().releases, published + 1);
        assert!(open.view().epsilon > spent.epsilon);
    }

    #[test]
    fn a_damaged_ledger_is_refused_not_reset() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LEDGER_FILE), b"{\"releases\":[{").unwrap();
        let e = Privacy::open(dir.path(), cfg(None)).unwrap_err();
        assert!(e.to_string().contains("not a privacy ledger"), "{e}");
        std::fs::write(
            dir.path().join(LEDGER_FILE),
            br#"{"releases":[{"noise_multiplier":-1.0,"count":3}]}"#,
        )
        .unwrap();
        assert!(Privacy::open(dir.path(), cfg(None)).is_err());
    }
}
