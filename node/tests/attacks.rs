//! Invalid data from a peer over the real wire. A raw attacker peer
//! (the crate's own network event loop with hand-made publishes) is connected to honest
//! node H1, which is connected to honest node H2 and to a spy. The attacker publishes
//! malformed, truncated and oversize messages, updates with NaN, a wrong length, a bad
//! signature or another chain's id, replays, and compact blocks that break each consensus
//! rule the testkit can build. Asserted: none is forwarded (the spy and H2 never see one),
//! none changes state (not in either chain, not in either mempool), every invalid one costs
//! the attacker gossip score at H1 and repeated offences get it disconnected and refused on
//! redial (also when only gossipsub itself, not the application, saw the offence), and the
//! honest nodes keep mining and answering RPC throughout.
//!
//! Replays of what the chain already settled, on a node restarted over a stored chain of
//! 110 blocks: updates mined ~100 blocks back, updates mined in the last blocks (their base
//! still in the staleness window), and a fresh update on a base beyond the window. Asserted:
//! each is ignored (not penalised), a spy behind the node never receives one, and the
//! node's mempool never holds one, while a fresh update published after them crosses.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::sync::Arc;
use std::time::Duration;

use support::raw::{RawPeer, connected, score_at};
use swarm_chain::header::HEADER_VERSION;
use swarm_chain::merkle::msgs_root;
use swarm_chain::validate::next_target_for;
use swarm_chain::{
    BlockHash, CompactBlock, Encode, Genesis, Header, ModelRoot, MsgId, UpdateMsg, apply_updates,
};
use swarm_consensus::CompactTarget;
use swarm_node::chain_service::{Tip, now_ms};
use swarm_node::network::{ScoreConfig, TopicKind, message_id};
use swarm_node::node::Node;

const BUDGET: Duration = Duration::from_secs(180);
/// Evidence of a verdict (a score drop, a disconnect) must arrive within this.
const VERDICT: Duration = Duration::from_secs(20);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    UpdGarbage,
    UpdTruncated,
    UpdOversize,
    UpdNan,
    UpdWrongLength,
    UpdBadSignature,
    UpdWrongChain,
    UpdReplay,
    BlkGarbage,
    BlkBadPow,
    BlkWrongTarget,
    BlkWrongHeight,
    BlkTooOld,
    BlkWrongModelRoot,
    BlkWrongMsgsRoot,
    BlkTooManyUpdates,
    BlkDuplicateMsg,
    BlkBadSignature,
    BlkNanUpdate,
    BlkReplayedMsg,
    BlkReplay,
}

impl Kind {
    const ALL: [Self; 21] = [
        Self::UpdGarbage,
        Self::UpdTruncated,
        Self::UpdOversize,
        Self::UpdNan,
        Self::UpdWrongLength,
        Self::UpdBadSignature,
        Self::UpdWrongChain,
        Self::UpdReplay,
        Self::BlkGarbage,
        Self::BlkBadPow,
        Self::BlkWrongTarget,
        Self::BlkWrongHeight,
        Self::BlkTooOld,
        Self::BlkWrongModelRoot,
        Self::BlkWrongMsgsRoot,
        Self::BlkTooManyUpdates,
        Self::BlkDuplicateMsg,
        Self::BlkBadSignature,
        Self::BlkNanUpdate,
        Self::BlkReplayedMsg,
        Self::BlkReplay,
    ];

    /// Replays of what the chain already holds are not offences (an honest relay can send
    /// a late copy): ignored, not penalised. Everything else breaks a rule.
    const fn invalid(self) -> bool {
        !matches!(self, Self::UpdReplay | Self::BlkReplay)
    }
}

/// One hand-made message and what it must not become.
struct Attack {
    kind: Kind,
    topic: TopicKind,
    data: Vec<u8>,
    /// Updates the attacker hands out when H1 rebuilds the compact block.
    serve: Vec<UpdateMsg>,
    /// The block it carries (must never be stored).
    block: Option<BlockHash>,
    /// The updates it carries (must never enter a mempool).
    updates: Vec<MsgId>,
}

