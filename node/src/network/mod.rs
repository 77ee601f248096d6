//! The network layer: one task owns the libp2p Swarm ([`EventLoop`]); the node's other
//! tasks drive it through a cloneable [`NetworkClient`] and consume [`NetworkEvent`]s.
//!
//! ```text
//! NetworkClient --Command--> EventLoop (Swarm: gossipsub, sync req/resp, identify, mdns,
//!      ^         <--reply---     |       block list)
//!      |                         +--NetworkEvent--> application (chain service, mempool)
//!      +---- report_validation / respond / block ------------------------+
//! ```
//!
//! Payloads are opaque bytes here; the chain and sync layers give them meaning.

mod behaviour;
mod client;
mod codec;
mod config;
mod discovery;
mod event;
mod event_loop;
mod gossip;
mod gossip_guard;
mod ip_limits;
mod redial;
mod requests;
mod topics;

use std::time::Instant;

use libp2p::{SwarmBuilder, noise, tcp, yamux};
use tokio::sync::mpsc;

pub use client::{NetworkClient, PeerInfo};
pub use codec::FrameLimits;
pub use config::{ConnectionCaps, GossipLimits, NetworkConfig, ScoreConfig};
pub use event::{GossipMessage, NetworkEvent, Validation};
pub use event_loop::EventLoop;
pub use gossip::message_id;
pub use libp2p::{Multiaddr, PeerId, identity::Keypair, request_response::InboundRequestId};
pub use topics::{ChainNames, TopicKind};

use crate::NodeError;

/// Builds the swarm, starts listening, and returns the client handle, the event stream
/// and the event loop (spawn `event_loop.run()` on the runtime). Must be called inside a
/// tokio runtime. Bytes on the wire are counted into a registry nobody reads; the node
/// counts them into its metrics with [`new_metered`].
pub fn new(
    config: NetworkConfig,
) -> Result<(NetworkClient, mpsc::Receiver<NetworkEvent>, EventLoop), NodeError> {
    new_metered(config, &mut libp2p::metrics::Registry::default())
}

/// As [`new`], with libp2p's bandwidth transport registered in `registry`: bytes on the
/// wire by protocol and direction, `libp2p_bandwidth_bytes_total` at the registry's root.
pub fn new_metered(
    config: NetworkConfig,
    registry: &mut libp2p::metrics::Registry,
) -> Result<(NetworkClient, mpsc::Receiver<NetworkEvent>, EventLoop), NodeError> {
    let names = ChainNames::new(&config.chain_id)?;
    let behaviour = behaviour::Behaviour::new(&config, &names)?;
    let idle = config.idle_timeout;
    let mut swarm = SwarmBuilder::with_existing_identity(config.keypair)
        .with_tokio()
        .with_tcp(
            tcp::Config::default().nodelay(true),
            noise::Config::new,
            yamux::Config::default,
        )
        .map_err(|e| NodeError::Transport(e.to_string()))?
        .with_bandwidth_metrics(registry)
        .with_behaviour(|_| behaviour)
        .map_err(|e| NodeError::Behaviour(e.to_string()))?
        .with_swarm_config(|c| c.with_idle_connection_timeout(idle))
        .build();
    for addr in &config.listen {
        ensure_port_free(addr)?;
        swarm
            .listen_on(addr.clone())
            .map_err(|e| NodeError::Listen {
                addr: addr.to_string(),
                reason: e.to_string(),
            })?;
    }
    for addr in &config.announce {
        swarm.add_external_address(addr.clone());
    }
    let capacity = config.channel_capacity.max(1);
    let (command_tx, command_rx) = mpsc::channel(capacity);
    let (event_tx, event_rx) = mpsc::channel(capacity);
    let client = NetworkClient::new(*swarm.local_peer_id(), command_tx);
    let redial = redial::Redialer::new(
        &config.bootstrap,
        config.redial_initial,
        config.redial_max,
        Instant::now(),
    );
    let event_loop = EventLoop::new(
        swarm,
        event_loop::Parts {
            names,
            commands: command_rx,
            events: event_tx,
            outbox_cap: capacity,
            redial,
            discovery: discovery::Discovery::new(config.target_peers, Instant::now()),
            gossip_limits: config.gossip_limits,
            frame_limits: config.frame_limits,
            score: config.score,
        },
    );
    Ok((client, event_rx, event_loop))
}

/// Fails if an explicit TCP port is already taken. libp2p binds listeners with
/// `SO_REUSEPORT`, so a second node on a busy port would otherwise start and silently
/// share the port with the first; a plain bind (without the option) detects it.
fn ensure_port_free(addr: &Multiaddr) -> Result<(), NodeError> {
    use libp2p::multiaddr::Protocol;
    let mut ip = None;
    let mut port = None;
    for protocol in addr.iter() {
        match protocol {
            Protocol::Ip4(v4) => ip = Some(std::net::IpAddr::V4(v4)),
            Protocol::Ip6(v6) => ip = Some(std::net::IpAddr::V6(v6)),
            Protocol::Tcp(p) => port = Some(p),
            _ => {}
        }
    }
    match (ip, port) {
        (Some(ip), Some(port)) if port != 0 => std::net::TcpListener::bind((ip, port))
            .map(drop)
            .map_err(|e| NodeError::Listen {
                addr: addr.to_string(),
                reason: e.to_string(),
            }),
        _ => Ok(()),
    }
}
