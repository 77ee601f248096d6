//! What the network needs to start: identity, addresses, limits and timings. Built by the
//! binary from the command line and genesis, or by tests directly.

use std::time::Duration;

use libp2p::{Multiaddr, identity::Keypair};

use super::codec::FrameLimits;

/// Size limits of gossip payloads, from the genesis limits. Every node on a chain must use
/// the same values: a message over a receiver's limit silently vanishes there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GossipLimits {
    /// Largest encoded update message.
    pub max_update_bytes: usize,
    /// Largest encoded compact block (header + ordered MsgIds).
    pub max_block_bytes: usize,
}

impl Default for GossipLimits {
    /// Room for a default-size update (~300 KB) with margin, and a compact block of a few
    /// thousand MsgIds.
    fn default() -> Self {
        Self {
            max_update_bytes: 1024 * 1024,
            max_block_bytes: 256 * 1024,
        }
    }
}

/// Peer-scoring knobs: how quickly repeated Rejects cut a peer off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreConfig {
    /// Penalty weight per invalid message (squared counter, so it accelerates).
    pub invalid_message_weight: f64,
    /// Score below which a peer is disconnected and blocked for `ban_duration`.
    pub disconnect_below: f64,
    /// How long a peer disconnected for its score stays blocked.
    pub ban_duration: Duration,
}

impl Default for ScoreConfig {
    /// One Reject costs 10, two 40, three 90, four 160: four bad messages in quick
    /// succession (the counter decays by 10 % a second) disconnect a peer.
    fn default() -> Self {
        Self {
            invalid_message_weight: -10.0,
            disconnect_below: -100.0,
            ban_duration: Duration::from_secs(600),
        }
    }
}

/// Caps on connections, so a peer (or a host with many fresh peer ids) cannot hold more
/// than its share of the node's sockets, memory and per-connection protocol state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionCaps {
    /// Inbound connections still in their handshake.
    pub max_pending_incoming: u32,
    /// Established inbound connections.
    pub max_established_incoming: u32,
    /// Established connections, inbound and outbound.
    pub max_established_total: u32,
    /// Established connections with one peer id (two: a simultaneous dial both ways).
    pub max_established_per_peer: u32,
    /// Inbound connections (pending and established) from one IP address; loopback
    /// included, so this must leave room for a local devnet's nodes.
    pub max_incoming_per_ip: u32,
}

impl Default for ConnectionCaps {
    /// Room for an 8-node devnet on one host (7 inbound from loopback each) with margin,
    /// and for dozens of peers on the open network.
    fn default() -> Self {
        Self {
            max_pending_incoming: 32,
            max_established_incoming: 64,
            max_established_total: 96,
            max_established_per_peer: 2,
            max_incoming_per_ip: 16,
        }
    }
}

/// Configuration of the network layer.
#[derive(Debug, Clone)]
pub struct NetworkConfig {
    /// The node's libp2p identity (not a worker pseudonym: those are per round).
    pub keypair: Keypair,
    /// Hex chain id (the genesis hash); scopes topics and the sync protocol.
    pub chain_id: String,
    /// Addresses to listen on, e.g. `/ip4/127.0.0.1/tcp/0`.
    pub listen: Vec<Multiaddr>,
    /// Addresses announced as this node's (`--announce`): swarm external addresses, so
    /// identify and Kademlia hand them to peers.
    pub announce: Vec<Multiaddr>,
    /// Bootstrap peers: dialled at start and redialled with exponential backoff whenever
    /// the connection is lost.
    pub bootstrap: Vec<Multiaddr>,
    /// LAN discovery via mDNS (off on devnets and in tests, which dial explicit addresses).
    pub mdns: bool,
    /// Peers the node looks for: below this many connections it walks the DHT every
    /// second and dials what it finds (Kademlia), at or above it every 30 s. 0: no
    /// Kademlia at all, so the node holds only the connections it dials or is dialled
    /// (the tests' raw peers, whose topology is part of what they test).
    pub target_peers: usize,
    /// Gossip payload limits.
    pub gossip_limits: GossipLimits,
    /// Sync frame limits.
    pub frame_limits: FrameLimits,
    /// Gossipsub heartbeat; the message cache spans 12 heartbeats, which bounds how long
    /// the application may take to validate a message before it can no longer forward it.
    pub heartbeat: Duration,
    /// Timeout of one sync request (also how long the application has to answer an
    /// inbound one).
    pub request_timeout: Duration,
    /// Connections with no active stream close after this long.
    pub idle_timeout: Duration,
    /// First redial delay for a lost bootstrap peer; doubles per failure up to
    /// `redial_max`.
    pub redial_initial: Duration,
    /// Cap of the redial delay.
    pub redial_max: Duration,
    /// Peer scoring.
    pub score: ScoreConfig,
    /// Connection caps.
    pub connections: ConnectionCaps,
    /// Capacity of the command and event channels.
    pub channel_capacity: usize,
}

impl NetworkConfig {
    /// Defaults for a chain: listen on all interfaces at a random port, no peers, mDNS on.
    pub fn new(keypair: Keypair, chain_id: impl Into<String>) -> Self {
        Self {
            keypair,
            chain_id: chain_id.into(),
            listen: vec![
                Multiaddr::empty()
                    .with(libp2p::multiaddr::Protocol::Ip4([0, 0, 0, 0].into()))
                    .with(libp2p::multiaddr::Protocol::Tcp(0)),
            ],
            announce: Vec::new(),
            bootstrap: Vec::new(),
            mdns: true,
            target_peers: 8,
            gossip_limits: GossipLimits::default(),
            frame_limits: FrameLimits::default(),
            heartbeat: Duration::from_millis(700),
            request_timeout: Duration::from_secs(20),
            idle_timeout: Duration::from_secs(300),
            redial_initial: Duration::from_secs(1),
            redial_max: Duration::from_secs(60),
            score: ScoreConfig::default(),
            connections: ConnectionCaps::default(),
            channel_capacity: 1024,
        }
    }
}
