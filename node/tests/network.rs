//! Network layer on 127.0.0.1: gossip validation gating forwarding, request-response
//! framing limits, the block list, disconnects, and bans after repeated Rejects.
//! Every test is bounded by a timeout and tears its nodes down.

#![allow(clippy::unwrap_used)] // test harness helpers: a failure is the test failing

use std::time::Duration;

use sha2::{Digest, Sha256};
use swarm_node::{
    NodeError,
    network::{
        self, GossipLimits, GossipMessage, Keypair, Multiaddr, NetworkClient, NetworkConfig,
        NetworkEvent, PeerId, TopicKind, Validation,
    },
};
use tokio::{sync::mpsc, task::JoinHandle, time::timeout};

const CHAIN: &str = "00c0ffee";
const TEST_BUDGET: Duration = Duration::from_secs(60);
const WAIT: Duration = Duration::from_secs(20);

struct Node {
    client: NetworkClient,
    events: mpsc::Receiver<NetworkEvent>,
    addr: Multiaddr,
    task: JoinHandle<()>,
}

impl Node {
    async fn spawn(configure: impl FnOnce(&mut NetworkConfig)) -> Self {
        let mut config = NetworkConfig::new(Keypair::generate_ed25519(), CHAIN);
        config.listen = vec!["/ip4/127.0.0.1/tcp/0".parse().unwrap()];
        config.mdns = false;
        // The topologies (a relay line) are what these tests test: no DHT shortcuts.
        config.target_peers = 0;
        config.heartbeat = Duration::from_millis(200);
        configure(&mut config);
        let (client, events, event_loop) = network::new(config).unwrap();
        let task = tokio::spawn(event_loop.run());
        let mut node = Self {
            client,
            events,
            addr: Multiaddr::empty(),
            task,
        };
        node.addr = node
            .next(|e| match e {
                NetworkEvent::Listening { address } => Some(address),
                _ => None,
            })
            .await;
        node
    }

    fn id(&self) -> PeerId {
        self.client.local_peer_id()
    }

    /// The next event `pick` accepts, skipping others.
    async fn next<T>(&mut self, mut pick: impl FnMut(NetworkEvent) -> Option<T>) -> T {
        timeout(WAIT, async {
            loop {
                let event = self.events.recv().await.expect("event stream ended");
                if let Some(found) = pick(event) {
                    return found;
                }
            }
        })
        .await
        .expect("timed out waiting for an event")
    }

    async fn gossip(&mut self) -> GossipMessage {
        self.next(gossip_of).await
    }

    /// Asserts no gossip arrives within `window` (connection events are skipped).
    async fn no_gossip_within(&mut self, window: Duration) {
        let got = timeout(window, async {
            loop {
                match self.events.recv().await {
                    Some(event) => {
                        if let Some(m) = gossip_of(event) {
                            return m;
                        }
                    }
                    None => std::future::pending::<()>().await,
                }
            }
        })
        .await;
        assert!(got.is_err(), "unexpected gossip: {:?}", got.map(|m| m.id));
    }

    async fn connected_to(&mut self, peer: PeerId) {
        self.next(|e| {
            matches!(e, NetworkEvent::PeerConnected { peer: p, .. } if p == peer).then_some(())
        })
        .await;
    }

    async fn disconnected_from(&mut self, peer: PeerId) {
        self.next(|e| {
            matches!(e, NetworkEvent::PeerDisconnected { peer: p } if p == peer).then_some(())
        })
        .await;
    }

