//! A bare peer on the real wire: the node crate's own network event loop with no chain,
//! mempool or validation behind it. Tests drive it to publish hand-made bytes (attacks,
//! floods) or to watch what an honest node forwards (a spy: it never reports a verdict, so
//! it forwards nothing itself). It answers the sync protocol just enough to be a plausible
//! peer: its status (genesis, height 0) and `GetUpdates` from a map the test fills, so an
//! honest node can rebuild the compact blocks it relays; or, once [`RawPeer::go_silent`]
//! is called, no `GetUpdates` at all (the asker waits out its request timeout).

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use swarm_chain::{DecodeLimits, Encode, Genesis, MsgId, UpdateMsg};
use swarm_consensus::work::Work;
use swarm_node::NodeError;
use swarm_node::network::{
    self, GossipLimits, Keypair, Multiaddr, NetworkClient, NetworkConfig, NetworkEvent, PeerId,
    TopicKind, message_id,
};
use swarm_node::wire::{ErrorCode, Request, Response, Status};
use tokio::task::JoinHandle;

/// What a raw peer observed.
#[derive(Debug, Default)]
pub struct Seen {
    /// Gossip ids (sha256 of the data) received, from anyone.
    pub gossip: HashSet<[u8; 32]>,
    /// Peers connected now.
    pub connected: HashSet<PeerId>,
    /// Every disconnection, in order.
    pub disconnects: Vec<PeerId>,
    /// Sync requests answered.
    pub requests: u64,
    /// `GetUpdates` left unanswered (silent mode).
    pub withheld: u64,
    /// Stem requests received (all answered `Taken` and swallowed).
    pub stems: Vec<Stemmed>,
}

/// One stem request the raw peer swallowed.
#[derive(Debug, Clone)]
pub struct Stemmed {
    pub msg: UpdateMsg,
    /// Whether its gossip copy had already arrived.
    pub gossiped_before: bool,
    pub at: std::time::Instant,
}

/// A bare peer (module docs).
pub struct RawPeer {
    pub client: NetworkClient,
    pub addr: Multiaddr,
    pub seen: Arc<Mutex<Seen>>,
    /// Updates it hands out on `GetUpdates`.
    pub serves: Arc<Mutex<HashMap<MsgId, UpdateMsg>>>,
    /// Leaves `GetUpdates` unanswered.
    silent: Arc<AtomicBool>,
    tasks: Vec<JoinHandle<()>>,
}

impl RawPeer {
    /// Starts a raw peer of `genesis`'s chain that dials (and keeps redialling) `bootstrap`.
    pub async fn spawn(genesis: &Genesis, bootstrap: Vec<Multiaddr>) -> Self {
        let mut cfg = NetworkConfig::new(Keypair::generate_ed25519(), genesis.chain_id().to_hex());
        cfg.listen = vec!["/ip4/127.0.0.1/tcp/0".parse().unwrap()];
        cfg.mdns = false;
        // Only the connections a test sets up: a spy must hear attackers through the
        // node, never directly.
        cfg.target_peers = 0;
        cfg.bootstrap = bootstrap;
        cfg.heartbeat = Duration::from_millis(200);
        cfg.redial_initial = Duration::from_millis(100);
        cfg.redial_max = Duration::from_millis(400);
        // Room to send what the honest node must refuse: its limits are under test.
        cfg.gossip_limits = GossipLimits {
            max_update_bytes: 4 << 20,
            max_block_bytes: 4 << 20,
        };
        let (client, mut events, event_loop) = network::new(cfg).unwrap();
        let mut tasks = vec![tokio::spawn(event_loop.run())];
        let seen = Arc::new(Mutex::new(Seen::default()));
        let serves = Arc::new(Mutex::new(HashMap::new()));
        let silent = Arc::new(AtomicBool::new(false));
        let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
        let status = Status {
            genesis: genesis.header().hash(),
            tip: genesis.header().hash(),
            height: 0,
            total_work: Work::ZERO,
            anchor: 0,
        };
        let limits = genesis.decode_limits();
        let (s, u, net) = (Arc::clone(&seen), Arc::clone(&serves), client.clone());
        let quiet = Arc::clone(&silent);
        tasks.push(tokio::spawn(async move {
            let mut addr_tx = Some(addr_tx);
            while let Some(event) = events.recv().await {
                match event {
                    NetworkEvent::Listening { address } => {
                        if let Some(tx) = addr_tx.take() {
                            let _ = tx.send(address);
                        }
                    }
                    NetworkEvent::PeerConnected { peer, .. } => {
                        s.lock().unwrap().connected.insert(peer);
                    }
                    NetworkEvent::PeerDisconnected { peer } => {
                        let mut seen = s.lock().unwrap();
                        seen.connected.remove(&peer);
                        seen.disconnects.push(peer);
                    }
                    NetworkEvent::Gossip(m) => {
                        s.lock().unwrap().gossip.insert(m.id);
                    }
                    NetworkEvent::InboundRequest { id, data, .. } => {
                        let get_updates = matches!(
                            Request::decode(&data, &limits),
                            Ok(Request::GetUpdates { .. })
                        );
                        if get_updates && quiet.load(Ordering::Relaxed) {
                            // Never answered: the channel stays open in the event loop.
                            s.lock().unwrap().withheld += 1;
                            continue;
                        }
                        if let Ok(Request::Stem(m)) = Request::decode(&data, &limits) {
                            let mut seen = s.lock().unwrap();
                            let gossiped_before = seen.gossip.contains(&message_id(&m.encode()));
                            seen.stems.push(Stemmed {
                                msg: *m,
                                gossiped_before,
                                at: std::time::Instant::now(),
                            });
                        }
                        let answer = answer(&data, &limits, status, &u);
                        s.lock().unwrap().requests += 1;
                        let _ = net.respond(id, answer.encode()).await;
                    }
                    NetworkEvent::PeerBanned { .. } => {}
                }
            }
        }));
        let addr = tokio::time::timeout(Duration::from_secs(10), addr_rx)
            .await
            .expect("raw peer never listened")
            .unwrap();
        Self {
            client,
            addr,
            seen,
            serves,
            silent,
            tasks,
        }
    }

