//! Flooding: one raw peer sends 2 000 distinct valid updates a second
//! (fresh keys, the right length, on H1's current tip) and a second raw peer sends hundreds
//! of orphan blocks (valid proof of work at the floor target, unknown parents) to honest
//! node H1, which mines with honest node H2. The orphans come from their own peer because
//! a node fetches a block's missing updates from its relayer a few at a time: from the
//! update flooder, whose own event loop is saturated, too few would arrive to test the
//! orphan pool's bound. Asserted: H1's mempool stays within its configured count and byte
//! limits and its orphan pool within its bound the whole time, honest updates still reach
//! blocks while the flood runs, RPC `/status` keeps answering, and both nodes agree after
//! it. Printed: the flood rate, the pools' high-water marks, `/status` latency and the
//! test process's peak RSS (VmHWM: both nodes and both attackers).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use support::raw::RawPeer;
use swarm_chain::header::HEADER_VERSION;
use swarm_chain::merkle::msgs_root;
use swarm_chain::orphans::DEFAULT_MAX_ORPHANS;
use swarm_chain::{
    BlockHash, CompactBlock, Encode, Genesis, Header, ModelRoot, UpdateMsg, UpdateParts,
    UpdateStats,
};
use swarm_node::chain_service::now_ms;
use swarm_node::mempool::MempoolConfig;
use swarm_node::network::TopicKind;
use swarm_node::node::Node;

const BUDGET: Duration = Duration::from_secs(150);
const FLOOD: Duration = Duration::from_secs(20);
const ORPHANS: u64 = 400;
/// Flood updates a second.
const RATE: u64 = 2_000;

fn key(seed: u64) -> SigningKey {
    let mut sk = [0x5au8; 32];
    sk[..8].copy_from_slice(&seed.to_le_bytes());
    SigningKey::from_bytes(&sk)
}