    /// Waits until our mesh on `topic` holds every peer in `peers`.
    async fn mesh_with(&self, topic: TopicKind, peers: &[PeerId]) {
        timeout(WAIT, async {
            loop {
                let mesh = self.client.mesh_peers(topic).await.unwrap();
                if peers.iter().all(|p| mesh.contains(p)) {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
        .await
        .expect("mesh did not form");
    }

    fn stop(self) {
        self.task.abort();
    }
}

fn gossip_of(event: NetworkEvent) -> Option<GossipMessage> {
    match event {
        NetworkEvent::Gossip(m) => Some(m),
        _ => None,
    }
}

/// `len` pseudo-random bytes, different per `seed` (so ids differ).
fn payload(seed: u64, len: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x.to_le_bytes()[0]
        })
        .collect()
}

/// A - B - C: B dialled by both ends, all meshes formed.
async fn line() -> (Node, Node, Node) {
    let (mut a, mut b, mut c) = (
        Node::spawn(|_| {}).await,
        Node::spawn(|_| {}).await,
        Node::spawn(|_| {}).await,
    );
    a.client.dial(b.addr.clone()).await.unwrap();
    c.client.dial(b.addr.clone()).await.unwrap();
    a.connected_to(b.id()).await;
    c.connected_to(b.id()).await;
    b.connected_to(a.id()).await;
    b.mesh_with(TopicKind::Updates, &[a.id(), c.id()]).await;
    a.mesh_with(TopicKind::Updates, &[b.id()]).await;
    c.mesh_with(TopicKind::Updates, &[b.id()]).await;
    (a, b, c)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn relay_forwards_only_after_accept() {
    timeout(TEST_BUDGET, async {
        let (a, mut b, mut c) = line().await;

        let data = payload(1, 300_000);
        let id = a
            .client
            .publish(TopicKind::Updates, data.clone())
            .await
            .unwrap();
        let expected: [u8; 32] = Sha256::digest(&data).into();
        assert_eq!(id, expected, "message id is sha256 of the data");

        let at_b = b.gossip().await;
        assert_eq!(
            (at_b.id, at_b.source, at_b.topic),
            (id, a.id(), TopicKind::Updates)
        );
        assert_eq!(at_b.data, data);
        c.no_gossip_within(Duration::from_millis(800)).await;
        assert!(
            b.client
                .report_validation(id, a.id(), Validation::Accept)
                .await
                .unwrap()
        );
        let at_c = c.gossip().await;
        assert_eq!((at_c.id, at_c.source), (id, b.id()), "C hears it from B");
        assert_eq!(at_c.data, data);

        let bad = payload(2, 300_000);
        let bad_id = a.client.publish(TopicKind::Updates, bad).await.unwrap();
        let at_b = b.gossip().await;
        assert_eq!(at_b.id, bad_id);
        assert!(
            b.client
                .report_validation(bad_id, a.id(), Validation::Reject)
                .await
                .unwrap()
        );
        c.no_gossip_within(Duration::from_secs(2)).await;
        let a_at_b = b
            .client
            .peers()
            .await
            .unwrap()
            .into_iter()
            .find(|p| p.peer == a.id());
        let score = a_at_b.and_then(|p| p.score).unwrap();
        assert!(
            score < 0.0,
            "a Reject costs the relaying peer score: {score}"
        );

        // Over the update limit: refused before anything is sent.
        let over = vec![0; GossipLimits::default().max_update_bytes + 1];
        let refused = a.client.publish(TopicKind::Updates, over).await;
        assert!(
            matches!(refused, Err(NodeError::TooLarge { .. })),
            "{refused:?}"
        );

        for n in [a, b, c] {
            n.stop();
        }
    })
    .await
    .expect("test exceeded its time budget");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_response_round_trip_and_oversize_response() {
    timeout(TEST_BUDGET, async {
        let mut server = Node::spawn(|_| {}).await;
        let mut client = Node::spawn(|c| c.frame_limits.max_response_bytes = 100_000).await;
        client.client.dial(server.addr.clone()).await.unwrap();
        client.connected_to(server.id()).await;

        let (requester, server_id) = (client.client.clone(), server.id());
        let ask = |data: &'static [u8]| {
            let handle = requester.clone();
            tokio::spawn(async move { handle.request(server_id, data.to_vec()).await })
        };

        let pending = ask(b"status?");
        let (peer, id, data) = server
            .next(|e| match e {
                NetworkEvent::InboundRequest { peer, id, data } => Some((peer, id, data)),
                _ => None,
            })
            .await;
        assert_eq!((peer, data.as_slice()), (client.id(), &b"status?"[..]));
        server.client.respond(id, b"tip=7".to_vec()).await.unwrap();
        assert_eq!(pending.await.unwrap().unwrap(), b"tip=7");

        // The server may send 200 KB; the client accepts at most 100 KB.
        let pending = ask(b"blocks?");
        let id = server
            .next(|e| match e {
                NetworkEvent::InboundRequest { id, .. } => Some(id),
                _ => None,
            })
            .await;
        server.client.respond(id, vec![7; 200_000]).await.unwrap();
        match pending.await.unwrap() {
            Err(NodeError::Request { reason, .. }) => {
                assert!(reason.contains("exceeds the limit"), "{reason}");
            }
            other => panic!("oversize response accepted: {:?}", other.map(|r| r.len())),
        }

        // Local limits fail fast, before anything is sent.
        let too_big = client
            .client
            .request(server.id(), vec![0; 300 * 1024])
            .await;
        assert!(matches!(
            too_big,
            Err(NodeError::TooLarge {
                what: "request",
                ..
            })
        ));

        server.stop();
        client.stop();
    })
    .await
    .expect("test exceeded its time budget");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn blocked_peer_is_cut_off_and_unblocking_heals() {
    timeout(TEST_BUDGET, async {
        let mut a = Node::spawn(|_| {}).await;
        let a_addr = a.addr.clone();
        // B keeps A as a bootstrap peer, so it keeps redialling while blocked.
        let mut b = Node::spawn(|c| {
            c.bootstrap = vec![a_addr];
            c.redial_initial = Duration::from_millis(100);
            c.redial_max = Duration::from_millis(400);
        })
        .await;
        a.connected_to(b.id()).await;
        a.mesh_with(TopicKind::Blocks, &[b.id()]).await;
        a.client
            .publish(TopicKind::Blocks, payload(10, 1000))
            .await
            .unwrap();
        assert_eq!(b.gossip().await.source, a.id());

        assert!(a.client.block(b.id()).await.unwrap());
        a.disconnected_from(b.id()).await;
        // B redials several times in this window; A refuses every connection.
        tokio::time::sleep(Duration::from_millis(1500)).await;
        assert!(
            a.client.peers().await.unwrap().is_empty(),
            "blocked peer got back in"
        );
        let published = a.client.publish(TopicKind::Blocks, payload(11, 1000)).await;
        assert!(
            matches!(published, Err(NodeError::Publish(_))),
            "{published:?}"
        );
        let asked = b.client.request(a.id(), b"status?".to_vec()).await;
        assert!(matches!(asked, Err(NodeError::Request { .. })), "{asked:?}");

        assert!(a.client.unblock(b.id()).await.unwrap());
        a.connected_to(b.id()).await;
        a.mesh_with(TopicKind::Blocks, &[b.id()]).await;
        let healed = payload(12, 1000);
        let id = a
            .client
            .publish(TopicKind::Blocks, healed.clone())
            .await
            .unwrap();
        let got = b.next(|e| gossip_of(e).filter(|m| m.id == id)).await;
        assert_eq!(got.data, healed);

        a.stop();
        b.stop();
    })
    .await
    .expect("test exceeded its time budget");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnect_command_closes_the_connection() {
    timeout(TEST_BUDGET, async {
        let mut a = Node::spawn(|_| {}).await;
        let mut b = Node::spawn(|_| {}).await;
        a.client.dial(b.addr.clone()).await.unwrap();
        a.connected_to(b.id()).await;
        b.connected_to(a.id()).await;
        let peers = a.client.peers().await.unwrap();
        assert_eq!(peers.len(), 1);
        assert!(peers[0].peer == b.id() && peers[0].outbound);

        assert!(a.client.disconnect(b.id()).await.unwrap());
        a.disconnected_from(b.id()).await;
        b.disconnected_from(a.id()).await;
        assert!(a.client.peers().await.unwrap().is_empty());
        assert!(b.client.peers().await.unwrap().is_empty());
        assert!(
            !a.client.disconnect(b.id()).await.unwrap(),
            "nothing left to disconnect"
        );

        a.stop();
        b.stop();
    })
    .await
    .expect("test exceeded its time budget");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn repeated_rejects_ban_the_relaying_peer() {
    timeout(TEST_BUDGET, async {
        let a = Node::spawn(|_| {}).await;
        let mut b = Node::spawn(|_| {}).await;
        a.client.dial(b.addr.clone()).await.unwrap();
        b.connected_to(a.id()).await;
        b.mesh_with(TopicKind::Updates, &[a.id()]).await;

        let mut rejects = 0;
        let banned = loop {
            assert!(rejects < 8, "not banned after {rejects} rejects");
            a.client
                .publish(TopicKind::Updates, payload(100 + rejects, 500))
                .await
                .unwrap();
            let m = b.gossip().await;
            b.client
                .report_validation(m.id, m.source, Validation::Reject)
                .await
                .unwrap();
            rejects += 1;
            let ban = timeout(Duration::from_millis(100), async {
                loop {
                    match b.events.recv().await {
                        Some(NetworkEvent::PeerBanned { peer, score }) => return (peer, score),
                        Some(_) => {}
                        None => std::future::pending::<()>().await,
                    }
                }
            })
            .await;
            if let Ok(ban) = ban {
                break ban;
            }
        };
        assert_eq!(banned.0, a.id());
        assert!(banned.1 < -100.0, "score {}", banned.1);
        assert!(
            rejects >= 2,
            "one Reject alone must not ban (banned after {rejects})"
        );
        b.disconnected_from(a.id()).await;

        a.stop();
        b.stop();
    })
    .await
    .expect("test exceeded its time budget");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn busy_port_is_refused_at_start() {
    let a = Node::spawn(|_| {}).await;
    let mut config = NetworkConfig::new(Keypair::generate_ed25519(), CHAIN);
    config.listen = vec![a.addr.clone()];
    config.mdns = false;
    let second = network::new(config);
    assert!(
        matches!(second, Err(NodeError::Listen { .. })),
        "{:?}",
        second.err()
    );
    a.stop();
}
