//! The Dandelion stem over the real wire (DESIGN.md §4, "Stem").
//!
//! 1. A node's own update leaves on a stem request, not on gossip: a raw peer, the node's
//!    only peer, receives the node's update as a stem request before any gossip copy
//!    exists. The raw peer swallows it (answers `Taken`, passes nothing on); the node's
//!    embargo timer then publishes it itself, so a black hole delays an update and never
//!    loses it; but not one mined meanwhile, which nobody needs. Sent back to its
//!    signer, a stem is refused (`Busy`, as any node it passed refuses it, so the sender
//!    tries another peer), neither published nor passed on.
//! 2. A relay that loses the stems it takes is passed over: after the raw peer swallowed
//!    three stems (each published by the relay's embargo), the node hands it no more and
//!    publishes what it is given instead.
//! 3. A relay validates before it passes anything on: a valid stem update is taken, lands
//!    in the relay's mempool and (the relay having no other peer) is published; a
//!    tampered signature and undecodable bytes are refused as malformed and change
//!    nothing (not in the mempool, never gossiped).
//! 4. A relay passes on an update whose base lies on a branch its tip has left (that
//!    branch may still win; refusing would send the signer to a second witness), and
//!    drops one whose base lies deeper than any chain could still carry it: neither enters
//!    its pool, only the first is published.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::time::Duration;

use support::raw::{RawPeer, Stemmed};
use swarm_chain::{BlockHash, CompactBlock, Encode, Genesis, UpdateMsg};
use swarm_node::chain_service::now_ms;
use swarm_node::network::{TopicKind, message_id};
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

/// A node that does not mine: the update its worker signs on a block the raw peer feeds it
/// stays in its pool (the tip stands still), so the embargo publishes it when the black
/// hole keeps it.
async fn own_updates() {
    let dir = tempfile::tempdir().unwrap();
    let (node, hole, stem) = fed_node(dir.path()).await;
    assert!(
        !stem.gossiped_before,
        "an own update was gossiped before its stem hop"
    );
    assert!(node.mempool().get(stem.msg.id()).await.unwrap().is_some());
    let gossip_id = message_id(&stem.msg.encode());
    // A stem that loops back to its signer is refused as every node it passed refuses
    // it: neither published nor passed on (the signer publishing it would name itself),
    // until the embargo.
    assert_eq!(
        ask(&hole, &node, stem_request(&stem.msg)).await,
        Response::Error(ErrorCode::Busy)
    );
    let quiet_until = stem.at + Duration::from_millis(1500);
    tokio::time::sleep_until(quiet_until.into()).await;
    assert!(
        !hole.saw(&gossip_id),
        "the signer published its looped-back stem before its embargo"
    );
    assert_eq!(
        hole.stems()
            .iter()
            .filter(|s| s.msg.id() == stem.msg.id())
            .count(),
        1,
        "the signer passed its looped-back stem on"
    );
    // The embargo fires 2-4 s after the hop.
    gossiped(&hole, gossip_id, "the embargo publishes a swallowed update").await;
    hole.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_embargo_does_not_publish_an_update_mined_meanwhile() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, mined_meanwhile())
        .await
        .expect("test exceeded its budget");
}

/// The raw peer swallows the node's update and mines it into a block of its own: when
/// the signer's embargo fires, the update is no longer in its pool, and publishing it
/// then would only tell a spy who held it.
async fn mined_meanwhile() {
    let dir = tempfile::tempdir().unwrap();
    let (node, hole, stem) = fed_node(dir.path()).await;
    feed_block(&node, &hole, vec![stem.msg.clone()]).await;
    support::eventually(Duration::from_secs(20), "the node takes the block", || {
        let node = &node;
        let id = stem.msg.id();
        async move { node_block_msg(node, id).await.is_some() }
    })
    .await;
    // Past the signer's embargo (2-4 s after the hop).
    tokio::time::sleep_until((stem.at + Duration::from_secs(10)).into()).await;
    assert!(
        !hole.saw(&message_id(&stem.msg.encode())),
        "the embargo published an update already mined"
    );
    hole.stop();
}

