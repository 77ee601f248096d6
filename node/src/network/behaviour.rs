//! The composed libp2p behaviour: gossip for updates and blocks, request-response for
//! sync, identify, Kademlia peer discovery, optional mDNS, a block list the node (and tests) use to shut peers
//! out, and connection caps (per peer, per IP, in total).

use libp2p::{
    allow_block_list::{self, BlockedPeers},
    connection_limits::{self, ConnectionLimits},
    identify, kad, mdns,
    request_response::{self, ProtocolSupport},
    swarm::{NetworkBehaviour, behaviour::toggle::Toggle},
};

use super::{
    codec::FrameCodec,
    config::{ConnectionCaps, NetworkConfig},
    gossip, gossip_guard, ip_limits,
    topics::ChainNames,
};
use crate::NodeError;

/// Identify protocol version: peers of other software are still identified, but this
/// string tells operators what a peer runs.
const IDENTIFY_PROTOCOL: &str = "/swarm-rl/id/1";

#[derive(NetworkBehaviour)]
pub(crate) struct Behaviour {
    /// First, so a blocked peer is refused before any other behaviour sees it.
    pub(crate) block_list: allow_block_list::Behaviour<BlockedPeers>,
    /// Before the protocols too: a connection over a cap never gets their state.
    pub(crate) ip_limits: ip_limits::Behaviour,
    pub(crate) limits: connection_limits::Behaviour,
    /// gossipsub, with re-opened inbound streams scored (`gossip_guard`).
    pub(crate) gossipsub: gossip_guard::Guarded,
    pub(crate) sync: request_response::Behaviour<FrameCodec>,
    pub(crate) identify: identify::Behaviour,
    /// Peer discovery beyond the bootstrap peers (DESIGN.md §4): a DHT of this chain's
    /// nodes, walked for random keys while the node has fewer peers than it wants. Off
    /// with `target_peers` 0 (kad would still bootstrap on its own whenever its routing
    /// table grows, and so connect the node to peers it was not given).
    pub(crate) kad: Toggle<kad::Behaviour<kad::store::MemoryStore>>,
    pub(crate) mdns: Toggle<mdns::tokio::Behaviour>,
}

impl Behaviour {
    pub(crate) fn new(config: &NetworkConfig, names: &ChainNames) -> Result<Self, NodeError> {
        let keypair = &config.keypair;
        let local = keypair.public().to_peer_id();
        let sync = request_response::Behaviour::with_codec(
            FrameCodec::new(config.frame_limits),
            [(names.sync_protocol().clone(), ProtocolSupport::Full)],
            request_response::Config::default().with_request_timeout(config.request_timeout),
        );
        let identify = identify::Behaviour::new(
            identify::Config::new(IDENTIFY_PROTOCOL.to_owned(), keypair.public())
                .with_agent_version(format!("swarm-node/{}", env!("CARGO_PKG_VERSION"))),
        );
        // Server mode from the start: kad would otherwise stay a client (answering no
        // queries) until an external address is confirmed, which loopback and LAN
        // devnets never get.
        let kad = (config.target_peers > 0).then(|| {
            let mut kad = kad::Behaviour::with_config(
                local,
                kad::store::MemoryStore::new(local),
                kad::Config::new(names.kad_protocol().clone()),
            );
            kad.set_mode(Some(kad::Mode::Server));
            kad
        });
        let mdns = if config.mdns {
            Some(
                mdns::tokio::Behaviour::new(mdns::Config::default(), local)
                    .map_err(|e| NodeError::Behaviour(format!("mdns: {e}")))?,
            )
        } else {
            None
        };
        Ok(Self {
            block_list: allow_block_list::Behaviour::default(),
            ip_limits: ip_limits::Behaviour::new(config.connections.max_incoming_per_ip),
            limits: connection_limits::Behaviour::new(limits(config.connections)),
            gossipsub: gossip_guard::Guarded::new(gossip::behaviour(config, names)?),
            sync,
            identify,
            kad: kad.into(),
            mdns: mdns.into(),
        })
    }
}

fn limits(caps: ConnectionCaps) -> ConnectionLimits {
    ConnectionLimits::default()
        .with_max_pending_incoming(Some(caps.max_pending_incoming))
        .with_max_established_incoming(Some(caps.max_established_incoming))
        .with_max_established(Some(caps.max_established_total))
        .with_max_established_per_peer(Some(caps.max_established_per_peer))
}
