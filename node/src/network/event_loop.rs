//! The one task that owns the libp2p `Swarm`. It turns [`Command`]s from the
//! [`NetworkClient`](super::NetworkClient) into swarm calls, and swarm events into
//! [`NetworkEvent`]s for the application, holding the per-request state (reply channels,
//! response channels) that must not leave the task.
//!
//! Events are queued in a bounded outbox and handed to the application channel as it has
//! room, so the loop never blocks on a slow consumer (which may itself be waiting on a
//! command reply). When the outbox is full, gossip is reported `Ignore` and dropped and
//! inbound requests are left unanswered; connection events are always kept.

use std::{
    collections::{HashMap, VecDeque},
    time::{Duration, Instant},
};

use libp2p::{
    Multiaddr, PeerId, Swarm,
    futures::StreamExt,
    gossipsub::{self, MessageAcceptance, MessageId},
    identify, kad, mdns,
    request_response::InboundRequestId,
    swarm::{
        SwarmEvent,
        dial_opts::{DialOpts, PeerCondition},
    },
};
use tokio::sync::mpsc;
use tracing::{debug, info, warn};

use super::{
    behaviour::{Behaviour, BehaviourEvent},
    client::{Command, PeerInfo},
    codec::FrameLimits,
    config::{GossipLimits, ScoreConfig},
    discovery::Discovery,
    event::{GossipMessage, NetworkEvent, Validation},
    redial::Redialer,
    requests::Requests,
    topics::{ChainNames, TopicKind},
};
use crate::NodeError;

/// How often redials and ban expiries are checked.
const TICK: Duration = Duration::from_millis(100);

/// Owner of the Swarm; run it with [`EventLoop::run`] on its own task.
pub struct EventLoop {
    swarm: Swarm<Behaviour>,
    names: ChainNames,
    commands: mpsc::Receiver<Command>,
    events: mpsc::Sender<NetworkEvent>,
    events_open: bool,
    outbox: VecDeque<NetworkEvent>,
    outbox_cap: usize,
    peers: HashMap<PeerId, PeerInfo>,
    listen_addrs: Vec<Multiaddr>,
    requests: Requests,
    redial: Redialer,
    discovery: Discovery,
    bans: HashMap<PeerId, Instant>,
    gossip_limits: GossipLimits,
    frame_limits: FrameLimits,
    score: ScoreConfig,
}

impl std::fmt::Debug for EventLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EventLoop")
            .field("local", self.swarm.local_peer_id())
            .field("chain_id", &self.names.chain_id())
            .field("peers", &self.peers.len())
            .finish_non_exhaustive()
    }
}

/// Everything [`EventLoop::new`] needs besides the swarm.
pub(crate) struct Parts {
    pub(crate) names: ChainNames,
    pub(crate) commands: mpsc::Receiver<Command>,
    pub(crate) events: mpsc::Sender<NetworkEvent>,
    pub(crate) outbox_cap: usize,
    pub(crate) redial: Redialer,
    pub(crate) discovery: Discovery,
    pub(crate) gossip_limits: GossipLimits,
    pub(crate) frame_limits: FrameLimits,
    pub(crate) score: ScoreConfig,
}

impl EventLoop {
    pub(crate) fn new(swarm: Swarm<Behaviour>, parts: Parts) -> Self {
        Self {
            swarm,
            names: parts.names,
            commands: parts.commands,
            events: parts.events,
            events_open: true,
            outbox: VecDeque::new(),
            outbox_cap: parts.outbox_cap.max(1),
            peers: HashMap::new(),
            listen_addrs: Vec::new(),
            requests: Requests::default(),
            redial: parts.redial,
            discovery: parts.discovery,
            bans: HashMap::new(),
            gossip_limits: parts.gossip_limits,
            frame_limits: parts.frame_limits,
            score: parts.score,
        }
    }

    /// Drives the network until every [`NetworkClient`](super::NetworkClient) is dropped.
    pub async fn run(mut self) {
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        // A local handle: a permit borrows its sender, and must not borrow `self`.
        let events = self.events.clone();
        loop {
            tokio::select! {
                event = self.swarm.select_next_some() => self.on_swarm_event(event),
                command = self.commands.recv() => match command {
                    Some(command) => self.on_command(command),
                    None => break,
                },
                permit = events.reserve(), if self.events_open && !self.outbox.is_empty() => {
                    match permit {
                        Ok(permit) => {
                            if let Some(event) = self.outbox.pop_front() {
                                permit.send(event);
                            }
                        }
                        Err(_) => {
                            debug!("event receiver dropped; events are discarded from now on");
                            self.events_open = false;
                            self.outbox.clear();
                        }
                    }
                }
                _ = tick.tick() => self.on_tick(),
            }
        }
        debug!("network event loop stopped");
    }

