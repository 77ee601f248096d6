//! Gossip frames over the node's whole-frame limit (`max_transmit_size`). gossipsub drops
//! such a frame in its codec, before any message is decoded, so neither gossipsub's own
//! scoring (which covers messages over a topic's limit but inside the frame limit,
//! attacks.rs) nor the application sees it: the inbound stream just closes, and the
//! sender may open another. Asserted: a raw client (TCP + noise + yamux, the gossipsub
//! protocol negotiated by hand) that sends an oversize frame on each new gossip stream is
//! disconnected by honest node H within one connection's streams and refused when it
//! comes back with the same key.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::task::Poll;
use std::time::{Duration, Instant};

use libp2p::core::muxing::{StreamMuxerBox, StreamMuxerExt, SubstreamBox};
use libp2p::core::transport::{DialOpts, PortUse, upgrade::Version};
use libp2p::core::{Endpoint, Transport};
use libp2p::futures::{AsyncReadExt, AsyncWriteExt};
use libp2p::identity::Keypair;
use libp2p::{Multiaddr, PeerId, noise, tcp, yamux};
use support::raw::connected;
use swarm_node::node::Node;
use tokio::sync::{mpsc, oneshot};

const BUDGET: Duration = Duration::from_secs(90);
/// Bytes of one oversize frame sent (its length prefix claims more): past H's frame limit
/// (its largest topic limit plus 65 KiB), within yamux's stream window.
const SENT: usize = 160 << 10;

/// A connection driven by its own task; hands out outbound streams on request and holds
/// every stream H opens without answering.
struct Conn {
    open: mpsc::Sender<oneshot::Sender<SubstreamBox>>,
    task: tokio::task::JoinHandle<()>,
}

async fn dial(addr: &Multiaddr, key: &Keypair) -> Option<Conn> {
    let mut transport = tcp::tokio::Transport::new(tcp::Config::default())
        .upgrade(Version::V1)
        .authenticate(noise::Config::new(key).unwrap())
        .multiplex(yamux::Config::default())
        .boxed();
    let opts = DialOpts {
        role: Endpoint::Dialer,
        port_use: PortUse::New,
    };
    let dial = transport.dial(addr.clone(), opts).ok()?;
    let (_, muxer) = tokio::time::timeout(Duration::from_secs(5), dial)
        .await
        .ok()?
        .ok()?;
    let (open, rx) = mpsc::channel(4);
    let task = tokio::spawn(drive(muxer, rx));
    Some(Conn { open, task })
}

async fn drive(mut muxer: StreamMuxerBox, mut asks: mpsc::Receiver<oneshot::Sender<SubstreamBox>>) {
    let mut held = Vec::new();
    let mut waiting: Option<oneshot::Sender<SubstreamBox>> = None;
    std::future::poll_fn(|cx| {
        loop {
            match muxer.poll_inbound_unpin(cx) {
                Poll::Ready(Ok(s)) => held.push(s),
                Poll::Ready(Err(_)) => return Poll::Ready(()),
                Poll::Pending => break,
            }
        }
        if waiting.is_none()
            && let Poll::Ready(Some(tx)) = asks.poll_recv(cx)
        {
            waiting = Some(tx);
        }
        if waiting.is_some() {
            match muxer.poll_outbound_unpin(cx) {
                Poll::Ready(Ok(s)) => {
                    if let Some(tx) = waiting.take() {
                        let _ = tx.send(s);
                    }
                    cx.waker().wake_by_ref();
                }
                Poll::Ready(Err(_)) => return Poll::Ready(()),
                Poll::Pending => {}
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

/// One multistream-select line: its length, then the text and a newline.
fn line(text: &str) -> Vec<u8> {
    let mut out = vec![u8::try_from(text.len() + 1).unwrap()];
    out.extend_from_slice(text.as_bytes());
    out.push(b'\n');
    out
}

/// Opens a gossip stream on `conn` and sends one oversize frame on it; false once the
/// connection (or H's gossip protocol on it) is gone.
async fn oversize_stream(conn: &Conn) -> bool {
    let (tx, rx) = oneshot::channel();
    if conn.open.send(tx).await.is_err() {
        return false;
    }
    let Ok(Ok(mut s)) = tokio::time::timeout(Duration::from_secs(5), rx).await else {
        return false;
    };
    let mut hello = line("/multistream/1.0.0");
    hello.extend(line("/meshsub/1.1.0"));
    if s.write_all(&hello).await.is_err() || s.flush().await.is_err() {
        return false;
    }
    let mut answer = vec![0u8; hello.len()];
    let read = tokio::time::timeout(Duration::from_secs(5), s.read_exact(&mut answer)).await;
    if !matches!(read, Ok(Ok(()))) || answer != hello {
        return false; // H refused the protocol
    }
    // A length prefix of 4 MiB (unsigned varint), then more than H's limit of it.
    let mut frame = vec![0x80, 0x80, 0x80, 0x02];
    frame.resize(SENT, 0);
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        s.write_all(&frame).await?;
        s.flush().await
    })
    .await;
    // Keep the stream open: H is the one to close it.
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(30)).await;
        drop(s);
    });
    true
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversize_frames_get_the_sender_disconnected_and_blocked() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let mut opts = support::options(&genesis, &dir.path().join("h"), Vec::new(), 1);
    opts.mine = false;
    opts.train = false;
    let h = Node::start(opts).await.unwrap();
    let h_addr = support::listen_addr(&h).await;
    let h_net = h.net().unwrap().clone();
    let g = std::sync::Arc::clone(h.chain().genesis());
    assert!(
        SENT > usize::try_from(g.limits().max_msg_bytes).unwrap() + (66 << 10),
        "the frame would fit H's limit"
    );

    let key = Keypair::generate_ed25519();
    let id: PeerId = key.public().to_peer_id();
    let conn = dial(&h_addr, &key).await.expect("H takes the connection");
    support::eventually(Duration::from_secs(10), "H sees the client", || async {
        connected(&h_net, id).await
    })
    .await;
    // H's sync drops a peer that never answers its status after 20 s: the ban must come
    // well before that to be the ban.
    let start = Instant::now();
    let mut streams = 0;
    while connected(&h_net, id).await {
        assert!(
            streams < 5,
            "still connected after {streams} oversize streams"
        );
        if !oversize_stream(&conn).await {
            break;
        }
        streams += 1;
        let sent = Instant::now();
        while sent.elapsed() < Duration::from_millis(500) && connected(&h_net, id).await {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    support::eventually(Duration::from_secs(5), "H drops the client", || async {
        !connected(&h_net, id).await
    })
    .await;
    let took = start.elapsed();
    eprintln!("disconnected after {streams} oversize streams, {took:?}");
    assert!(
        took < Duration::from_secs(10),
        "the disconnect took {took:?}"
    );
    conn.task.abort();

    // Back with the same key: refused (a disconnect for a missing status would let it in).
    let again = dial(&h_addr, &key).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(!connected(&h_net, id).await, "the sender got back in");
    if let Some(c) = again {
        c.task.abort();
    }
    h.shutdown().await;
}
