//! Gossip topic and protocol names, derived from the chain id so that nodes on different
//! chains never share a mesh or a sync stream.

use libp2p::{StreamProtocol, gossipsub::IdentTopic};

use crate::NodeError;

/// The two gossip topics of a chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TopicKind {
    /// Signed model updates (`/swarm-rl/<chain-id>/updates`).
    Updates,
    /// Compact blocks (`/swarm-rl/<chain-id>/blocks`).
    Blocks,
}

impl TopicKind {
    /// Both topics, in a fixed order.
    pub const ALL: [Self; 2] = [Self::Updates, Self::Blocks];

    fn suffix(self) -> &'static str {
        match self {
            Self::Updates => "updates",
            Self::Blocks => "blocks",
        }
    }
}

/// Names of everything a chain id scopes: topics, the sync protocol and the DHT.
#[derive(Debug, Clone)]
pub struct ChainNames {
    chain_id: String,
    updates: IdentTopic,
    blocks: IdentTopic,
    sync: StreamProtocol,
    kad: StreamProtocol,
}

impl ChainNames {
    /// Builds the names for `chain_id`, which must be a non-empty lowercase hex string
    /// (the genesis hash); anything else would silently split the network.
    pub fn new(chain_id: &str) -> Result<Self, NodeError> {
        let valid = !chain_id.is_empty()
            && chain_id
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
        if !valid {
            return Err(NodeError::ChainId {
                got: chain_id.to_owned(),
                expected: "a non-empty lowercase hex string",
            });
        }
        let topic =
            |kind: TopicKind| IdentTopic::new(format!("/swarm-rl/{chain_id}/{}", kind.suffix()));
        let protocol = |name: &str| {
            StreamProtocol::try_from_owned(format!("/swarm-rl/{chain_id}/{name}")).map_err(|_| {
                NodeError::ChainId {
                    got: chain_id.to_owned(),
                    expected: "a chain id that forms a valid protocol name",
                }
            })
        };
        Ok(Self {
            chain_id: chain_id.to_owned(),
            updates: topic(TopicKind::Updates),
            blocks: topic(TopicKind::Blocks),
            sync: protocol("sync/2")?,
            kad: protocol("kad/1")?,
        })
    }

    /// The chain id these names were built from.
    pub fn chain_id(&self) -> &str {
        &self.chain_id
    }

    /// The gossipsub topic for `kind`.
    pub fn topic(&self, kind: TopicKind) -> &IdentTopic {
        match kind {
            TopicKind::Updates => &self.updates,
            TopicKind::Blocks => &self.blocks,
        }
    }

    /// Which of our topics a received message's topic hash is, if any.
    pub fn kind_of(&self, hash: &libp2p::gossipsub::TopicHash) -> Option<TopicKind> {
        TopicKind::ALL
            .into_iter()
            .find(|k| self.topic(*k).hash() == *hash)
    }

    /// The request-response protocol for sync: `/swarm-rl/<chain-id>/sync/2` (2: the
    /// status carries the prune anchor, and states can be asked for).
    pub fn sync_protocol(&self) -> &StreamProtocol {
        &self.sync
    }

    /// The Kademlia protocol: `/swarm-rl/<chain-id>/kad/1`, so each chain's nodes form a
    /// DHT of their own and a lookup only ever returns peers of this chain.
    pub fn kad_protocol(&self) -> &StreamProtocol {
        &self.kad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_chain_id() {
        let names = ChainNames::new("00ab").unwrap();
        assert_eq!(
            names.topic(TopicKind::Updates).to_string(),
            "/swarm-rl/00ab/updates"
        );
        assert_eq!(
            names.topic(TopicKind::Blocks).to_string(),
            "/swarm-rl/00ab/blocks"
        );
        assert_eq!(names.sync_protocol().as_ref(), "/swarm-rl/00ab/sync/2");
        assert_eq!(names.kad_protocol().as_ref(), "/swarm-rl/00ab/kad/1");
        let hash = names.topic(TopicKind::Blocks).hash();
        assert_eq!(names.kind_of(&hash), Some(TopicKind::Blocks));
    }

    #[test]
    fn rejects_non_hex_chain_ids() {
        for bad in ["", "00AB", "xyz", "00 ab", "ab/cd"] {
            assert!(
                matches!(ChainNames::new(bad), Err(NodeError::ChainId { .. })),
                "{bad}"
            );
        }
    }
}