    fn emit(&mut self, event: NetworkEvent) {
        if self.events_open {
            self.outbox.push_back(event);
        }
    }

    fn outbox_full(&self) -> bool {
        !self.events_open || self.outbox.len() >= self.outbox_cap
    }

    fn on_tick(&mut self) {
        self.ban_low_scores();
        let now = Instant::now();
        let swarm = &self.swarm;
        let dials = self.redial.due(now, |p| swarm.is_connected(p));
        for opts in dials {
            let id = opts.connection_id();
            if let Err(e) = self.swarm.dial(opts) {
                debug!(error = %e, "bootstrap dial did not start");
                self.redial.dial_failed(id, now);
            }
        }
        if self.discovery.walk_due(now, self.peers.len()) {
            // A lookup of a random key visits peers all over the key space; what it
            // finds comes back as `GetClosestPeers` (no known peer yet: nothing to walk).
            if let Some(kad) = self.swarm.behaviour_mut().kad.as_mut() {
                kad.get_closest_peers(PeerId::random());
            }
        }
        let expired: Vec<PeerId> = self
            .bans
            .iter()
            .filter(|(_, until)| **until <= now)
            .map(|(p, _)| *p)
            .collect();
        for peer in expired {
            self.bans.remove(&peer);
            self.swarm.behaviour_mut().block_list.unblock_peer(peer);
            info!(%peer, "ban expired");
        }
    }

    fn on_command(&mut self, command: Command) {
        match command {
            Command::Publish { topic, data, reply } => {
                let _ = reply.send(self.publish(topic, data));
            }
            Command::ReportValidation {
                id,
                source,
                result,
                reply,
            } => {
                let _ = reply.send(self.report(id, source, result));
            }
            Command::Request { peer, data, reply } => {
                let max = self.frame_limits.max_request_bytes;
                if data.len() > max {
                    let _ = reply.send(Err(NodeError::TooLarge {
                        what: "request",
                        got: data.len(),
                        expected: max,
                    }));
                    return;
                }
                let id = self.swarm.behaviour_mut().sync.send_request(&peer, data);
                self.requests.sent(id, reply);
            }
            Command::Respond { id, data, reply } => {
                let _ = reply.send(self.respond(id, data));
            }
            Command::Dial { addr, reply } => {
                let result = self.swarm.dial(addr.clone()).map_err(|e| NodeError::Dial {
                    addr: addr.to_string(),
                    reason: e.to_string(),
                });
                let _ = reply.send(result);
            }
            Command::Disconnect { peer, reply } => {
                let _ = reply.send(self.swarm.disconnect_peer_id(peer).is_ok());
            }
            Command::Block { peer, reply } => {
                let _ = reply.send(self.swarm.behaviour_mut().block_list.block_peer(peer));
            }
            Command::Unblock { peer, reply } => {
                self.bans.remove(&peer);
                let _ = reply.send(self.swarm.behaviour_mut().block_list.unblock_peer(peer));
            }
            Command::Peers { reply } => {
                let gossipsub = &self.swarm.behaviour().gossipsub;
                let peers = self
                    .peers
                    .values()
                    .map(|p| PeerInfo {
                        score: gossipsub.peer_score(&p.peer),
                        ..p.clone()
                    })
                    .collect();
                let _ = reply.send(peers);
            }
            Command::MeshPeers { topic, reply } => {
                let hash = self.names.topic(topic).hash();
                let mesh = self
                    .swarm
                    .behaviour()
                    .gossipsub
                    .mesh_peers(&hash)
                    .copied()
                    .collect();
                let _ = reply.send(mesh);
            }
            Command::ListenAddrs { reply } => {
                let _ = reply.send(self.listen_addrs.clone());
            }
        }
    }

    fn publish(&mut self, topic: TopicKind, data: Vec<u8>) -> Result<[u8; 32], NodeError> {
        let max = match topic {
            TopicKind::Updates => self.gossip_limits.max_update_bytes,
            TopicKind::Blocks => self.gossip_limits.max_block_bytes,
        };
        if data.len() > max {
            return Err(NodeError::TooLarge {
                what: "gossip message",
                got: data.len(),
                expected: max,
            });
        }
        let hash = self.names.topic(topic).hash();
        let id = self
            .swarm
            .behaviour_mut()
            .gossipsub
            .publish(hash, data)
            .map_err(|e| NodeError::Publish(e.to_string()))?;
        id_bytes(&id).ok_or_else(|| NodeError::Publish("message id is not 32 bytes".to_owned()))
    }

