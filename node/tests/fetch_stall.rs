//! A relayer that announces compact blocks and never serves their updates must not stall
//! update verdicts. Honest node H (not mining, so its tip stays genesis) is connected to a
//! publisher P, a spy S and an attacker A (raw peers). A floods 40 compact blocks whose
//! headers pass the cheap checks (proof of work at the floor, consistent counts and ids)
//! but whose one update it never hands out: each `GetUpdates` from H waits out the 20 s
//! request timeout. During the flood P publishes 10 valid updates; asserted: at least 9
//! reach S through H within a few seconds (H accepted and forwarded them), and H never
//! has more than the per-relayer cap of fetches outstanding at A.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use support::raw::RawPeer;
use swarm_chain::header::HEADER_VERSION;
use swarm_chain::merkle::msgs_root;
use swarm_chain::{
    BlockHash, CompactBlock, Encode, Genesis, Header, ModelRoot, UpdateMsg, UpdateParts,
    UpdateStats,
};
use swarm_node::chain_service::now_ms;
use swarm_node::fetch_slots::MAX_FETCHES_PER_PEER;
use swarm_node::network::{TopicKind, message_id};
use swarm_node::node::Node;

const BUDGET: Duration = Duration::from_secs(120);
/// Compact blocks in the flood: more than the router's 32 update slots once had.
const FLOOD: u64 = 40;
const HONEST: u64 = 10;
/// How long an honest update may take to cross H under the flood (well under the 20 s
/// request timeout the flood's fetches wait out).
const RELAY: Duration = Duration::from_secs(6);

fn key(seed: u64) -> SigningKey {
    let mut sk = [0x33u8; 32];
    sk[..8].copy_from_slice(&seed.to_le_bytes());
    SigningKey::from_bytes(&sk)
}

/// A valid update on `base` signed by a fresh key.
fn update(g: &Genesis, base: BlockHash, seed: u64) -> UpdateMsg {
    let n = usize::try_from(g.config().model.param_count).unwrap();
    let values = (0..n)
        .map(|j| ((seed as usize * 7 + j * 13) % 23) as f32 * 1e-4 - 1e-3)
        .collect();
    UpdateMsg::sign(
        UpdateParts {
            chain_id: g.chain_id(),
            base,
            pseudonym: [0; 32],
            update: values,
            samples: 32,
            stats: UpdateStats {
                episodes: 1,
                mean_return: 0.0,
                success_rate: 0.0,
            },
            shares: Vec::new(),
        },
        &key(seed),
    )
}

