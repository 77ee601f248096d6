//! Snapshot sync between real nodes: a pruned node serves a chain whose early bodies it
//! has deleted; a fresh pruning node cannot replay that chain from genesis, so it fetches
//! the headers, one recent state and the window's bodies, checks them, starts from there,
//! and then syncs the blocks above it block by block to the same tip and model root.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::path::Path;
use std::time::{Duration, Instant};

use ed25519_dalek::SigningKey;
use swarm_chain::blocktree::{Chain, ChainOptions};
use swarm_chain::testkit::seal_with_pow;
use swarm_chain::{Block, BlockHash, UpdateMsg, UpdateParts, UpdateStats, build_template};
use swarm_node::chain_service::now_ms;
use swarm_node::node::Node;
use swarm_worker::genesis::{NodeGenesis, build_config};

/// Bodies the serving node keeps.
const KEEP: u64 = 64;

/// Two signed updates on `base` for block `height`.
fn updates(g: &NodeGenesis, base: BlockHash, height: u64) -> Vec<UpdateMsg> {
    let dim = g.genesis.config().model.param_count as usize;
    (0..2u64)
        .map(|i| {
            let mut sk = [9u8; 32];
            sk[..8].copy_from_slice(&height.to_le_bytes());
            sk[8..16].copy_from_slice(&i.to_le_bytes());
            let update = (0..dim)
                .map(|j| ((j as u64 * 3 + height * 7 + i) % 23) as f32 / 500.0 - 0.02)
                .collect();
            let parts = UpdateParts {
                chain_id: g.genesis.chain_id(),
                base,
                pseudonym: [0; 32],
                update,
                samples: 64,
                stats: UpdateStats {
                    episodes: 2,
                    mean_return: height as f32,
                    success_rate: 0.5,
                },
                shares: Vec::new(),
            };
            UpdateMsg::sign(parts, &SigningKey::from_bytes(&sk))
        })
        .collect()
}

/// Builds `height` blocks into a pruned store at `data`.
fn build(data: &Path, g: &NodeGenesis, height: u64) {
    let opts = ChainOptions {
        keep_blocks: Some(KEEP),
        ..ChainOptions::default()
    };
    let mut chain = Chain::open_with(data, g.genesis.clone(), opts).unwrap();
    let tip = height;
    for height in 1..=tip {
        let parent = chain.tip().hash;
        let ph = chain.header(&parent).unwrap();
        let ps = chain.tip_state().clone();
        let t = build_template(
            &g.genesis,
            &chain,
            &ph,
            &ps,
            updates(g, parent, height),
            ph.timestamp_ms + 300,
        )
        .unwrap();
        chain
            .accept_block(Block::new(seal_with_pow(t.header), t.msgs), now_ms())
            .unwrap();
    }
    assert!(chain.anchor() > 0, "the server has pruned");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fresh_node_starts_from_a_pruned_peers_snapshot_and_reaches_its_tip() {
    run(140).await;
}

/// The figure for a long chain: `cargo test --release -p swarm-node --test snapshot_sync
/// -- --ignored --nocapture` (3 600 blocks: an hour of the devnet's 1 s blocks).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a measurement: builds a 3 600-block chain first"]
async fn snapshot_sync_of_an_hour_of_blocks() {
    run(3_600).await;
}

async fn run(height: u64) {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let mut spec = support::test_spec(0x207f_ffff);
    // Old enough that `height` blocks 300 ms apart are all in the past.
    spec.timestamp_ms = now_ms() - 2 * 3_600_000;
    let genesis_file = support::write_genesis(dir.path(), &spec);
    let g = NodeGenesis::from_config(build_config(&spec).unwrap()).unwrap();
    let served = dir.path().join("served");
    build(&served, &g, height);

    let mut a_opts = support::options(&genesis_file, &served, Vec::new(), 1);
    (a_opts.mine, a_opts.train, a_opts.keep_blocks) = (false, false, Some(KEEP));
    let a = Node::start(a_opts).await.unwrap();
    let want = a.chain().tip();
    assert_eq!(want.height, height);
    let addr = support::listen_addr(&a).await;

    let started = Instant::now();
    let mut b_opts = support::options(&genesis_file, &dir.path().join("fresh"), vec![addr], 2);
    (b_opts.mine, b_opts.train) = (false, false);
    b_opts.keep_blocks = Some(swarm_chain::blocktree::DEFAULT_KEEP_BLOCKS);
    let b = Node::start(b_opts).await.unwrap();
    support::eventually(
        Duration::from_secs(60),
        "the fresh node reaches the tip",
        || {
            let tip = b.chain().tip();
            async move { tip == want }
        },
    )
    .await;
    eprintln!(
        "snapshot sync of {height} blocks: at the tip after {:.2} s",
        started.elapsed().as_secs_f64()
    );

    // It started from the snapshot at the highest multiple of 32 at or below the tip and
    // holds every header, but no body or state below its anchor.
    assert_eq!(b.chain().anchor(), height / 32 * 32);
    assert_eq!(
        b.chain().header_at(10).await.unwrap(),
        a.chain().header_at(10).await.unwrap()
    );
    assert!(b.chain().block_at(10).await.unwrap().is_none());
    assert!(b.chain().block_at(height).await.unwrap().is_some());
    let (sa, sb) = (
        a.chain().state_at(want.hash).await.unwrap().unwrap(),
        b.chain().state_at(want.hash).await.unwrap().unwrap(),
    );
    assert_eq!(sa, sb);
    assert_eq!(sb.model_root(), want.model_root);
    for n in [a, b] {
        n.shutdown().await;
    }
}