    /// Reports a verdict; after a Reject, a relaying peer whose score fell below the floor
    /// is disconnected and blocked for the ban duration.
    fn report(&mut self, id: [u8; 32], source: PeerId, result: Validation) -> bool {
        let acceptance = match result {
            Validation::Accept => MessageAcceptance::Accept,
            Validation::Reject => MessageAcceptance::Reject,
            Validation::Ignore => MessageAcceptance::Ignore,
        };
        let gossipsub = &mut self.swarm.behaviour_mut().gossipsub;
        let found =
            gossipsub.report_message_validation_result(&MessageId::new(&id), &source, acceptance);
        if result == Validation::Reject
            && let Some(score) = gossipsub.peer_score(&source)
            && score < self.score.disconnect_below
        {
            self.ban(source, score);
        }
        found
    }

    /// Disconnects `peer` and blocks it for the ban duration.
    fn ban(&mut self, peer: PeerId, score: f64) {
        warn!(%peer, score, "peer score below the floor; banning");
        self.swarm.behaviour_mut().block_list.block_peer(peer);
        self.bans
            .insert(peer, Instant::now() + self.score.ban_duration);
        self.emit(NetworkEvent::PeerBanned { peer, score });
    }

    /// Bans every connected peer whose score is below the floor, whatever lowered it:
    /// besides the application's Rejects (checked in `report`), gossipsub penalises on its
    /// own what never reaches the application (a message over its topic's size limit, one
    /// carrying a source or signature in anonymous mode), and a peer sending only those
    /// must not stay connected.
    fn ban_low_scores(&mut self) {
        let floor = self.score.disconnect_below;
        let gossipsub = &self.swarm.behaviour().gossipsub;
        let low: Vec<(PeerId, f64)> = self
            .peers
            .keys()
            .filter(|p| !self.bans.contains_key(*p))
            .filter_map(|p| {
                gossipsub
                    .peer_score(p)
                    .filter(|s| *s < floor)
                    .map(|s| (*p, s))
            })
            .collect();
        for (peer, score) in low {
            self.ban(peer, score);
        }
    }

    fn respond(&mut self, id: InboundRequestId, data: Vec<u8>) -> Result<(), NodeError> {
        let channel = self
            .requests
            .take_inbound(id)
            .ok_or_else(|| NodeError::UnknownRequest(id.to_string()))?;
        let max = self.frame_limits.max_response_bytes;
        if data.len() > max {
            // Keep the channel: the application may still answer with something smaller.
            self.requests.restore_inbound(id, channel);
            return Err(NodeError::TooLarge {
                what: "response",
                got: data.len(),
                expected: max,
            });
        }
        self.swarm
            .behaviour_mut()
            .sync
            .send_response(channel, data)
            .map_err(|_| NodeError::UnknownRequest(id.to_string()))
    }

    fn on_swarm_event(&mut self, event: SwarmEvent<BehaviourEvent>) {
        let now = Instant::now();
        match event {
            SwarmEvent::Behaviour(BehaviourEvent::Gossipsub(event)) => self.on_gossip(event),
            SwarmEvent::Behaviour(BehaviourEvent::Sync(event)) => {
                let room = !self.outbox_full();
                if let Some(event) = self.requests.on_event(event, room) {
                    self.emit(event);
                }
            }
            SwarmEvent::Behaviour(BehaviourEvent::Identify(event)) => self.on_identify(event),
            SwarmEvent::Behaviour(BehaviourEvent::Mdns(event)) => self.on_mdns(event),
            SwarmEvent::Behaviour(BehaviourEvent::Kad(event)) => self.on_kad(event),
            SwarmEvent::Behaviour(
                BehaviourEvent::BlockList(never)
                | BehaviourEvent::IpLimits(never)
                | BehaviourEvent::Limits(never),
            ) => match never {},
            SwarmEvent::NewListenAddr { address, .. } => {
                info!(%address, "listening");
                self.listen_addrs.push(address.clone());
                self.emit(NetworkEvent::Listening { address });
            }
            SwarmEvent::ExpiredListenAddr { address, .. } => {
                self.listen_addrs.retain(|a| *a != address);
            }
            SwarmEvent::ConnectionEstablished {
                peer_id,
                connection_id,
                endpoint,
                num_established,
                ..
            } => {
                self.redial.established(connection_id, peer_id, now);
                let address = endpoint.get_remote_address().clone();
                if num_established.get() == 1 {
                    info!(peer = %peer_id, %address, "peer connected");
                    let outbound = endpoint.is_dialer();
                    self.peers.insert(
                        peer_id,
                        PeerInfo {
                            peer: peer_id,
                            addresses: vec![address.clone()],
                            outbound,
                            score: None,
                        },
                    );
                    self.emit(NetworkEvent::PeerConnected {
                        peer: peer_id,
                        address,
                        outbound,
                    });
                } else if let Some(info) = self.peers.get_mut(&peer_id) {
                    info.addresses.push(address);
                }
            }
            SwarmEvent::ConnectionClosed {
                peer_id,
                endpoint,
                num_established,
                cause,
                ..
            } => {
                if num_established == 0 {
                    info!(peer = %peer_id, cause = ?cause.map(|c| c.to_string()), "peer disconnected");
                    self.peers.remove(&peer_id);
                    self.redial.disconnected(peer_id, now);
                    self.emit(NetworkEvent::PeerDisconnected { peer: peer_id });
                } else if let Some(info) = self.peers.get_mut(&peer_id) {
                    let address = endpoint.get_remote_address();
                    if let Some(i) = info.addresses.iter().position(|a| a == address) {
                        info.addresses.swap_remove(i);
                    }
                }
            }
            SwarmEvent::OutgoingConnectionError {
                connection_id,
                peer_id,
                error,
            } => {
                debug!(peer = ?peer_id, %error, "dial failed");
                self.redial.dial_failed(connection_id, now);
            }
            SwarmEvent::IncomingConnectionError {
                send_back_addr,
                error,
                ..
            } => {
                debug!(%send_back_addr, %error, "incoming connection failed");
            }
            _ => {}
        }
    }