/// A compact block that passes every check made before a fetch, on a parent nobody has,
/// naming one update nobody will serve.
fn unserved_block(g: &Genesis, seed: u64) -> CompactBlock {
    let mut parent = [0u8; 32];
    parent[..8].copy_from_slice(&seed.to_le_bytes());
    parent[31] = 0xbb;
    let parent = BlockHash::from_bytes(parent);
    let m = update(g, parent, 1_000_000 + seed);
    let header = Header {
        version: HEADER_VERSION,
        height: 10 + seed,
        parent,
        timestamp_ms: now_ms(),
        target: g.config().difficulty.asert.pow_limit(),
        msgs_root: msgs_root(&[m.id()]),
        model_root: ModelRoot::from_bytes([2; 32]),
        update_count: 1,
        body_bytes: u32::try_from(swarm_chain::block::body_encoded_len(std::slice::from_ref(
            &m,
        )))
        .unwrap(),
        miner: [0; 32],
        nonce: 0,
    };
    CompactBlock {
        header: swarm_chain::testkit::seal_with_pow(header),
        ids: vec![m.id()],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unserved_compact_blocks_do_not_stall_update_verdicts() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    // The easiest floor: the flood's proof of work is free to make, and H does not mine.
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let mut opts = support::options(&genesis, &dir.path().join("h"), Vec::new(), 1);
    opts.mine = false;
    opts.train = false;
    let h = Node::start(opts).await.unwrap();
    let h_addr = support::listen_addr(&h).await;
    let h_id = h.net().unwrap().local_peer_id();
    let g = Arc::clone(h.chain().genesis());
    let base = h.chain().tip().hash;

    let spy = RawPeer::spawn(&g, vec![h_addr.clone()]).await;
    let publisher = RawPeer::spawn(&g, vec![h_addr.clone()]).await;
    let attacker = RawPeer::spawn(&g, vec![h_addr.clone()]).await;
    for p in [&spy, &publisher, &attacker] {
        p.wait_connected(h_id).await;
    }
    attacker.go_silent();

    // Before the flood: an honest update crosses H to the spy (the meshes are up).
    let warm = update(&g, base, 1);
    let warm_id = publisher.publish(TopicKind::Updates, warm.encode()).await;
    support::eventually(
        Duration::from_secs(20),
        "the spy hears an update via H",
        || {
            let seen = spy.saw(&warm_id);
            async move { seen }
        },
    )
    .await;

    // The flood: every block asks H for a fetch that never returns.
    let blocks = {
        let g = Arc::clone(&g);
        tokio::task::spawn_blocking(move || {
            (0..FLOOD)
                .map(|s| unserved_block(&g, s).encode())
                .collect::<Vec<_>>()
        })
        .await
        .unwrap()
    };
    for b in blocks {
        attacker.publish(TopicKind::Blocks, b).await;
    }
    support::eventually(
        Duration::from_secs(10),
        "H asks the attacker for updates",
        || {
            let n = attacker.withheld();
            async move { n >= 1 }
        },
    )
    .await;
    // Let H take in the rest of the flood before the honest updates follow it.
    tokio::time::sleep(Duration::from_secs(1)).await;

    // Honest updates during the flood; a watcher notes when each reaches the spy.
    let seen_at: Arc<Mutex<HashMap<[u8; 32], Instant>>> = Arc::default();
    let watcher = {
        let (spy_seen, seen_at) = (Arc::clone(&spy.seen), Arc::clone(&seen_at));
        tokio::spawn(async move {
            let deadline = Instant::now() + Duration::from_secs(HONEST) / 10 + RELAY;
            while Instant::now() < deadline {
                let now = Instant::now();
                let gossip = spy_seen.lock().unwrap().gossip.clone();
                {
                    let mut at = seen_at.lock().unwrap();
                    for id in gossip {
                        at.entry(id).or_insert(now);
                    }
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
    };
    let mut published: HashMap<[u8; 32], Instant> = HashMap::new();
    for s in 0..HONEST {
        let m = update(&g, base, 100 + s);
        let data = m.encode();
        let at = Instant::now();
        let id = publisher.publish(TopicKind::Updates, data.clone()).await;
        assert_eq!(id, message_id(&data));
        published.insert(id, at);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    watcher.await.unwrap();
    let seen_at = seen_at.lock().unwrap().clone();
    let latency: HashMap<[u8; 32], Duration> = published
        .iter()
        .filter_map(|(id, at)| seen_at.get(id).map(|s| (*id, s.duration_since(*at))))
        .filter(|(_, d)| *d <= RELAY)
        .collect();
    let mut lat: Vec<Duration> = latency.values().copied().collect();
    lat.sort();
    let asked = attacker.withheld();
    let refused = h.metrics().compact_fetches_refused.get();
    eprintln!(
        "{} of {HONEST} honest updates crossed H within {RELAY:?} under a flood of {FLOOD} \
         unserved compact blocks (latency as seen by a 10 ms poll: p50 {:?}, max {:?}); \
         H asked the attacker for updates {asked} times, refused {refused} fetches",
        lat.len(),
        lat.get(lat.len() / 2),
        lat.last()
    );
    assert!(
        lat.len() as u64 >= HONEST - 1,
        "only {} of {HONEST} honest updates crossed H during the flood",
        lat.len()
    );
    // At most the cap of fetches ever reached the attacker; the rest were refused.
    assert!(
        asked <= MAX_FETCHES_PER_PEER as u64,
        "H asked the silent relayer {asked} times"
    );
    assert!(
        refused >= FLOOD - MAX_FETCHES_PER_PEER as u64,
        "H refused only {refused} fetches"
    );

    spy.stop();
    publisher.stop();
    attacker.stop();
    h.shutdown().await;
}
