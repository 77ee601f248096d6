//! Connection caps over the real wire. A foreign client opens many TCP + noise + yamux
//! connections to honest node H, each with a fresh key (so per-peer limits alone do not
//! stop it), from source addresses on 127.0.0.0/8 other than the honest peers' 127.0.0.1.
//! The client accepts every stream H opens and never answers on it, so H holds each
//! connection until it gives up on the peer's status. Asserted: H holds no more than its
//! per-IP cap from one address, its per-peer cap for one key, and its inbound cap in
//! total; an honest node connects after the per-IP flood and exchanges blocks with H, and
//! keeps doing so while the inbound slots are full.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::future::Future;
use std::net::{IpAddr, SocketAddr};
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::task::{Context, Poll};
use std::time::Duration;

use libp2p::core::muxing::{StreamMuxerBox, StreamMuxerExt};
use libp2p::core::transport::{
    DialOpts, ListenerId, PortUse, TransportError, TransportEvent, upgrade::Version,
};
use libp2p::core::{Endpoint, Transport};
use libp2p::identity::Keypair;
use libp2p::multiaddr::Protocol;
use libp2p::{Multiaddr, PeerId, noise, yamux};
use swarm_node::network::{ConnectionCaps, NetworkClient};
use swarm_node::node::{Node, NodeTuning};
use tokio::task::JoinHandle;

const BUDGET: Duration = Duration::from_secs(150);

const CAPS: ConnectionCaps = ConnectionCaps {
    max_pending_incoming: 16,
    max_established_incoming: 20,
    max_established_total: 40,
    max_established_per_peer: 2,
    max_incoming_per_ip: 8,
};

/// TCP from a chosen source address (libp2p's own TCP transport binds the unspecified
/// address, so the kernel would pick 127.0.0.1 for every loopback dial).
struct BoundTcp {
    src: IpAddr,
}

type Dial = Pin<Box<dyn Future<Output = std::io::Result<libp2p::tcp::tokio::TcpStream>> + Send>>;

impl Transport for BoundTcp {
    type Output = libp2p::tcp::tokio::TcpStream;
    type Error = std::io::Error;
    type ListenerUpgrade = std::future::Pending<Result<Self::Output, Self::Error>>;
    type Dial = Dial;

    fn listen_on(
        &mut self,
        _id: ListenerId,
        addr: Multiaddr,
    ) -> Result<(), TransportError<Self::Error>> {
        Err(TransportError::MultiaddrNotSupported(addr))
    }

    fn remove_listener(&mut self, _id: ListenerId) -> bool {
        false
    }

    fn dial(
        &mut self,
        addr: Multiaddr,
        _opts: DialOpts,
    ) -> Result<Self::Dial, TransportError<Self::Error>> {
        let dst = socket_addr(&addr).ok_or(TransportError::MultiaddrNotSupported(addr))?;
        let src = self.src;
        Ok(Box::pin(async move {
            let socket = tokio::net::TcpSocket::new_v4()?;
            socket.bind(SocketAddr::new(src, 0))?;
            let stream = socket.connect(dst).await?;
            stream.set_nodelay(true)?;
            Ok(libp2p::tcp::tokio::TcpStream(stream))
        }))
    }

    fn poll(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
    ) -> Poll<TransportEvent<Self::ListenerUpgrade, Self::Error>> {
        Poll::Pending
    }
}

fn socket_addr(addr: &Multiaddr) -> Option<SocketAddr> {
    let mut it = addr.iter();
    let ip = match it.next()? {
        Protocol::Ip4(v4) => IpAddr::V4(v4),
        _ => return None,
    };
    match it.next()? {
        Protocol::Tcp(port) => Some(SocketAddr::new(ip, port)),
        _ => None,
    }
}

/// Connections the client holds open.
#[derive(Default)]
struct Client {
    alive: Arc<AtomicUsize>,
    tasks: Vec<JoinHandle<()>>,
}

impl Client {
    /// Opens a connection from `src` to `dst` as `key`; true if the handshakes completed.
    async fn open(&mut self, src: IpAddr, dst: &Multiaddr, key: &Keypair) -> bool {
        let mut transport = BoundTcp { src }
            .upgrade(Version::V1)
            .authenticate(noise::Config::new(key).unwrap())
            .multiplex(yamux::Config::default())
            .boxed();
        let opts = DialOpts {
            role: Endpoint::Dialer,
            port_use: PortUse::New,
        };
        let Ok(dial) = transport.dial(dst.clone(), opts) else {
            return false;
        };
        let Ok(Ok((_peer, muxer))) = tokio::time::timeout(Duration::from_secs(5), dial).await
        else {
            return false;
        };
        let alive = Arc::clone(&self.alive);
        alive.fetch_add(1, Ordering::SeqCst);
        self.tasks.push(tokio::spawn(async move {
            hold(muxer).await;
            alive.fetch_sub(1, Ordering::SeqCst);
        }));
        true
    }

    fn alive(&self) -> usize {
        self.alive.load(Ordering::SeqCst)
    }