/// A node that trains but does not mine, its only peer a raw peer that swallows stems,
/// and the stem of the update its worker signs on a block the raw peer feeds it (the
/// worker signed its genesis update before the raw peer connected, and that one may have
/// reached it too: the one on the fed block is the one that counts).
async fn fed_node(dir: &std::path::Path) -> (Node, RawPeer, Stemmed) {
    let genesis = support::write_genesis(dir, &support::test_spec(0x1e10_0000));
    let mut opts = support::options(&genesis, &dir.join("a"), Vec::new(), 1);
    opts.mine = false;
    let node = Node::start(opts).await.unwrap();
    let addr = support::listen_addr(&node).await;
    let hole = RawPeer::attach(&node, &addr).await;
    hole.wait_connected(node.net().unwrap().local_peer_id())
        .await;
    let g = node.chain().genesis().clone();
    let fed = feed_block(&node, &hole, vec![signed(&g, node.chain().tip().hash, 7)]).await;
    let on_fed = || hole.stems().into_iter().find(|s| s.msg.base() == fed);
    support::eventually(
        Duration::from_secs(60),
        "the node's update on the fed block reaches the raw peer on its stem",
        || {
            let found = on_fed().is_some();
            async move { found }
        },
    )
    .await;
    let stem = on_fed().unwrap();
    (node, hole, stem)
}

/// The raw peer mines `msgs` into a block on the node's tip and announces it (serving
/// the messages); returns its hash.
async fn feed_block(node: &Node, hole: &RawPeer, msgs: Vec<UpdateMsg>) -> BlockHash {
    feed_on(node, hole, node.chain().tip().hash, msgs).await
}

/// [`feed_block`] on `parent`, which may lie off the node's best chain.
async fn feed_on(
    node: &Node,
    hole: &RawPeer,
    parent: BlockHash,
    msgs: Vec<UpdateMsg>,
) -> BlockHash {
    let template = node
        .chain()
        .template(parent, msgs.clone(), now_ms())
        .await
        .unwrap()
        .unwrap();
    let ids: Vec<_> = template.msgs.iter().map(UpdateMsg::id).collect();
    let header =
        tokio::task::spawn_blocking(move || swarm_chain::testkit::seal_with_pow(template.header))
            .await
            .unwrap();
    hole.serve(msgs);
    hole.publish(TopicKind::Blocks, CompactBlock { header, ids }.encode())
        .await;
    header.hash()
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

/// A node that neither trains nor mines (a still tip: every update signed on it stays on
/// it), with `tune` applied to its options; and its listen address.
async fn still_node(
    dir: &std::path::Path,
    tune: impl FnOnce(&mut swarm_node::node::NodeOptions),
) -> (Node, libp2p::Multiaddr) {
    let genesis = support::write_genesis(dir, &support::test_spec(0x1e10_0000));
    let mut opts = support::options(&genesis, &dir.join("a"), Vec::new(), 1);
    opts.train = false;
    opts.mine = false;
    tune(&mut opts);
    let node = Node::start(opts).await.unwrap();
    let addr = support::listen_addr(&node).await;
    (node, addr)
}

/// `msg` as a stem request's bytes.
fn stem_request(msg: &UpdateMsg) -> Vec<u8> {
    Request::Stem(Box::new(msg.clone())).encode()
}

/// Sends `bytes` from the raw peer to the node and decodes the node's answer.
async fn ask(from: &RawPeer, node: &Node, bytes: Vec<u8>) -> Response {
    let node_id = node.net().unwrap().local_peer_id();
    let answer = from.client.request(node_id, bytes).await.unwrap();
    Response::decode(&answer, &node.chain().genesis().decode_limits()).unwrap()
}

/// Waits until the raw peer has received gossip message `id`.
async fn gossiped(peer: &RawPeer, id: [u8; 32], what: &str) {
    support::eventually(Duration::from_secs(20), what, || {
        let saw = peer.saw(&id);
        async move { saw }
    })
    .await;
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
    let (node, addr) = still_node(dir.path(), |_| {}).await;
    let peer = RawPeer::attach(&node, &addr).await;
    let g = node.chain().genesis().clone();
    let tip = node.chain().tip().hash;

    let good = signed(&g, tip, 3);
    assert_eq!(
        ask(&peer, &node, stem_request(&good)).await,
        Response::Taken
    );
    assert!(node.mempool().get(good.id()).await.unwrap().is_some());
    // The relay's only peer is the one it came from, so it publishes.
    gossiped(&peer, message_id(&good.encode()), "the relay publishes").await;

    let mut sig = *signed(&g, tip, 4).signature();
    sig[5] ^= 0x40;
    let forged = UpdateMsg::from_parts(signed(&g, tip, 4).parts().clone(), sig);
    assert_eq!(
        ask(&peer, &node, stem_request(&forged)).await,
        Response::Error(ErrorCode::Malformed)
    );
    let mut garbage = stem_request(&signed(&g, tip, 5));
    garbage.truncate(garbage.len() / 2);
    assert_eq!(
        ask(&peer, &node, garbage).await,
        Response::Error(ErrorCode::Malformed)
    );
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_peer_that_swallows_stems_is_passed_over() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, passed_over())
        .await
        .expect("test exceeded its budget");
}

