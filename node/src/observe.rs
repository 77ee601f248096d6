//! The observation log: what this node saw of every update, as an honest-but-curious peer
//! sees it, for measuring how well pseudonyms hide their node (`swarm-cli linkage`).
//!
//! Off unless `--observe-log FILE` is given. One JSON object a line:
//! - `{"kind":"node","peer":P,"t":MS}` first: this node's libp2p peer id;
//! - `{"kind":"own","id":ID,"t":MS}` for each update this node signed (the ground truth
//!   the attack is scored against; a real attacker has only its own);
//! - `{"kind":"gossip","id":GID,"from":P,"t":MS}` for the first gossip copy of an update
//!   (gossipsub hands the application only the first), `from` the peer that relayed it,
//!   `GID` its gossip id (sha256 of the bytes; the log writes it before decoding);
//! - `{"kind":"stem","id":ID,"from":P,"t":MS}` for an update a peer passed on its stem.
//!
//! `ID` is the update's message id (`UpdateMsg::id`).
//!
//! `t` is the wall clock in milliseconds. Lines are written and flushed one at a time, so
//! a node killed mid-run leaves every line it had observed; ~130 bytes a line.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::{Mutex, PoisonError};

use libp2p::PeerId;
use serde::{Deserialize, Serialize};
use swarm_chain::MsgId;
use tracing::warn;

use crate::NodeError;

/// One observation.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Observation {
    /// The observing node's own peer id.
    Node {
        /// Its libp2p peer id.
        peer: String,
        /// Wall clock, ms.
        t: u64,
    },
    /// An update this node signed.
    Own {
        /// Message id (hex).
        id: String,
        /// Wall clock, ms.
        t: u64,
    },
    /// First gossip copy of an update.
    Gossip {
        /// Message id (hex).
        id: String,
        /// The relaying peer.
        from: String,
        /// Wall clock, ms.
        t: u64,
    },
    /// An update received on a peer's stem.
    Stem {
        /// Message id (hex).
        id: String,
        /// The peer that passed it.
        from: String,
        /// Wall clock, ms.
        t: u64,
    },
}

/// The log writer; cheap to share behind an `Arc`.
#[derive(Debug)]
pub struct Observer {
    out: Mutex<BufWriter<File>>,
}

impl Observer {
    /// Creates (truncates) `path` and writes the node line.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(path: &Path, local: PeerId) -> Result<Self, NodeError> {
        let file = File::create(path).map_err(|source| NodeError::Io {
            context: format!("creating observation log {}", path.display()),
            source,
        })?;
        let o = Self {
            out: Mutex::new(BufWriter::new(file)),
        };
        o.write(&Observation::Node {
            peer: local.to_string(),
            t: crate::chain_service::now_ms(),
        });
        Ok(o)
    }

    /// Records an update this node signed.
    pub fn own(&self, id: MsgId) {
        self.write(&Observation::Own {
            id: hex::encode(id.as_bytes()),
            t: crate::chain_service::now_ms(),
        });
    }

    /// Records the first gossip copy of an update, relayed by `from`.
    pub fn gossip(&self, id: &[u8; 32], from: PeerId) {
        self.write(&Observation::Gossip {
            id: hex::encode(id),
            from: from.to_string(),
            t: crate::chain_service::now_ms(),
        });
    }

    /// Records an update `from` passed on its stem.
    pub fn stem(&self, id: MsgId, from: PeerId) {
        self.write(&Observation::Stem {
            id: hex::encode(id.as_bytes()),
            from: from.to_string(),
            t: crate::chain_service::now_ms(),
        });
    }

    fn write(&self, o: &Observation) {
        let Ok(mut line) = serde_json::to_vec(o) else {
            return;
        };
        line.push(b'\n');
        let mut out = self.out.lock().unwrap_or_else(PoisonError::into_inner);
        if let Err(e) = out.write_all(&line).and_then(|()| out.flush()) {
            warn!(error = %e, "observation log write failed");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_one_parseable_line_per_observation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("obs.jsonl");
        let me = PeerId::random();
        let peer = PeerId::random();
        let o = Observer::create(&path, me).unwrap();
        let id = MsgId::from_bytes([7; 32]);
        o.own(id);
        o.gossip(&[8; 32], peer);
        o.stem(id, peer);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<Observation> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 4);
        assert!(matches!(&lines[0], Observation::Node { peer: p, .. } if *p == me.to_string()));
        assert!(matches!(&lines[1], Observation::Own { id: i, .. } if *i == "07".repeat(32)));
        assert!(
            matches!(&lines[2], Observation::Gossip { id: i, from, .. } if *i == "08".repeat(32) && *from == peer.to_string())
        );
        assert!(matches!(&lines[3], Observation::Stem { from, .. } if *from == peer.to_string()));
    }
}
