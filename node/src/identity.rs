//! The node's long-lived libp2p identity, kept in the data dir so that its peer id (and so
//! any `/p2p/<id>` bootstrap address naming it) survives restarts. This is the transport
//! identity only; worker pseudonyms are fresh every round and never stored.

use std::{
    fs,
    io::{ErrorKind, Write},
    os::unix::fs::OpenOptionsExt,
    path::Path,
};

use libp2p::identity::{Keypair, ed25519};

use crate::NodeError;

/// File name of the key inside the data dir: 32 raw bytes of ed25519 secret.
pub const NODE_KEY_FILE: &str = "node_key";
const KEY_BYTES: usize = 32;

/// Loads the node key from `data_dir`, creating the directory and a new key (mode 0600)
/// if there is none.
pub fn load_or_create(data_dir: &Path) -> Result<Keypair, NodeError> {
    let io = |context: String| move |source| NodeError::Io { context, source };
    let path = data_dir.join(NODE_KEY_FILE);
    match fs::read(&path) {
        Ok(mut bytes) => {
            if bytes.len() != KEY_BYTES {
                return Err(NodeError::NodeKey {
                    path: path.display().to_string(),
                    got: bytes.len(),
                    expected: KEY_BYTES,
                });
            }
            Keypair::ed25519_from_bytes(&mut bytes).map_err(|_| NodeError::NodeKey {
                path: path.display().to_string(),
                got: bytes.len(),
                expected: KEY_BYTES,
            })
        }
        Err(e) if e.kind() == ErrorKind::NotFound => {
            fs::create_dir_all(data_dir)
                .map_err(io(format!("creating data dir {}", data_dir.display())))?;
            let secret = ed25519::SecretKey::generate();
            let mut file = fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o600)
                .open(&path)
                .map_err(io(format!("creating {}", path.display())))?;
            file.write_all(secret.as_ref())
                .and_then(|()| file.sync_all())
                .map_err(io(format!("writing {}", path.display())))?;
            Ok(ed25519::Keypair::from(secret).into())
        }
        Err(e) => Err(io(format!("reading {}", path.display()))(e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_survives_a_restart_and_bad_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let first = load_or_create(&dir.path().join("d")).unwrap();
        let again = load_or_create(&dir.path().join("d")).unwrap();
        assert_eq!(first.public().to_peer_id(), again.public().to_peer_id());
        let other = load_or_create(&dir.path().join("e")).unwrap();
        assert_ne!(first.public().to_peer_id(), other.public().to_peer_id());

        fs::write(dir.path().join("d").join(NODE_KEY_FILE), [1u8; 31]).unwrap();
        let err = load_or_create(&dir.path().join("d")).unwrap_err();
        assert!(
            matches!(
                err,
                NodeError::NodeKey {
                    got: 31,
                    expected: 32,
                    ..
                }
            ),
            "{err}"
        );
    }
}
