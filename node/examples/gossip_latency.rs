//! Gossip latency of 300 KB updates across a three-node line A - B - C on loopback, with B
//! validating (accepting) each message before it forwards. Run by hand:
//!
//! `cargo run --release -p swarm-node --example gossip_latency -- [messages] [bytes]`
//!
//! Prints p50 / p90 / max of publish-to-receipt time at B (one hop) and at C (two hops,
//! including B's validation round trip through the application channel).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a measurement tool, not node code

use std::time::{Duration, Instant};

use swarm_node::network::{
    self, Keypair, NetworkClient, NetworkConfig, NetworkEvent, TopicKind, Validation,
};
use tokio::sync::mpsc;

async fn spawn() -> (
    NetworkClient,
    mpsc::Receiver<NetworkEvent>,
    network::Multiaddr,
) {
    let mut config = NetworkConfig::new(Keypair::generate_ed25519(), "0011");
    config.listen = vec!["/ip4/127.0.0.1/tcp/0".parse().unwrap()];
    config.mdns = false;
    let (client, mut events, event_loop) = network::new(config).unwrap();
    tokio::spawn(event_loop.run());
    loop {
        if let Some(NetworkEvent::Listening { address }) = events.recv().await {
            return (client, events, address);
        }
    }
}

fn percentile(sorted: &[Duration], p: usize) -> Duration {
    sorted[(sorted.len() * p / 100).min(sorted.len() - 1)]
}

fn report(name: &str, mut samples: Vec<Duration>) {
    samples.sort();
    println!(
        "{name}: n={} p50={:.1} ms p90={:.1} ms max={:.1} ms",
        samples.len(),
        percentile(&samples, 50).as_secs_f64() * 1e3,
        percentile(&samples, 90).as_secs_f64() * 1e3,
        samples.last().unwrap().as_secs_f64() * 1e3,
    );
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let mut args = std::env::args().skip(1);
    let count: usize = args.next().map_or(50, |a| a.parse().expect("messages"));
    let bytes: usize = args.next().map_or(300_000, |a| a.parse().expect("bytes"));

    let (a, _a_events, _) = spawn().await;
    let (b, mut b_events, b_addr) = spawn().await;
    let (c, mut c_events, _) = spawn().await;
    a.dial(b_addr.clone()).await.unwrap();
    c.dial(b_addr).await.unwrap();
    while !(b.mesh_peers(TopicKind::Updates).await.unwrap().len() == 2
        && a.mesh_peers(TopicKind::Updates).await.unwrap().len() == 1
        && c.mesh_peers(TopicKind::Updates).await.unwrap().len() == 1)
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // B's application: accept everything, report when it saw each message.
    let (b_seen_tx, mut b_seen) = mpsc::unbounded_channel();
    let b_client = b.clone();
    tokio::spawn(async move {
        while let Some(event) = b_events.recv().await {
            if let NetworkEvent::Gossip(m) = event {
                let _ = b_seen_tx.send((m.id, Instant::now()));
                b_client
                    .report_validation(m.id, m.source, Validation::Accept)
                    .await
                    .unwrap();
            }
        }
    });

    let (mut hop1, mut hop2) = (Vec::new(), Vec::new());
    for i in 0..count {
        let mut data = vec![0u8; bytes];
        data[..8].copy_from_slice(&(i as u64).to_le_bytes());
        let start = Instant::now();
        let id = a.publish(TopicKind::Updates, data).await.unwrap();
        let at_c = loop {
            if let Some(NetworkEvent::Gossip(m)) = c_events.recv().await
                && m.id == id
            {
                break Instant::now();
            }
        };
        let (seen_id, at_b) = b_seen.recv().await.unwrap();
        assert_eq!(seen_id, id);
        hop1.push(at_b - start);
        hop2.push(at_c - start);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    println!("{count} messages of {bytes} bytes, line A - B - C on 127.0.0.1");
    report("A->B (1 hop)", hop1);
    report("A->C (2 hops, B validates)", hop2);
}