    fn close(self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Drives a connection until it closes: takes every stream the node opens and keeps it,
/// never reading or answering.
async fn hold(mut muxer: StreamMuxerBox) {
    let mut streams = Vec::new();
    std::future::poll_fn(|cx| {
        loop {
            match muxer.poll_inbound_unpin(cx) {
                Poll::Ready(Ok(s)) => streams.push(s),
                Poll::Ready(Err(_)) => return Poll::Ready(()),
                Poll::Pending => break,
            }
        }
        match muxer.poll_unpin(cx) {
            Poll::Ready(Err(_)) => Poll::Ready(()),
            Poll::Ready(Ok(_)) => {
                cx.waker().wake_by_ref();
                Poll::Pending
            }
            Poll::Pending => Poll::Pending,
        }
    })
    .await;
}

/// Connections `node` holds: all of them, and those from `ip`.
async fn held(node: &NetworkClient, ip: Option<IpAddr>) -> usize {
    node.peers()
        .await
        .unwrap()
        .iter()
        .flat_map(|p| p.addresses.iter())
        .filter(|a| {
            ip.is_none_or(|ip| match a.iter().next() {
                Some(Protocol::Ip4(v4)) => IpAddr::V4(v4) == ip,
                _ => false,
            })
        })
        .count()
}

fn ip(last: u8) -> IpAddr {
    IpAddr::from([127, 0, 0, last])
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connection_caps_hold_per_ip_per_peer_and_in_total() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let tuning = NodeTuning {
        connections: CAPS,
        ..NodeTuning::default()
    };
    let h = Node::start_with(
        support::options(&genesis, &dir.path().join("h"), Vec::new(), 1),
        tuning,
    )
    .await
    .unwrap();
    let h_addr = support::listen_addr(&h).await;
    let h_net = h.net().unwrap().clone();

    // One address, a fresh key per connection.
    let mut client = Client::default();
    let tries = 40;
    let mut opened = 0;
    for _ in 0..tries {
        if client
            .open(ip(2), &h_addr, &Keypair::generate_ed25519())
            .await
        {
            opened += 1;
        }
    }
    // H records a connection just after the client's handshake completes.
    let cap = CAPS.max_incoming_per_ip as usize;
    support::eventually(Duration::from_secs(10), "H records the connections", || {
        let net = h_net.clone();
        async move { held(&net, Some(ip(2))).await >= cap }
    })
    .await;
    let from_one_ip = held(&h_net, Some(ip(2))).await;
    eprintln!(
        "one IP, fresh keys: {opened} of {tries} handshakes completed, H holds {from_one_ip} \
         (cap {}), the client {} alive",
        CAPS.max_incoming_per_ip,
        client.alive()
    );
    assert_eq!(
        from_one_ip, cap,
        "H holds {from_one_ip} connections from one IP"
    );

    // One key, many connections (another address).
    let key = Keypair::generate_ed25519();
    for _ in 0..6 {
        client.open(ip(3), &h_addr, &key).await;
    }
    let one_key: PeerId = key.public().to_peer_id();
    support::eventually(
        Duration::from_secs(10),
        "H drops the extra same-key connections",
        || {
            let net = h_net.clone();
            async move {
                let peers = net.peers().await.unwrap();
                peers
                    .iter()
                    .find(|p| p.peer == one_key)
                    .is_some_and(|p| p.addresses.len() <= CAPS.max_established_per_peer as usize)
            }
        },
    )
    .await;
    let same_key = held(&h_net, Some(ip(3))).await;
    eprintln!(
        "one key: H holds {same_key} (cap {})",
        CAPS.max_established_per_peer
    );
    assert!(same_key <= CAPS.max_established_per_peer as usize);

    // An honest node (from 127.0.0.1) still gets in and exchanges blocks with H.
    let h2 = Node::start(support::options(
        &genesis,
        &dir.path().join("h2"),
        vec![h_addr.clone()],
        2,
    ))
    .await
    .unwrap();
    let start = h.chain().tip().height;
    support::converge(&[&h, &h2], start + 2, Duration::from_secs(60)).await;

    // Many addresses: the inbound cap in total.
    for last in 4..=8 {
        for _ in 0..CAPS.max_incoming_per_ip {
            client
                .open(ip(last), &h_addr, &Keypair::generate_ed25519())
                .await;
        }
    }
    let total = held(&h_net, None).await;
    eprintln!(
        "five more IPs: H holds {total} connections in all (inbound cap {}), the client {} alive",
        CAPS.max_established_incoming,
        client.alive()
    );
    assert!(
        total <= CAPS.max_established_incoming as usize,
        "H holds {total} inbound connections"
    );
    assert!(
        support::raw::connected(&h_net, h2.net().unwrap().local_peer_id()).await,
        "the honest peer lost its connection"
    );
    let now = h.chain().tip().height;
    support::converge(&[&h, &h2], now + 2, Duration::from_secs(60)).await;

    client.close();
    h2.shutdown().await;
    h.shutdown().await;
}
