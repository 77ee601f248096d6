//! The gossipsub configuration: content-addressed ids, anonymous messages, application
//! validation, sizes from genesis, and peer scores that punish Rejects.
//!
//! Authenticity. gossipsub 0.50 (libp2p 0.57) has one `MessageAuthenticity` per behaviour
//! and one `ValidationMode` for all topics; `Strict` requires every message to be signed by
//! its libp2p author. We publish updates anonymously (the pseudonym signature inside the
//! update authenticates it, and libp2p's own signature would hash the 300 KB payload again
//! and tie the update to the node's long-lived identity), so the behaviour is `Anonymous`
//! and the validation mode is `ValidationMode::Anonymous` for both topics: messages that
//! carry a source, sequence number or signature are dropped. Blocks need no author either:
//! proof of work and full validation authenticate a block, whoever relays it. What a
//! libp2p signature would have given (the origin peer) is not used by any rule; scoring
//! uses the propagation source, which gossipsub always knows.

use std::{collections::HashMap, net::IpAddr, time::Duration};

use libp2p::gossipsub::{
    self, ConfigBuilder, Message, MessageId, PeerScoreParams, PeerScoreThresholds,
    TopicScoreParams, ValidationMode,
};
use sha2::{Digest, Sha256};

use super::{
    config::NetworkConfig,
    topics::{ChainNames, TopicKind},
};
use crate::NodeError;

/// Protocol framing a gossip message adds around its payload (topic name, protobuf tags).
const MESSAGE_OVERHEAD: usize = 1024;
/// Room in one RPC frame for control messages travelling with the largest payload.
const FRAME_OVERHEAD: usize = 64 * 1024;
/// Message cache length in heartbeats: the validation window.
const HISTORY_LENGTH: usize = 12;

/// `MsgId` of a gossip payload: sha256 of the data (DESIGN.md §4), so that duplicates are
/// recognised by content whatever peer relays them.
pub fn message_id(data: &[u8]) -> [u8; 32] {
    Sha256::digest(data).into()
}

/// Builds the behaviour: anonymous authenticity, scores on both topics.
pub(crate) fn behaviour(
    config: &NetworkConfig,
    names: &ChainNames,
) -> Result<gossipsub::Behaviour, NodeError> {
    let gossip_config = gossip_config(config, names)?;
    let mut behaviour =
        gossipsub::Behaviour::new(gossipsub::MessageAuthenticity::Anonymous, gossip_config)
            .map_err(|e| NodeError::Behaviour(e.to_owned()))?;
    let (params, thresholds) = score_params(config, names);
    behaviour
        .with_peer_score(params, thresholds)
        .map_err(NodeError::Behaviour)?;
    for kind in TopicKind::ALL {
        behaviour
            .subscribe(names.topic(kind))
            .map_err(|e| NodeError::Behaviour(format!("subscribe: {e}")))?;
    }
    Ok(behaviour)
}

fn gossip_config(
    config: &NetworkConfig,
    names: &ChainNames,
) -> Result<gossipsub::Config, NodeError> {
    let limits = config.gossip_limits;
    let largest = limits.max_update_bytes.max(limits.max_block_bytes);
    let heartbeat = config.heartbeat;
    let mut builder = ConfigBuilder::default();
    builder
        .validation_mode(ValidationMode::Anonymous)
        .validate_messages()
        .message_id_fn(|m: &Message| MessageId::new(&message_id(&m.data)))
        // The whole RPC frame: the largest payload plus control traffic.
        .max_transmit_size(largest + MESSAGE_OVERHEAD + FRAME_OVERHEAD)
        .max_transmit_size_for_topic(
            limits.max_update_bytes + MESSAGE_OVERHEAD,
            names.topic(TopicKind::Updates).hash(),
        )
        .max_transmit_size_for_topic(
            limits.max_block_bytes + MESSAGE_OVERHEAD,
            names.topic(TopicKind::Blocks).hash(),
        )
        .heartbeat_interval(heartbeat)
        .history_length(HISTORY_LENGTH)
        .history_gossip(3)
        // A 300 KB update to a dozen peers takes a while on a busy link; the defaults drop
        // forwards not sent within 1 s.
        .publish_queue_duration(Duration::from_secs(20))
        .forward_queue_duration(Duration::from_secs(10))
        // Remember ids well past the validation window so late duplicates die.
        .duplicate_cache_time(Duration::from_secs(120))
        // Ask not to be sent copies of large messages we already have.
        .idontwant_message_size_threshold(16 * 1024);
    builder
        .build()
        .map_err(|e| NodeError::Behaviour(format!("gossipsub config: {e}")))
}

fn topic_score(weight: f64) -> TopicScoreParams {
    TopicScoreParams {
        topic_weight: 1.0,
        // Small positive credit for time in mesh and first deliveries; capped so an honest
        // peer's credit never hides more than a few Rejects.
        time_in_mesh_weight: 0.01,
        time_in_mesh_quantum: Duration::from_secs(1),
        time_in_mesh_cap: 100.0,
        first_message_deliveries_weight: 0.5,
        first_message_deliveries_decay: 0.5,
        first_message_deliveries_cap: 10.0,
        // Block and update traffic is bursty and rare (once per round), so quiet mesh peers
        // are not penalised.
        mesh_message_deliveries_weight: 0.0,
        mesh_failure_penalty_weight: 0.0,
        invalid_message_deliveries_weight: weight,
        invalid_message_deliveries_decay: 0.9,
        ..TopicScoreParams::default()
    }
}

fn score_params(
    config: &NetworkConfig,
    names: &ChainNames,
) -> (PeerScoreParams, PeerScoreThresholds) {
    let weight = config.score.invalid_message_weight;
    let topics: HashMap<_, _> = TopicKind::ALL
        .iter()
        .map(|k| (names.topic(*k).hash(), topic_score(weight)))
        .collect();
    let params = PeerScoreParams {
        topics,
        topic_score_cap: 10.0,
        // Devnets run many nodes on one host; the colocation penalty is for the open net.
        ip_colocation_factor_whitelist: [IpAddr::from([127, 0, 0, 1])].into_iter().collect(),
        ..PeerScoreParams::default()
    };
    let graylist = config.score.disconnect_below.min(-80.0);
    let thresholds = PeerScoreThresholds {
        gossip_threshold: -40.0,
        publish_threshold: -80.0,
        graylist_threshold: graylist,
        ..PeerScoreThresholds::default()
    };
    (params, thresholds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_id_is_sha256_of_data() {
        let id = message_id(b"abc");
        assert_eq!(
            hex::encode(id),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn config_builds_with_limits() {
        let cfg = NetworkConfig::new(libp2p::identity::Keypair::generate_ed25519(), "ab");
        let names = ChainNames::new("ab").unwrap();
        let g = gossip_config(&cfg, &names).unwrap();
        let updates = names.topic(TopicKind::Updates).hash();
        assert_eq!(
            g.max_transmit_size_for_topic(&updates),
            cfg.gossip_limits.max_update_bytes + MESSAGE_OVERHEAD
        );
        assert!(g.validate_messages());
        assert!(matches!(g.validation_mode(), ValidationMode::Anonymous));
        assert!(behaviour(&cfg, &names).is_ok());
    }
}
