//! A burst of sync requests from one peer: the node builds at most
//! `MAX_CONCURRENT_ANSWERS` answers at once, refuses the rest as `Busy` instead of holding
//! a page per request, answers every request, and keeps mining.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

mod support;

use std::time::Duration;

use swarm_chain::BlockHash;
use swarm_node::wire::{ErrorCode, Request, Response};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_of_block_requests_is_answered_busy_past_the_cap() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let (nodes, addrs) = support::setup(&genesis, dir.path(), 1).await;
    let node = &nodes[0];
    support::eventually(Duration::from_secs(90), "height 40", || async {
        node.chain().tip().height >= 40
    })
    .await;
    let g = node.chain().genesis().clone();
    let peer = support::raw::RawPeer::spawn(&g, vec![addrs[0].clone()]).await;
    let target = node.net().unwrap().local_peer_id();
    peer.wait_connected(target).await;

    let mut hashes: Vec<BlockHash> = Vec::new();
    for h in 1..=40 {
        hashes.push(node.chain().header_at(h).await.unwrap().unwrap().hash());
    }
    let limits = g.decode_limits();
    let request = Request::GetBlocks { hashes }.encode();
    let asks = (0..64).map(|_| {
        let client = peer.client.clone();
        let request = request.clone();
        tokio::spawn(async move { client.request(target, request).await })
    });
    let (mut blocks, mut busy) = (0, 0);
    for ask in asks.collect::<Vec<_>>() {
        let bytes = tokio::time::timeout(Duration::from_secs(60), ask)
            .await
            .expect("every request is answered")
            .unwrap()
            .expect("the node answers, it does not drop the stream");
        match Response::decode(&bytes, &limits).unwrap() {
            Response::Blocks(b) => {
                assert!(!b.is_empty());
                blocks += 1;
            }
            Response::Error(ErrorCode::Busy) => busy += 1,
            other => panic!("unexpected answer {other:?}"),
        }
    }
    eprintln!("64 concurrent GetBlocks(40): {blocks} answered with blocks, {busy} busy");
    assert!(blocks >= 1, "some requests are served");
    assert!(busy >= 1, "a burst past the cap is refused as busy");

    let h = node.chain().tip().height;
    support::eventually(Duration::from_secs(30), "mining goes on", || async {
        node.chain().tip().height > h
    })
    .await;
    peer.stop();
    for n in nodes {
        n.shutdown().await;
    }
}