/// What an attack is built on: H1's tip, its last block, the rules.
struct Base {
    g: Arc<Genesis>,
    tip: Tip,
    tip_block: swarm_chain::Block<swarm_chain::Checked>,
    /// Block 1: mined before any attacker connected, so no attacker's own gossipsub
    /// knows its bytes (it would refuse to publish a copy of what it received).
    old_block: swarm_chain::Block<swarm_chain::Checked>,
}

use support::{key, signed_update as update};

fn params(g: &Genesis) -> usize {
    usize::try_from(g.config().model.param_count).unwrap()
}

fn garbage(seed: u64, len: usize) -> Vec<u8> {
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

fn with_bad_signature(m: &UpdateMsg) -> UpdateMsg {
    let mut sig = *m.signature();
    sig[5] ^= 0x40;
    UpdateMsg::from_parts(m.parts().clone(), sig)
}

fn with_nan(g: &Genesis, base: BlockHash, seed: u64) -> UpdateMsg {
    let m = update(g, base, seed, params(g));
    let mut parts = m.parts().clone();
    parts.update[3] = f32::NAN;
    UpdateMsg::sign(parts, &key(seed))
}

/// A header on the tip for `msgs`, right in every field but `model_root` (given).
fn header(b: &Base, msgs: &[UpdateMsg], model_root: ModelRoot) -> Header {
    let ids: Vec<MsgId> = msgs.iter().map(UpdateMsg::id).collect();
    Header {
        version: HEADER_VERSION,
        height: b.tip.header.height + 1,
        parent: b.tip.header.hash(),
        timestamp_ms: now_ms().max(b.tip.median_time_past + 1),
        target: next_target_for(&b.g, &b.tip.header),
        msgs_root: msgs_root(&ids),
        model_root,
        update_count: u32::try_from(msgs.len()).unwrap(),
        body_bytes: u32::try_from(swarm_chain::block::body_encoded_len(msgs)).unwrap(),
        miner: [0; 32],
        nonce: 0,
    }
}

fn root_after(b: &Base, msgs: &[UpdateMsg]) -> ModelRoot {
    apply_updates(&b.g, b.tip.info.height + 1, &b.tip.state, msgs, |_| None)
        .map(|s| s.model_root())
        .unwrap_or(ModelRoot::from_bytes([3; 32]))
}

fn compact(h: swarm_chain::SealedHeader, msgs: &[UpdateMsg]) -> CompactBlock {
    CompactBlock {
        header: h,
        ids: msgs.iter().map(UpdateMsg::id).collect(),
    }
}

fn block_attack(kind: Kind, c: &CompactBlock, serve: Vec<UpdateMsg>) -> Attack {
    Attack {
        kind,
        topic: TopicKind::Blocks,
        data: c.encode(),
        block: Some(c.header.hash()),
        updates: serve.iter().map(UpdateMsg::id).collect(),
        serve,
    }
}

/// Builds attack `kind` (variant `seed`) on `b`. CPU-bound (proof of work): run it off the
/// async threads.
fn craft(kind: Kind, b: &Base, seed: u64) -> Attack {
    use swarm_chain::testkit::seal_with_pow;
    let g = &b.g;
    let tip = b.tip.info.hash;
    let n = params(g);
    let upd = |data: Vec<u8>, updates: Vec<MsgId>| Attack {
        kind,
        topic: TopicKind::Updates,
        data,
        serve: Vec::new(),
        block: None,
        updates,
    };
    let valid = |s: u64| update(g, tip, seed * 1000 + s, n);
    match kind {
        Kind::UpdGarbage => upd(garbage(seed, 400), Vec::new()),
        Kind::UpdTruncated => {
            let bytes = valid(1).encode();
            upd(bytes[..bytes.len() / 2].to_vec(), Vec::new())
        }
        Kind::UpdOversize => {
            let mut bytes = valid(1).encode();
            let limit = usize::try_from(g.limits().max_msg_bytes).unwrap();
            bytes.resize(limit + 4096, 0);
            upd(bytes, Vec::new())
        }
        Kind::UpdNan => {
            let m = with_nan(g, tip, seed * 1000 + 1);
            upd(m.encode(), vec![m.id()])
        }
        Kind::UpdWrongLength => upd(update(g, tip, seed * 1000 + 1, n + 1).encode(), Vec::new()),
        Kind::UpdBadSignature => {
            let m = with_bad_signature(&valid(1));
            upd(m.encode(), vec![m.id()])
        }
        Kind::UpdWrongChain => {
            let m = valid(1);
            let mut parts = m.parts().clone();
            parts.chain_id = swarm_chain::ChainId::from_bytes([0xee; 32]);
            let m = UpdateMsg::sign(parts, &key(seed * 1000 + 1));
            upd(m.encode(), vec![m.id()])
        }
        Kind::UpdReplay => {
            let m = b.old_block.msgs()[0].clone();
            upd(m.encode(), Vec::new())
        }
        Kind::BlkGarbage => Attack {
            block: None,
            ..block_attack(kind, &compact(b.tip.header, &[]), Vec::new())
        }
        .with_data(garbage(seed + 77, 200)),
        Kind::BlkBadPow => {
            let msgs = vec![valid(1)];
            let mut h = header(b, &msgs, root_after(b, &msgs));
            let target = swarm_consensus::Target::from_compact(h.target).unwrap();
            while target.is_met_by(h.hash().as_bytes()) {
                h.nonce += 1;
            }
            block_attack(kind, &compact(h.seal(), &msgs), msgs)
        }
        Kind::BlkWrongTarget => {
            let msgs = vec![valid(1)];
            let mut h = header(b, &msgs, root_after(b, &msgs));
            h.target = CompactTarget(0x207f_ffff);
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkWrongHeight => {
            let msgs = vec![valid(1)];
            let mut h = header(b, &msgs, root_after(b, &msgs));
            h.height += 1;
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkTooOld => {
            let msgs = vec![valid(1)];
            let mut h = header(b, &msgs, root_after(b, &msgs));
            h.timestamp_ms = b.tip.median_time_past;
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkWrongModelRoot => {
            let msgs = vec![valid(1)];
            let h = header(b, &msgs, ModelRoot::from_bytes([seed as u8; 32]));
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkWrongMsgsRoot => {
            let msgs = vec![valid(1), valid(2)];
            let h = header(b, &msgs, root_after(b, &msgs));
            let mut c = compact(seal_with_pow(h), &msgs);
            c.ids.swap(0, 1);
            block_attack(kind, &c, msgs)
        }
        Kind::BlkTooManyUpdates => {
            let max = u64::from(g.limits().max_updates);
            let msgs: Vec<UpdateMsg> = (1..=max + 1).map(valid).collect();
            let h = header(b, &msgs, root_after(b, &msgs));
            // Rejected from the header and ids alone: no proof of work needed.
            block_attack(kind, &compact(h.seal(), &msgs), msgs)
        }
        Kind::BlkDuplicateMsg => {
            let m = valid(1);
            let msgs = vec![m.clone(), m];
            let h = header(b, &msgs, root_after(b, &msgs));
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkBadSignature => {
            let msgs = vec![with_bad_signature(&valid(1))];
            let h = header(b, &msgs, root_after(b, &msgs));
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkNanUpdate => {
            let msgs = vec![with_nan(g, tip, seed * 1000 + 1)];
            let h = header(b, &msgs, ModelRoot::from_bytes([9; 32]));
            block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs)
        }
        Kind::BlkReplayedMsg => {
            // An update the tip already carries (its base is still in the window).
            let msgs = vec![b.tip_block.msgs()[0].clone()];
            let h = header(b, &msgs, root_after(b, &msgs));
            let mut a = block_attack(kind, &compact(seal_with_pow(h), &msgs), msgs);
            a.updates.clear(); // it is in the chain, legitimately
            a
        }
        Kind::BlkReplay => Attack {
            kind,
            topic: TopicKind::Blocks,
            data: b.old_block.to_compact().encode(),
            serve: b.old_block.msgs().to_vec(),
            block: None,
            updates: Vec::new(),
        },
    }
}

impl Attack {
    fn with_data(mut self, data: Vec<u8>) -> Self {
        self.data = data;
        self
    }
}

async fn base_of(h1: &Node) -> Base {
    let tip = h1.chain().tip_full();
    let tip_block = h1.chain().block(tip.info.hash).await.unwrap().unwrap();
    let old_block = h1.chain().block_at(1).await.unwrap().unwrap();
    Base {
        g: Arc::clone(h1.chain().genesis()),
        tip,
        tip_block,
        old_block,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn invalid_gossip_is_rejected_not_forwarded_and_the_sender_is_banned() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let mut o1 = support::options(&genesis, &dir.path().join("h1"), Vec::new(), 1);
    o1.rpc = Some("127.0.0.1:0".parse().unwrap());
    let h1 = Node::start(o1).await.unwrap();
    let h1_addr = support::listen_addr(&h1).await;
    let h1_net = h1.net().unwrap().clone();
    let h1_id = h1_net.local_peer_id();
    let h2 = Node::start(support::options(
        &genesis,
        &dir.path().join("h2"),
        vec![h1_addr.clone()],
        2,
    ))
    .await
    .unwrap();
    // The spy joins late, once block 1 is older than gossipsub's IHAVE window (3
    // heartbeats): it has then never seen block 1 or its updates, which the replays reuse.
    support::converge(&[&h1, &h2], 5, Duration::from_secs(60)).await;
    let spy = RawPeer::spawn(h1.chain().genesis(), vec![h1_addr.clone()]).await;
    spy.wait_connected(h1_id).await;

    // The honest path works before any attack: H1 mines with H2, and forwards to the spy.
    support::eventually(VERDICT, "the spy hears H1's honest gossip", || async {
        spy.gossip_seen() > 0
    })
    .await;
    let start_height = h1.chain().tip().height;

    let mut sent: Vec<([u8; 32], Attack)> = Vec::new();
    let mut banned = 0;
    let mut a = RawPeer::attach(&h1, &h1_addr).await;
    // H1's Reject verdicts so far (updates and blocks).
    let h1_rejections = || {
        let m = h1.metrics();
        m.updates_rejected.get() + m.blocks_rejected.invalid.get() + m.blocks_rejected.mutated.get()
    };
    for (i, kind) in Kind::ALL.into_iter().enumerate() {
        let b = base_of(&h1).await;
        let seed = i as u64 + 1;
        let attack = tokio::task::spawn_blocking(move || craft(kind, &b, seed))
            .await
            .unwrap();
        a.serve(attack.serve.iter().cloned());
        let before = score_at(&h1_net, a.id()).await.unwrap_or(0.0);
        let rejections_before = h1_rejections();
        assert!(
            !spy.saw(&message_id(&attack.data)),
            "{kind:?}: the spy already knows these bytes, so forwarding could not be told"
        );
        let gid = a.publish(attack.topic, attack.data.clone()).await;
        assert_eq!(gid, message_id(&attack.data));
        let id = a.id();
        if kind.invalid() {
            // A Reject verdict is what penalises the sender. The score shows it unless the
            // decay of earlier penalties outruns a late verdict on a loaded machine, so
            // H1's own count of rejections counts too.
            let rejected_before = rejections_before;
            support::eventually(VERDICT, &format!("H1 penalises {kind:?}"), || async {
                match score_at(&h1_net, id).await {
                    Some(s) => s < before - 1.0 || h1_rejections() > rejected_before,
                    None => true, // disconnected: banned
                }
            })
            .await;
        } else {
            tokio::time::sleep(Duration::from_millis(1500)).await;
            let after = score_at(&h1_net, id).await;
            assert!(
                after.is_some_and(|s| s >= before - 0.5),
                "{kind:?} is not an offence, yet the score went {before} -> {after:?}"
            );
        }
        eprintln!(
            "{kind:?}: score at H1 {before:.1} -> {:?}",
            score_at(&h1_net, id).await
        );
        sent.push((gid, attack));
        // A score below the floor bans, but the disconnect lands a moment after the score
        // shows: wait for it, so the next attack does not go to a closing connection.
        let floor = ScoreConfig::default().disconnect_below;
        if score_at(&h1_net, id).await.is_some_and(|s| s < floor) {
            support::eventually(VERDICT, "H1 disconnects a peer below the floor", || async {
                !connected(&h1_net, id).await
            })
            .await;
        }
        if !connected(&h1_net, id).await {
            banned += 1;
            refused_on_redial(&h1_net, &a).await;
            a.stop();
            a = RawPeer::attach(&h1, &h1_addr).await;
        }
    }
    a.stop();

    // An offence only gossipsub sees (over the topic's size limit: the application never
    // gets the message) must still end in a ban.
    let a = RawPeer::attach(&h1, &h1_addr).await;
    let mut oversize = 0;
    while connected(&h1_net, a.id()).await {
        assert!(
            oversize < 10,
            "still connected after {oversize} oversize messages"
        );
        let b = base_of(&h1).await;
        let seed = 100 + oversize;
        let attack = tokio::task::spawn_blocking(move || craft(Kind::UpdOversize, &b, seed))
            .await
            .unwrap();
        let before = score_at(&h1_net, a.id()).await.unwrap_or(0.0);
        let gid = a.publish(attack.topic, attack.data.clone()).await;
        let id = a.id();
        support::eventually(VERDICT, "H1 penalises an oversize message", || async {
            score_at(&h1_net, id).await.is_none_or(|s| s < before - 1.0)
        })
        .await;
        sent.push((gid, attack));
        oversize += 1;
        // Let the event loop's periodic score check run.
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    banned += 1;
    refused_on_redial(&h1_net, &a).await;
    a.stop();
    eprintln!("{} attacks sent, {banned} attackers banned", sent.len());
    assert!(banned >= 3, "only {banned} bans");

    // Nothing was forwarded, nothing changed state.
    tokio::time::sleep(Duration::from_secs(1)).await;
    for (gid, attack) in &sent {
        assert!(!spy.saw(gid), "{:?} was forwarded to the spy", attack.kind);
        for (name, node) in [("H1", &h1), ("H2", &h2)] {
            if let Some(hash) = attack.block {
                assert!(
                    !node.chain().contains(hash).await.unwrap(),
                    "{name} stored the {:?} block",
                    attack.kind
                );
            }
            for id in &attack.updates {
                assert!(
                    node.mempool().get(*id).await.unwrap().is_none(),
                    "{name}'s mempool holds the {:?} update",
                    attack.kind
                );
            }
        }
    }
    let m2 = h2.metrics();
    assert_eq!(
        (
            m2.updates_rejected.get(),
            m2.blocks_rejected.invalid.get(),
            m2.blocks_rejected.mutated.get()
        ),
        (0, 0, 0),
        "H2 saw invalid data: H1 forwarded something"
    );
    let m1 = h1.metrics();
    let upd_rejects = m1.updates_rejected.get();
    let blk_rejects = m1.blocks_rejected.invalid.get() + m1.blocks_rejected.mutated.get();
    eprintln!("H1 rejected {upd_rejects} updates and {blk_rejects} blocks");
    assert!(upd_rejects >= 6, "H1 rejected only {upd_rejects} updates");
    assert!(blk_rejects >= 11, "H1 rejected only {blk_rejects} blocks");

    // The honest nodes kept going and answer.
    let tip = support::converge(&[&h1, &h2], start_height + 3, Duration::from_secs(60)).await;
    eprintln!(
        "honest tip at height {} (attacks began at {start_height})",
        tip.height
    );
    let h1_rpc = support::client(h1.rpc_addr().unwrap());
    support::rpc(&h1_rpc, |c| c.status())
        .await
        .expect("H1 answers /status");
    assert!(h1.chain().header_at(0).await.unwrap().is_some());

    spy.stop();
    h2.shutdown().await;
    h1.shutdown().await;
}

/// A banned attacker keeps redialling (H1 is its bootstrap peer) and is refused each time.
async fn refused_on_redial(h1: &swarm_node::network::NetworkClient, a: &RawPeer) {
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert!(!connected(h1, a.id()).await, "a banned peer got back in");
}

/// Blocks in the stored chain the replay test starts from.
const DEPTH: u64 = 110;

/// A chain of [`DEPTH`] blocks, 2 updates each, stored in `data` on `genesis_file`'s
/// genesis; returns the updates of each block, by height (index 0: genesis, none) and the
/// block hashes.
fn stored_chain(
    genesis_file: &std::path::Path,
    data: &std::path::Path,
) -> (Vec<Vec<UpdateMsg>>, Vec<BlockHash>) {
    use swarm_chain::blocktree::Chain;
    let genesis = swarm_worker::genesis::NodeGenesis::load(genesis_file).unwrap();
    let g = &genesis.genesis;
    let mut chain = Chain::open(data, g.clone()).unwrap();
    let n = params(g);
    let mut msgs = vec![Vec::new()];
    let mut hashes = vec![chain.tip().hash];
    for height in 1..=DEPTH {
        let parent = chain.tip().hash;
        let ph = chain.header(&parent).unwrap();
        let ps = chain.tip_state().clone();
        let candidates: Vec<UpdateMsg> = (0..2)
            .map(|i| update(g, parent, 50_000 + height * 10 + i, n))
            .collect();
        let t = swarm_chain::build_template(g, &chain, &ph, &ps, candidates, ph.timestamp_ms + 300)
            .unwrap();
        assert_eq!(t.msgs.len(), 2, "block {height} left out an update");
        let block = swarm_chain::Block::new(swarm_chain::testkit::seal_with_pow(t.header), t.msgs);
        let included = block.msgs().to_vec();
        chain.accept_block(block, now_ms()).unwrap();
        msgs.push(included);
        hashes.push(chain.tip().hash);
    }
    assert_eq!(chain.tip().height, DEPTH);
    (msgs, hashes)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replayed_mined_and_stale_updates_are_ignored_and_never_relayed() {
    support::init_logs();
    let _serial = support::serial().await;
    tokio::time::timeout(BUDGET, replays())
        .await
        .expect("test exceeded its budget");
}

async fn replays() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x207f_ffff);
    // The stored blocks are 300 ms apart and must all lie in the past.
    spec.timestamp_ms = now_ms() - 3_600_000;
    let genesis = support::write_genesis(dir.path(), &spec);
    let data = dir.path().join("h1");
    let (msgs, hashes) = {
        let (genesis, data) = (genesis.clone(), data.clone());
        tokio::task::spawn_blocking(move || stored_chain(&genesis, &data))
            .await
            .unwrap()
    };
    // Restarted over the stored chain; it neither mines nor trains, so the tip stays put.
    let mut opts = support::options(&genesis, &data, Vec::new(), 1);
    opts.mine = false;
    opts.train = false;
    let h1 = Node::start(opts).await.unwrap();
    assert_eq!(h1.chain().tip().height, DEPTH);
    let h1_addr = support::listen_addr(&h1).await;
    let h1_net = h1.net().unwrap().clone();
    let g = Arc::clone(h1.chain().genesis());
    let tip = h1.chain().tip().hash;
    let spy = RawPeer::spawn(&g, vec![h1_addr.clone()]).await;
    spy.wait_connected(h1_net.local_peer_id()).await;
    let a = RawPeer::attach(&h1, &h1_addr).await;

    // The path works: a fresh update on the tip crosses H1 to the spy.
    let n = params(&g);
    let fresh = |seed: u64| update(&g, tip, seed, n).encode();
    let warm = a.publish(TopicKind::Updates, fresh(900_001)).await;
    support::eventually(VERDICT, "the spy hears a fresh update", || {
        let seen = spy.saw(&warm);
        async move { seen }
    })
    .await;

    let old: Vec<UpdateMsg> = (DEPTH - 100..DEPTH - 95)
        .flat_map(|h| msgs[h as usize].clone())
        .collect();
    let recent: Vec<UpdateMsg> = (DEPTH - 2..=DEPTH)
        .flat_map(|h| msgs[h as usize].clone())
        .collect();
    let beyond_window = update(&g, hashes[(DEPTH - 10) as usize], 900_002, n);
    let replays: Vec<(&str, UpdateMsg)> = old
        .into_iter()
        .map(|m| ("mined ~100 blocks back", m))
        .chain(
            recent
                .into_iter()
                .map(|m| ("mined in the last 3 blocks", m)),
        )
        .chain(std::iter::once(("based 10 blocks back", beyond_window)))
        .collect();

    let m1 = h1.metrics();
    let verdicts =
        || m1.updates_accepted.get() + m1.updates_ignored.get() + m1.updates_rejected.get();
    let (accepted_before, ignored_before, verdicts_before) = (
        m1.updates_accepted.get(),
        m1.updates_ignored.get(),
        verdicts(),
    );
    let score_before = score_at(&h1_net, a.id()).await.unwrap_or(0.0);
    let mut sent = Vec::new();
    for (what, m) in &replays {
        let gid = a.publish(TopicKind::Updates, m.encode()).await;
        assert!(!spy.saw(&gid), "the spy knew a replay ({what}) beforehand");
        sent.push((gid, *what, m.id()));
    }
    let total = replays.len() as u64;
    support::eventually(VERDICT, "H1 judges every replay", || {
        let done = verdicts() >= verdicts_before + total;
        async move { done }
    })
    .await;
    // Gossip from one relayer is forwarded in order: once an update published after the
    // replays reaches the spy, any replay H1 had accepted would have reached it first.
    let control = a.publish(TopicKind::Updates, fresh(900_003)).await;
    support::eventually(VERDICT, "the spy hears the control update", || {
        let seen = spy.saw(&control);
        async move { seen }
    })
    .await;

    let accepted = m1.updates_accepted.get() - accepted_before;
    let ignored = m1.updates_ignored.get() - ignored_before;
    eprintln!(
        "{total} replays: H1 accepted {accepted} (the control included), ignored {ignored}; \
         attacker score {score_before:.1} -> {:?}",
        score_at(&h1_net, a.id()).await
    );
    for (gid, what, id) in &sent {
        assert!(!spy.saw(gid), "a replay ({what}) was relayed to the spy");
        assert!(
            h1.mempool().get(*id).await.unwrap().is_none(),
            "H1's mempool holds a replay ({what})"
        );
    }
    assert_eq!(accepted, 1, "H1 accepted a replay");
    assert!(
        ignored >= total,
        "H1 ignored only {ignored} of {total} replays"
    );
    assert!(
        connected(&h1_net, a.id()).await,
        "a replay is not an offence, yet the relayer was disconnected"
    );

    a.stop();
    spy.stop();
    h1.shutdown().await;
}