/// A valid update on `base` signed by a fresh key.
fn update(g: &Genesis, base: BlockHash, seed: u64) -> UpdateMsg {
    let n = usize::try_from(g.config().model.param_count).unwrap();
    let values = (0..n)
        .map(|j| ((seed as usize + j * 13) % 23) as f32 * 1e-4 - 1e-3)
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

/// An orphan: a sealed block on a parent nobody has, at the floor target.
fn orphan(g: &Genesis, seed: u64) -> (CompactBlock, UpdateMsg) {
    let mut parent = [0u8; 32];
    parent[..8].copy_from_slice(&seed.to_le_bytes());
    parent[31] = 0xaa;
    let parent = BlockHash::from_bytes(parent);
    let m = update(g, parent, 1_000_000_000 + seed);
    let header = Header {
        version: HEADER_VERSION,
        height: 50 + seed,
        parent,
        timestamp_ms: now_ms(),
        target: g.config().difficulty.asert.pow_limit(),
        msgs_root: msgs_root(&[m.id()]),
        model_root: ModelRoot::from_bytes([1; 32]),
        update_count: 1,
        body_bytes: u32::try_from(swarm_chain::block::body_encoded_len(std::slice::from_ref(
            &m,
        )))
        .unwrap(),
        miner: [0; 32],
        nonce: 0,
    };
    let sealed = swarm_chain::testkit::seal_with_pow(header);
    (
        CompactBlock {
            header: sealed,
            ids: vec![m.id()],
        },
        m,
    )
}

#[derive(Debug, Default)]
struct Peaks {
    pool_count: usize,
    pool_bytes: usize,
    orphans: usize,
    status_ms: u128,
    polls: u64,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn flood_of_valid_updates_and_orphans_stays_bounded_and_honest_updates_get_in() {
    support::init_logs();
    tokio::time::timeout(BUDGET, run())
        .await
        .expect("test exceeded its budget");
}

async fn run() {
    let dir = tempfile::tempdir().unwrap();
    // About 2^16 hashes a block: orphans with real proof of work are cheap to make.
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1f00_ffff));
    let mut o1 = support::options(&genesis, &dir.path().join("h1"), Vec::new(), 1);
    o1.rpc = Some("127.0.0.1:0".parse().unwrap());
    let h1 = Node::start(o1).await.unwrap();
    let h1_addr = support::listen_addr(&h1).await;
    let h2 = Node::start(support::options(
        &genesis,
        &dir.path().join("h2"),
        vec![h1_addr.clone()],
        2,
    ))
    .await
    .unwrap();
    support::converge(&[&h1, &h2], 2, Duration::from_secs(60)).await;
    let g = Arc::clone(h1.chain().genesis());
    let cfg = MempoolConfig::for_genesis(&g);
    let hwm_before = support::vm_hwm_kib();

    let attacker = RawPeer::spawn(&g, vec![h1_addr.clone()]).await;
    attacker
        .wait_connected(h1.net().unwrap().local_peer_id())
        .await;

    // Orphans first (built off the async threads: proof of work), served on request.
    let orphans = {
        let g = Arc::clone(&g);
        tokio::task::spawn_blocking(move || (0..ORPHANS).map(|s| orphan(&g, s)).collect::<Vec<_>>())
            .await
            .unwrap()
    };
    let orphaner = RawPeer::spawn(&g, vec![h1_addr.clone()]).await;
    orphaner
        .wait_connected(h1.net().unwrap().local_peer_id())
        .await;
    orphaner.serve(orphans.iter().map(|(_, m)| m.clone()));

    // The update flood: a blocking thread signs updates on H1's current tip, the
    // publisher sends them as fast as the attacker's event loop takes them.
    let stop = Arc::new(AtomicBool::new(false));
    let ours = Arc::new(Mutex::new(HashSet::new()));
    let published = Arc::new(AtomicU64::new(0));
    // A short queue, so each update's base is still the tip (or in the staleness window)
    // when it goes out.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(64);
    let signer = {
        let (g, stop, ours, tip) = (
            Arc::clone(&g),
            Arc::clone(&stop),
            Arc::clone(&ours),
            h1.chain().watch_tip(),
        );
        std::thread::spawn(move || {
            let mut seed = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let base = tip.borrow().info.hash;
                seed += 1;
                let m = update(&g, base, seed);
                ours.lock().unwrap().insert(*m.pseudonym());
                if tx.blocking_send(m.encode()).is_err() {
                    break;
                }
            }
        })
    };
    let orphan_publisher = {
        let client = orphaner.client.clone();
        let orphans: Vec<Vec<u8>> = orphans.iter().map(|(c, _)| c.encode()).collect();
        let stop = Arc::clone(&stop);
        tokio::spawn(async move {
            // Spread over the first half of the flood, so the pool fills while it runs.
            let gap = FLOOD / 2 / u32::try_from(ORPHANS).unwrap();
            for o in orphans {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let _ = client.publish(TopicKind::Blocks, o).await;
                tokio::time::sleep(gap).await;
            }
        })
    };
    let publisher = {
        let (client, published) = (attacker.client.clone(), Arc::clone(&published));
        tokio::spawn(async move {
            let mut n = 0u64;
            // Paced at RATE: faster than the node takes them, the attacker's own publish
            // queue (in this process) would dominate the memory figure.
            let mut tick = tokio::time::interval(Duration::from_millis(10));
            while let Some(data) = rx.recv().await {
                if n.is_multiple_of(RATE / 100) {
                    tick.tick().await;
                }
                if client.publish(TopicKind::Updates, data).await.is_ok() {
                    published.fetch_add(1, Ordering::Relaxed);
                }
                n += 1;
            }
        })
    };

    let start = Instant::now();
    let h_start = h1.chain().tip().height;
    let mut peaks = Peaks::default();
    // The whole request within 10 s, under flood.
    let client = swarm_api::RpcClient::with_timeout(
        &format!("http://{}", h1.rpc_addr().unwrap()),
        Duration::from_secs(10),
    );
    while start.elapsed() < FLOOD {
        let pool = h1.mempool().status();
        peaks.pool_count = peaks.pool_count.max(pool.count);
        peaks.pool_bytes = peaks.pool_bytes.max(pool.bytes);
        assert!(
            pool.count <= cfg.max_count && pool.bytes <= cfg.max_bytes,
            "mempool over its limits: {} msgs / {} bytes (limits {} / {})",
            pool.count,
            pool.bytes,
            cfg.max_count,
            cfg.max_bytes
        );
        let orphans = h1.chain().orphan_count().await.unwrap();
        peaks.orphans = peaks.orphans.max(orphans);
        assert!(orphans <= DEFAULT_MAX_ORPHANS, "{orphans} orphans held");
        let t = Instant::now();
        support::rpc(&client, |c| c.status())
            .await
            .expect("/status did not answer within 10 s under flood");
        peaks.status_ms = peaks.status_ms.max(t.elapsed().as_millis());
        peaks.polls += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    stop.store(true, Ordering::Relaxed);
    let flood_secs = start.elapsed().as_secs_f64();
    let h_end = h1.chain().tip().height;
    signer.join().unwrap();
    publisher.await.unwrap();
    orphan_publisher.await.unwrap();
    let sent = published.load(Ordering::Relaxed);
    let hwm_after = support::vm_hwm_kib();
    attacker.stop();
    orphaner.stop();

    let tip = support::converge(&[&h1, &h2], h_end, Duration::from_secs(60)).await;
    let blocks = support::best_blocks(h1.chain()).await;
    support::assert_unique_msgs(&blocks);
    let ours = std::mem::take(&mut *ours.lock().unwrap());
    let (mut honest, mut flood) = (0, 0);
    for b in blocks
        .iter()
        .filter(|b| (h_start + 1..=h_end).contains(&b.header().height))
    {
        for m in b.msgs() {
            if ours.contains(m.pseudonym()) {
                flood += 1;
            } else {
                honest += 1;
            }
        }
    }
    let m1 = h1.metrics();
    eprintln!(
        "flood: {sent} updates published in {flood_secs:.1} s ({:.0}/s), {ORPHANS} orphans; \
         H1 accepted {} / ignored {} / rejected {} updates, {} orphans parked",
        sent as f64 / flood_secs,
        m1.updates_accepted.get(),
        m1.updates_ignored.get(),
        m1.updates_rejected.get(),
        m1.blocks_orphaned.get()
    );
    eprintln!(
        "peaks: mempool {} msgs / {} bytes (limits {} / {}), orphans {} (limit {}), \
         /status max {} ms over {} polls",
        peaks.pool_count,
        peaks.pool_bytes,
        cfg.max_count,
        cfg.max_bytes,
        peaks.orphans,
        DEFAULT_MAX_ORPHANS,
        peaks.status_ms,
        peaks.polls
    );
    eprintln!(
        "blocks {}..={h_end} during the flood: {honest} honest updates, {flood} flood updates; \
         tip {} at height {}",
        h_start + 1,
        tip.hash,
        tip.height
    );
    eprintln!(
        "VmHWM (whole test process: 2 nodes + 2 attackers): {:?} KiB before the flood, {:?} KiB after",
        hwm_before, hwm_after
    );
    assert!(
        sent >= 2_000,
        "the flood was too thin to test anything: {sent}"
    );
    assert!(
        peaks.orphans >= DEFAULT_MAX_ORPHANS / 2,
        "the orphan flood never reached the pool: peak {}",
        peaks.orphans
    );
    assert!(h_end >= h_start + 3, "production stalled under the flood");
    assert!(
        honest >= 3,
        "only {honest} honest updates reached blocks {}..={h_end} under the flood",
        h_start + 1
    );

    h2.shutdown().await;
    h1.shutdown().await;
}
