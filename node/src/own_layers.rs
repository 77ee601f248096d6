//! A robot's private layers on disk: under a genesis that keeps some layers local
//! (`model.shared_layers`), they are this node's own training, which the chain does not
//! hold, so a restart must not lose them (DESIGN.md §5, "Private layers").
//!
//! The file `private_layers.bin` in the data dir is the private part of the node's full
//! model (swarm-worker's `SharedLayers::private_part`: every value outside the shared
//! ranges, in layout order) as little-endian f32s. It is written whole to a temporary
//! file, synced, and renamed over the old one every [`SAVE_EVERY`] rounds and when the
//! worker stops. A file of the wrong length or unreadable is an error, never reset: that
//! would silently throw the robot's own layers away.

use std::path::{Path, PathBuf};

use swarm_rl::policy::{export_params, import_params};
use swarm_worker::NodeGenesis;
use swarm_worker::layers::OwnModel;

use crate::NodeError;

/// The file in the data dir.
pub const FILE: &str = "private_layers.bin";

/// Rounds between saves (about a minute of a laptop's rounds at most are lost to a
/// crash; every save syncs the file).
pub const SAVE_EVERY: u64 = 16;

/// Where a node keeps its private layers (none when genesis shares every layer).
#[derive(Debug, Clone)]
pub struct PrivateLayers {
    path: PathBuf,
}

impl PrivateLayers {
    /// The node's own model: genesis's initial vector with the private layers read back
    /// from `data_dir` when a file is there; `None` for the store when every layer is
    /// shared (nothing is private, nothing is written).
    ///
    /// # Errors
    /// `Usage` for a file of the wrong length; `Io` for one that cannot be read.
    pub fn open(
        data_dir: &Path,
        genesis: &NodeGenesis,
    ) -> Result<(OwnModel, Option<Self>), NodeError> {
        if genesis.layers.is_all() {
            let own = genesis
                .own_model()
                .map_err(|e| NodeError::Usage(e.to_string()))?;
            return Ok((own, None));
        }
        let path = data_dir.join(FILE);
        let (full, _) = full_with(&path, genesis)?;
        let own = OwnModel::new(std::sync::Arc::clone(&genesis.layers), full);
        Ok((own, Some(Self { path })))
    }

    /// Writes the private part of `own` (module docs).
    ///
    /// # Errors
    /// `Io` if the file cannot be written.
    pub fn save(&self, own: &OwnModel) -> Result<(), NodeError> {
        let bytes = export_params(&own.layers().private_part(own.full()));
        crate::atomic_file::write(&self.path, "bin.tmp", &bytes)
    }
}

/// Genesis's initial full vector with the private layers stored at `path` written in, and
/// whether a file was there (without one, the private layers stay the initial ones).
///
/// # Errors
/// As [`PrivateLayers::open`].
pub fn full_with(path: &Path, genesis: &NodeGenesis) -> Result<(Vec<f32>, bool), NodeError> {
    let mut full = genesis
        .initial_full()
        .map_err(|e| NodeError::Usage(e.to_string()))?;
    let Some(private) = read(path, genesis)? else {
        return Ok((full, false));
    };
    genesis
        .layers
        .set_private(&private, &mut full)
        .map_err(|e| NodeError::Usage(format!("{}: {e}", path.display())))?;
    Ok((full, true))
}

/// The private layers stored at `path`, if a file is there.
///
/// # Errors
/// As [`PrivateLayers::open`].
fn read(path: &Path, genesis: &NodeGenesis) -> Result<Option<Vec<f32>>, NodeError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(NodeError::Io {
                context: format!("reading {}", path.display()),
                source: e,
            });
        }
    };
    let want = genesis.layers.full_len() - genesis.layers.shared_len();
    import_params(&bytes, want).map(Some).map_err(|e| {
        NodeError::Usage(format!(
            "{}: not this genesis's private layers ({e}); move it away to start them afresh",
            path.display()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn local_genesis() -> NodeGenesis {
        let mut spec = swarm_worker::genesis::devnet_spec(1_797_090_193_513);
        spec.hidden = vec![8, 8];
        spec.shared_layers = Some(vec![1]);
        let config = swarm_worker::genesis::build_config(&spec).unwrap();
        NodeGenesis::from_config(config).unwrap()
    }

    #[test]
    fn private_layers_survive_a_restart_and_a_bad_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let g = local_genesis();
        let (mut own, store) = PrivateLayers::open(dir.path(), &g).unwrap();
        let store = store.expect("layers are private");
        let init = own.full().to_vec();
        let trained: Vec<f32> = init.iter().map(|x| x + 1.0).collect();
        let _ = own.trained(trained.clone());
        store.save(&own).unwrap();

        let (back, _) = PrivateLayers::open(dir.path(), &g).unwrap();
        assert_eq!(
            g.layers.private_part(back.full()),
            g.layers.private_part(&trained),
            "the private layers come back"
        );
        assert_eq!(
            g.layers.gather(back.full()),
            g.layers.gather(&init),
            "the shared ones are the chain's, not the file's"
        );

        std::fs::write(dir.path().join(FILE), [0u8; 6]).unwrap();
        assert!(matches!(
            PrivateLayers::open(dir.path(), &g),
            Err(NodeError::Usage(_))
        ));
    }

    #[test]
    fn nothing_is_stored_when_every_layer_is_shared() {
        let dir = tempfile::tempdir().unwrap();
        let config =
            swarm_worker::genesis::build_config(&swarm_worker::genesis::devnet_spec(1)).unwrap();
        let g = NodeGenesis::from_config(config).unwrap();
        let (_, store) = PrivateLayers::open(dir.path(), &g).unwrap();
        assert!(store.is_none());
    }
}