    /// A raw peer of `node`'s chain dialling `addr` (`node`'s), once `node` has it among
    /// its scored peers (so it is subscribed there and its gossip is heard).
    pub async fn attach(node: &swarm_node::node::Node, addr: &Multiaddr) -> Self {
        let net = node.net().expect("networked node");
        let peer = Self::spawn(node.chain().genesis(), vec![addr.clone()]).await;
        peer.wait_connected(net.local_peer_id()).await;
        let id = peer.id();
        super::eventually(
            Duration::from_secs(20),
            "the node sees the raw peer",
            || async { score_at(net, id).await.is_some() },
        )
        .await;
        peer
    }

    pub fn id(&self) -> PeerId {
        self.client.local_peer_id()
    }

    pub fn is_connected_to(&self, peer: PeerId) -> bool {
        self.seen.lock().unwrap().connected.contains(&peer)
    }

    pub fn saw(&self, id: &[u8; 32]) -> bool {
        self.seen.lock().unwrap().gossip.contains(id)
    }

    /// Stem requests received so far (module docs of `Seen::stems`).
    pub fn stems(&self) -> Vec<Stemmed> {
        self.seen.lock().unwrap().stems.clone()
    }

    pub fn gossip_seen(&self) -> usize {
        self.seen.lock().unwrap().gossip.len()
    }

    /// From now on leaves every `GetUpdates` unanswered.
    pub fn go_silent(&self) {
        self.silent.store(true, Ordering::Relaxed);
    }

    /// `GetUpdates` it left unanswered.
    pub fn withheld(&self) -> u64 {
        self.seen.lock().unwrap().withheld
    }

    /// Makes `msgs` available to `GetUpdates`.
    pub fn serve(&self, msgs: impl IntoIterator<Item = UpdateMsg>) {
        let mut s = self.serves.lock().unwrap();
        for m in msgs {
            s.insert(m.id(), m);
        }
    }

    /// Publishes `data`, retrying while no peer's subscription is known yet (just after
    /// connecting); returns the gossip id.
    pub async fn publish(&self, topic: TopicKind, data: Vec<u8>) -> [u8; 32] {
        let mut last = None;
        for _ in 0..200 {
            match self.client.publish(topic, data.clone()).await {
                Ok(id) => return id,
                Err(e @ NodeError::Publish(_)) => last = Some(e),
                Err(e) => panic!("publish failed: {e}"),
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("publish never succeeded: {last:?}");
    }

    /// Waits until connected to `peer`.
    pub async fn wait_connected(&self, peer: PeerId) {
        super::eventually(Duration::from_secs(20), "raw peer connects", || {
            let up = self.is_connected_to(peer);
            async move { up }
        })
        .await;
    }

    pub fn stop(self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

fn answer(
    data: &[u8],
    limits: &DecodeLimits,
    status: Status,
    serves: &Mutex<HashMap<MsgId, UpdateMsg>>,
) -> Response {
    match Request::decode(data, limits) {
        Ok(Request::Status(_)) => Response::Status(status),
        Ok(Request::GetUpdates { ids }) => {
            let s = serves.lock().unwrap();
            Response::Updates(ids.iter().filter_map(|id| s.get(id).cloned()).collect())
        }
        Ok(Request::GetHeaders { .. }) => Response::Headers(Vec::new()),
        Ok(Request::GetBlocks { .. }) => Response::Blocks(Vec::new()),
        Ok(Request::GetState { .. }) => Response::Error(ErrorCode::Unavailable),
        // A black hole: takes every stem update and passes none on.
        Ok(Request::Stem(_)) => Response::Taken,
        Err(_) => Response::Error(ErrorCode::Malformed),
    }
}

/// The gossip score `node` gives `peer` (none if not connected).
pub async fn score_at(node: &NetworkClient, peer: PeerId) -> Option<f64> {
    node.peers()
        .await
        .ok()?
        .into_iter()
        .find(|p| p.peer == peer)
        .and_then(|p| p.score)
}

/// Whether `node` is connected to `peer`.
pub async fn connected(node: &NetworkClient, peer: PeerId) -> bool {
    node.peers()
        .await
        .map(|ps| ps.iter().any(|p| p.peer == peer))
        .unwrap_or(false)
}