    fn on_gossip(&mut self, event: gossipsub::Event) {
        match event {
            gossipsub::Event::Message {
                propagation_source,
                message_id,
                message,
            } => {
                let topic = self.names.kind_of(&message.topic);
                let id = id_bytes(&message_id);
                match (topic, id) {
                    (Some(topic), Some(id)) if !self.outbox_full() => {
                        self.emit(NetworkEvent::Gossip(GossipMessage {
                            topic,
                            id,
                            source: propagation_source,
                            data: message.data,
                        }));
                    }
                    _ => {
                        if self.events_open {
                            warn!(%message_id, "application is behind; gossip message ignored");
                        }
                        self.swarm
                            .behaviour_mut()
                            .gossipsub
                            .report_message_validation_result(
                                &message_id,
                                &propagation_source,
                                MessageAcceptance::Ignore,
                            );
                    }
                }
            }
            gossipsub::Event::SlowPeer {
                peer_id,
                failed_messages,
            } => {
                warn!(peer = %peer_id, ?failed_messages, "peer is slow to take gossip");
            }
            other => debug!(event = ?other, "gossipsub"),
        }
    }

    fn on_identify(&mut self, event: identify::Event) {
        if let identify::Event::Received { peer_id, info, .. } = event {
            debug!(peer = %peer_id, agent = %info.agent_version, "identified");
            let in_dht = info.protocols.contains(self.names.kad_protocol());
            // Lets request-response and redials reach the peer by id later, and puts a
            // node of this chain into the DHT's routing table.
            for addr in info.listen_addrs {
                if in_dht && let Some(kad) = self.swarm.behaviour_mut().kad.as_mut() {
                    kad.add_address(&peer_id, addr.clone());
                }
                self.swarm.add_peer_address(peer_id, addr);
            }
        }
    }

    fn on_kad(&mut self, event: kad::Event) {
        match event {
            kad::Event::RoutingUpdated {
                peer, addresses, ..
            } => self.discovered(peer, addresses.into_vec()),
            kad::Event::OutboundQueryProgressed {
                result: kad::QueryResult::GetClosestPeers(Ok(found)),
                ..
            } => {
                for p in found.peers {
                    self.discovered(p.peer_id, p.addrs);
                }
            }
            other => debug!(event = ?other, "kad"),
        }
    }

    /// A peer the DHT knows: dialled while the node has fewer peers than it wants.
    fn discovered(&mut self, peer: PeerId, addrs: Vec<Multiaddr>) {
        if peer == *self.swarm.local_peer_id()
            || addrs.is_empty()
            || self.swarm.is_connected(&peer)
            || self.bans.contains_key(&peer)
            || !self.discovery.wants_peers(self.peers.len())
        {
            return;
        }
        debug!(%peer, "dht discovered");
        let opts = DialOpts::peer_id(peer)
            .addresses(addrs)
            .condition(PeerCondition::DisconnectedAndNotDialing)
            .build();
        if let Err(e) = self.swarm.dial(opts) {
            debug!(%peer, error = %e, "dht dial did not start");
        }
    }

    fn on_mdns(&mut self, event: mdns::Event) {
        if let mdns::Event::Discovered(found) = event {
            for (peer, addr) in found {
                if self.swarm.is_connected(&peer) || self.bans.contains_key(&peer) {
                    continue;
                }
                debug!(%peer, %addr, "mdns discovered");
                let opts = DialOpts::peer_id(peer)
                    .addresses(vec![addr])
                    .condition(PeerCondition::DisconnectedAndNotDialing)
                    .build();
                if let Err(e) = self.swarm.dial(opts) {
                    debug!(%peer, error = %e, "mdns dial did not start");
                }
            }
        }
    }
}

fn id_bytes(id: &MessageId) -> Option<[u8; 32]> {
    id.0.as_slice().try_into().ok()
}
