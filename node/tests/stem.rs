//! The Dandelion stem over the real wire (DESIGN.md §4, "Stem").
//!
//! 1. A node's own update leaves on a stem request, not on gossip: a raw peer, the node's
//!    only peer, receives each of the node's updates as a stem request before any gossip
//!    copy exists. The raw peer swallows them (answers `Taken`, passes nothing on); the
//!    node's embargo timer then publishes them itself, so a black hole delays an update
//!    and never loses it.
//! 2. A relay validates before it passes anything on: a valid stem update is taken, lands
//!    in the relay's mempool and (the relay having no other peer) is published; a
//!    tampered signature and undecodable bytes are refused as malformed and change
//!    nothing (not in the mempool, never gossiped).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::Duration;

use support::raw::RawPeer;
use swarm_chain::{Encode, Genesis, UpdateMsg};
use swarm_node::network::message_id;
use swarm_node::node::Node;
use swarm_node::wire::{ErrorCode, Request, Response};

const BUDGET: Duration = Duration::from_secs(120);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn own_updates_leave_on_the_stem_and_the_embargo_publishes_what_a_black_hole_keeps() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, own_updates())
        .await
        .expect("test exceeded its budget");
}

async fn own_updates() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let node = Node::start(support::options(
        &genesis,
        &dir.path().join("a"),
        Vec::new(),
        1,
    ))
    .await
    .unwrap();
    let addr = support::listen_addr(&node).await;
    let hole = RawPeer::attach(&node, &addr).await;
    support::eventually(
        Duration::from_secs(60),
        "three of the node's updates reach the raw peer on its stem",
        || {
            let n = hole.stems().len();
            async move { n >= 3 }
        },
    )
    .await;
    let stems = hole.stems();
    assert!(
        stems.iter().all(|(_, gossiped_before)| !gossiped_before),
        "an own update was gossiped before its stem hop: {stems:?}"
    );
    // Each swallowed update comes back on gossip once the node's embargo fires
    // (2-4 s after the hop).
    let first = stems.iter().take(3).map(|(id, _)| *id).collect::<Vec<_>>();
    for id in first {
        let m = node
            .mempool()
            .get(id)
            .await
            .unwrap()
            .or(node_block_msg(&node, id).await)
            .expect("the node keeps its own update until it is mined");
        let gossip_id = message_id(&m.encode());
        support::eventually(
            Duration::from_secs(20),
            "the embargo publishes a swallowed update",
            || {
                let saw = hole.saw(&gossip_id);
                async move { saw }
            },
        )
        .await;
    }
    hole.stop();
}

/// `id` as a block of the node's best chain carries it, if one does.
async fn node_block_msg(node: &Node, id: swarm_chain::MsgId) -> Option<UpdateMsg> {
    for b in support::best_blocks(node.chain()).await {
        if let Some(m) = b.msgs().iter().find(|m| m.id() == id) {
            return Some(m.clone());
        }
    }
    None
}

fn signed(g: &Genesis, base: swarm_chain::BlockHash, seed: u64) -> UpdateMsg {
    let n = usize::try_from(g.config().model.param_count).unwrap();
    support::signed_update(g, base, seed, n)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_relay_takes_valid_stem_updates_and_refuses_the_rest_unchanged() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, relay())
        .await
        .expect("test exceeded its budget");
}

async fn relay() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let mut opts = support::options(&genesis, &dir.path().join("a"), Vec::new(), 1);
    // A still tip: every update below is on it.
    opts.train = false;
    opts.mine = false;
    let node = Node::start(opts).await.unwrap();
    let addr = support::listen_addr(&node).await;
    let peer = RawPeer::attach(&node, &addr).await;
    let node_id = node.net().unwrap().local_peer_id();
    let g = node.chain().genesis().clone();
    let limits = g.decode_limits();
    let tip = node.chain().tip().hash;
    let ask = |bytes: Vec<u8>| {
        let client = peer.client.clone();
        async move {
            let answer = client.request(node_id, bytes).await.unwrap();
            Response::decode(&answer, &limits).unwrap()
        }
    };

    let good = signed(&g, tip, 3);
    assert_eq!(
        ask(Request::Stem(Box::new(good.clone())).encode()).await,
        Response::Taken
    );
    assert!(node.mempool().get(good.id()).await.unwrap().is_some());
    // The relay's only peer is the one it came from, so it publishes.
    let gossip_id = message_id(&good.encode());
    support::eventually(Duration::from_secs(20), "the relay publishes", || {
        let saw = peer.saw(&gossip_id);
        async move { saw }
    })
    .await;

    let mut sig = *signed(&g, tip, 4).signature();
    sig[5] ^= 0x40;
    let forged = UpdateMsg::from_parts(signed(&g, tip, 4).parts().clone(), sig);
    assert_eq!(
        ask(Request::Stem(Box::new(forged.clone())).encode()).await,
        Response::Error(ErrorCode::Malformed)
    );
    let mut garbage = Request::Stem(Box::new(signed(&g, tip, 5))).encode();
    garbage.truncate(garbage.len() / 2);
    assert_eq!(ask(garbage).await, Response::Error(ErrorCode::Malformed));
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(node.mempool().get(forged.id()).await.unwrap().is_none());
    assert!(
        node.mempool()
            .get(signed(&g, tip, 5).id())
            .await
            .unwrap()
            .is_none()
    );
    assert!(!peer.saw(&message_id(&forged.encode())));
    assert_eq!(node.mempool().status().count, 1, "only the valid update");
    peer.stop();
}
