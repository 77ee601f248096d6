//! A TCP relay that holds every chunk of bytes for a fixed delay in each direction: the
//! latency of a long link, for nodes in network namespaces on a kernel without
//! `sch_netem` (scripts/netns.sh puts one in front of each node).
//!
//! `delay_relay LISTEN TARGET DELAY_MS`: accepts on LISTEN, connects each client to
//! TARGET, and forwards both ways, each chunk written DELAY_MS after it was read, in
//! order. TCP's own handshake is not delayed; everything the node says is.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Chunks in flight per direction before the reader waits (the link's buffer).
const IN_FLIGHT: usize = 4096;

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let parsed = (|| {
        let listen: SocketAddr = args.get(1)?.parse().ok()?;
        let target: SocketAddr = args.get(2)?.parse().ok()?;
        let delay: u64 = args.get(3)?.parse().ok()?;
        Some((listen, target, Duration::from_millis(delay)))
    })();
    let Some((listen, target, delay)) = parsed else {
        eprintln!("usage: delay_relay LISTEN_ADDR TARGET_ADDR DELAY_MS");
        std::process::exit(2);
    };
    let listener = match TcpListener::bind(listen).await {
        Ok(l) => l,
        Err(e) => {
            eprintln!("delay_relay: cannot listen on {listen}: {e}");
            std::process::exit(1);
        }
    };
    loop {
        let Ok((client, _)) = listener.accept().await else {
            continue;
        };
        tokio::spawn(async move {
            let Ok(server) = TcpStream::connect(target).await else {
                return;
            };
            let _ = client.set_nodelay(true);
            let _ = server.set_nodelay(true);
            let (cr, cw) = client.into_split();
            let (sr, sw) = server.into_split();
            tokio::join!(pipe(cr, sw, delay), pipe(sr, cw, delay));
        });
    }
}

/// Copies `from` to `to`, each chunk held `delay` after it was read.
async fn pipe(mut from: OwnedReadHalf, mut to: OwnedWriteHalf, delay: Duration) {
    let (tx, mut rx) = mpsc::channel::<(Instant, Vec<u8>)>(IN_FLIGHT);
    let reader = async move {
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            match from.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    let chunk = buf.get(..n).unwrap_or_default().to_vec();
                    if tx.send((Instant::now() + delay, chunk)).await.is_err() {
                        break;
                    }
                }
            }
        }
    };
    let writer = async move {
        while let Some((at, chunk)) = rx.recv().await {
            tokio::time::sleep_until(at).await;
            if to.write_all(&chunk).await.is_err() {
                return;
            }
        }
        let _ = to.shutdown().await;
    };
    tokio::join!(reader, writer);
}