/// The node relays for one raw peer (the sender) and has one other peer, a black hole:
/// every stem it passes on goes to the hole, until the hole's record passes it over.
async fn passed_over() {
    let dir = tempfile::tempdir().unwrap();
    // Every update below stays wanted on the still tip, so each embargo publishes it.
    let (node, addr) = still_node(dir.path(), |o| o.stem.fluff = 0.01).await;
    let node_id = node.net().unwrap().local_peer_id();
    let sender = RawPeer::attach(&node, &addr).await;
    let hole = RawPeer::attach(&node, &addr).await;
    sender.wait_connected(node_id).await;
    hole.wait_connected(node_id).await;
    let g = node.chain().genesis().clone();
    let tip = node.chain().tip().hash;
    let mut seed = 100;
    let mut send = || {
        seed += 1;
        let msg = signed(&g, tip, seed);
        let (sender, node) = (&sender, &node);
        async move {
            assert_eq!(ask(sender, node, stem_request(&msg)).await, Response::Taken);
            message_id(&msg.encode())
        }
    };
    let published = |id: [u8; 32]| gossiped(&sender, id, "the update is published");
    // Three stems the hole swallows, each out through the node's embargo.
    while hole.stems().len() < 3 {
        let id = send().await;
        published(id).await;
    }
    let swallowed = hole.stems().len();
    for _ in 0..4 {
        let id = send().await;
        published(id).await;
    }
    assert_eq!(
        hole.stems().len(),
        swallowed,
        "the node kept handing stems to a peer that loses them"
    );
    sender.stop();
    hole.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_relay_passes_on_a_side_branch_update_and_drops_a_buried_one() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, side_branch())
        .await
        .expect("test exceeded its budget");
}

/// Branch A (one block) loses to branch B; an update on A's block is passed on while B is
/// a block ahead, and dropped once B has buried A's block below the staleness window.
async fn side_branch() {
    let dir = tempfile::tempdir().unwrap();
    let (node, addr) = still_node(dir.path(), |_| {}).await;
    let node_id = node.net().unwrap().local_peer_id();
    let sender = RawPeer::attach(&node, &addr).await;
    sender.wait_connected(node_id).await;
    let g = node.chain().genesis().clone();
    let genesis = node.chain().tip().hash;
    let a1 = feed_on(&node, &sender, genesis, vec![signed(&g, genesis, 11)]).await;
    stored(&node, a1).await;
    // B leads by one block: A's block is off the best chain but recent.
    let mut b = grow(&node, &sender, genesis, 2, 20).await;
    let recent = signed(&g, a1, 31);
    assert_eq!(
        ask(&sender, &node, stem_request(&recent)).await,
        Response::Taken
    );
    gossiped(
        &sender,
        message_id(&recent.encode()),
        "the relay publishes a side-branch update (no other peer to pass it to)",
    )
    .await;
    assert!(node.mempool().get(recent.id()).await.unwrap().is_none());

    // B buries A's block: more than staleness_blocks + 1 below the tip.
    let window = u64::from(g.limits().staleness_blocks) + 1;
    b = grow(&node, &sender, b, window, 40).await;
    assert_eq!(node.chain().tip().hash, b);
    assert!(node.chain().tip().height > 1 + window);
    let buried = signed(&g, a1, 32);
    assert_eq!(
        ask(&sender, &node, stem_request(&buried)).await,
        Response::Taken
    );
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(
        !sender.saw(&message_id(&buried.encode())),
        "the relay published an update no chain can carry"
    );
    assert!(node.mempool().get(buried.id()).await.unwrap().is_none());
    sender.stop();
}

/// Waits until the node stores `hash`.
async fn stored(node: &Node, hash: BlockHash) {
    support::eventually(Duration::from_secs(20), "the node stores the block", || {
        let chain = node.chain().clone();
        async move { chain.contains(hash).await.unwrap() }
    })
    .await;
}

/// Feeds `blocks` blocks on `parent`, one update each (seeds from `seed`), and waits until
/// the last is the node's tip; returns it.
async fn grow(node: &Node, hole: &RawPeer, parent: BlockHash, blocks: u64, seed: u64) -> BlockHash {
    let g = node.chain().genesis().clone();
    let mut tip = parent;
    for i in 0..blocks {
        tip = feed_on(node, hole, tip, vec![signed(&g, tip, seed + i)]).await;
        stored(node, tip).await;
    }
    support::eventually(Duration::from_secs(20), "the fed branch leads", || {
        let best = node.chain().tip().hash;
        async move { best == tip }
    })
    .await;
    tip
}
