//! Sync: the state machine without a network (locator -> headers -> block pages in chain
//! order, a failed request retried on another peer, genesis mismatch disconnects, orphans
//! fetch ancestors), and end to end on 127.0.0.1 (a late joiner syncs a stored chain; a
//! node on another genesis is disconnected). Every network test is bounded and tears down.

#![allow(clippy::unwrap_used)]

mod support;
use swarm_chain::testkit as kit;

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use swarm_chain::blocktree::Chain;
use swarm_chain::{Block, BlockHash, Header, ModelRoot, MsgsRoot, SealedHeader};
use swarm_consensus::pow::{SearchOutcome, search};
use swarm_consensus::work::Work;
use swarm_consensus::{CompactTarget, Target, U256};
use swarm_node::network::{self, Keypair, NetworkClient, NetworkConfig, NetworkEvent, PeerId};
use swarm_node::sync::{self, Action, Input, SyncConfig, SyncManager, SyncTiming};
use swarm_node::wire::{ErrorCode, MAX_HEADERS, Request, Response, Status};

// ------------------------------------------------------------------ the state machine

const EASY: CompactTarget = CompactTarget(0x207f_ffff);

/// A header chain (index = height, 0 = genesis) with valid proof of work and empty bodies.
fn fake_chain(len: u64, salt: u8) -> Vec<SealedHeader> {
    let target = Target::from_compact(EASY).unwrap();
    let mut out: Vec<SealedHeader> = Vec::new();
    for height in 0..len {
        let h = Header {
            version: swarm_chain::header::HEADER_VERSION,
            height,
            parent: out.last().map_or(BlockHash::ZERO, SealedHeader::hash),
            timestamp_ms: height,
            target: EASY,
            msgs_root: MsgsRoot::from_bytes([salt; 32]),
            model_root: ModelRoot::ZERO,
            update_count: 0,
            body_bytes: 4,
            miner: [0; 32],
            nonce: 0,
        };
        let SearchOutcome::Found { nonce, .. } =
            search(&h.to_bytes(), 0..u64::MAX, &target, &AtomicBool::new(false))
        else {
            panic!("no nonce");
        };
        out.push(Header { nonce, ..h }.seal());
    }
    out
}

fn status_of(chain: &[SealedHeader], height: u64) -> Status {
    Status {
        genesis: chain[0].hash(),
        tip: chain[height as usize].hash(),
        height,
        total_work: Work::from_u256(U256::from(height + 1)),
        anchor: 0,
    }
}

/// A remote peer answering from `chain`, at most `page` blocks per answer.
struct Remote {
    chain: Vec<SealedHeader>,
    page: usize,
}

impl Remote {
    fn answer(&self, req: &Request) -> Response {
        match req {
            Request::Status(_) => {
                Response::Status(status_of(&self.chain, self.chain.len() as u64 - 1))
            }
            Request::GetHeaders { locator, max } => {
                let start = locator
                    .iter()
                    .find_map(|l| self.chain.iter().position(|h| h.hash() == *l))
                    .map_or(1, |p| p + 1);
                Response::Headers(
                    self.chain
                        .iter()
                        .skip(start)
                        .take(*max as usize)
                        .copied()
                        .collect(),
                )
            }
            Request::GetBlocks { hashes } => Response::Blocks(
                hashes
                    .iter()
                    .map_while(|h| self.chain.iter().find(|x| x.hash() == *h))
                    .take(self.page)
                    .map(|h| Block::new(*h, vec![]))
                    .collect(),
            ),
            Request::GetUpdates { .. } => Response::Updates(vec![]),
            Request::GetState { .. } => Response::Error(ErrorCode::Unavailable),
            Request::Stem(_) => Response::Error(ErrorCode::Unavailable),
        }
    }
}

fn manager(chain: &[SealedHeader], local_height: u64) -> SyncManager {
    let locator = vec![chain[local_height as usize].hash(), chain[0].hash()];
    SyncManager::new(
        SyncConfig::default(),
        chain[0].hash(),
        status_of(chain, local_height),
        locator,
    )
}

/// Runs the manager against remotes until nothing is outstanding; returns the heights
/// submitted, in order. `fail` decides (by request count) which block requests fail.
fn drive(
    mgr: &mut SyncManager,
    remotes: &[(PeerId, Remote)],
    chain: &[SealedHeader],
    mut fail: impl FnMut(usize, PeerId) -> bool,
) -> (Vec<u64>, Vec<(PeerId, Request)>) {
    let mut submitted = Vec::new();
    let mut sent = Vec::new();
    let mut inbox: Vec<Input> = Vec::new();
    for (p, _) in remotes {
        inbox.push(Input::PeerConnected(*p));
    }
    let mut block_requests = 0;
    let mut steps = 0;
    while let Some(input) = inbox.pop() {
        steps += 1;
        assert!(steps < 100_000, "sync does not terminate");
        // Answer in FIFO order of the actions, but feed answers back LIFO: responses
        // arrive out of order.
        for a in mgr.handle(input) {
            match a {
                Action::Send { peer, id, request } => {
                    sent.push((peer, request.clone()));
                    let remote = &remotes.iter().find(|(p, _)| *p == peer).unwrap().1;
                    if matches!(request, Request::GetBlocks { .. }) {
                        block_requests += 1;
                        if fail(block_requests, peer) {
                            inbox.insert(0, Input::Failed { peer, id });
                            continue;
                        }
                    }
                    inbox.insert(
                        0,
                        Input::Response {
                            peer,
                            id,
                            response: remote.answer(&request),
                        },
                    );
                }
                Action::Submit { blocks, .. } => {
                    let last = blocks.last().unwrap().header().height;
                    submitted.extend(blocks.iter().map(|b| b.header().height));
                    inbox.push(Input::Submitted { ok: true });
                    inbox.push(Input::LocalTip {
                        status: status_of(chain, last),
                        locator: vec![chain[last as usize].hash(), chain[0].hash()],
                    });
                }
                Action::Disconnect { .. } => panic!("unexpected disconnect"),
            }
        }
    }
    (submitted, sent)
}

#[test]
fn late_joiner_fetches_headers_by_locator_then_blocks_in_order() {
    let chain = fake_chain(2600, 1);
    let mut mgr = manager(&chain, 0);
    let peer = PeerId::random();
    let remotes = [(
        peer,
        Remote {
            chain: chain.clone(),
            page: 5,
        },
    )];
    let (submitted, sent) = drive(&mut mgr, &remotes, &chain, |_, _| false);
    assert_eq!(
        submitted,
        (1..2600).collect::<Vec<u64>>(),
        "every block once, in order"
    );
    let headers: Vec<&Request> = sent
        .iter()
        .map(|(_, r)| r)
        .filter(|r| matches!(r, Request::GetHeaders { .. }))
        .collect();
    // 2599 headers: a full page of 2000, then the rest; the second request continues
    // from the last header of the first.
    assert_eq!(headers.len(), 2);
    let Request::GetHeaders { locator, max } = headers[1] else {
        unreachable!()
    };
    assert_eq!(*max, MAX_HEADERS);
    assert_eq!(locator[0], chain[2000].hash());
    assert!(!mgr.is_syncing());
    // Pages were partial (5 of 16): the rest of each batch was asked for again.
    let blocks = sent
        .iter()
        .filter(|(_, r)| matches!(r, Request::GetBlocks { .. }))
        .count();
    assert!(blocks > 2599 / 16, "{blocks} block requests");
}

#[test]
fn restarted_node_resumes_from_its_tip() {
    let chain = fake_chain(60, 2);
    let mut mgr = manager(&chain, 41);
    let peer = PeerId::random();
    let remotes = [(
        peer,
        Remote {
            chain: chain.clone(),
            page: 16,
        },
    )];
    let (submitted, sent) = drive(&mut mgr, &remotes, &chain, |_, _| false);
    assert_eq!(submitted, (42..60).collect::<Vec<u64>>());
    let first = sent.iter().find_map(|(_, r)| match r {
        Request::GetHeaders { locator, .. } => Some(locator.clone()),
        _ => None,
    });
    assert_eq!(
        first.unwrap()[0],
        chain[41].hash(),
        "locator starts at the stored tip"
    );
}

#[test]
fn failed_block_requests_are_retried_on_another_peer() {
    let chain = fake_chain(100, 3);
    let mut mgr = manager(&chain, 0);
    let (a, b) = (PeerId::random(), PeerId::random());
    let remotes = [
        (
            a,
            Remote {
                chain: chain.clone(),
                page: 16,
            },
        ),
        (
            b,
            Remote {
                chain: chain.clone(),
                page: 16,
            },
        ),
    ];
    // Every block request to `a` fails (a timeout, as the task reports it).
    let (submitted, sent) = drive(&mut mgr, &remotes, &chain, |_, p| p == a);
    assert_eq!(submitted, (1..100).collect::<Vec<u64>>());
    let to_b = sent
        .iter()
        .filter(|(p, r)| *p == b && matches!(r, Request::GetBlocks { .. }))
        .count();
    let to_a = sent
        .iter()
        .filter(|(p, r)| *p == a && matches!(r, Request::GetBlocks { .. }))
        .count();
    assert!(to_b > 0);
    // Requests already in flight when the last failure lands still count.
    let cfg = SyncConfig::default();
    let bound = cfg.max_failures as usize + cfg.max_in_flight_per_peer - 1;
    assert!(
        to_a <= bound,
        "a failing peer stops being asked ({to_a} > {bound})"
    );
    assert_eq!(mgr.stats().failures as usize, to_a);
}

#[test]
fn peer_on_another_genesis_is_disconnected_and_blocked() {
    let chain = fake_chain(5, 4);
    let other = fake_chain(5, 5);
    let mut mgr = manager(&chain, 0);
    let peer = PeerId::random();
    let actions = mgr.handle(Input::PeerConnected(peer));
    let [
        Action::Send {
            id,
            request: Request::Status(s),
            ..
        },
    ] = actions.as_slice()
    else {
        panic!("expected a status request, got {actions:?}");
    };
    assert_eq!(s.genesis, chain[0].hash());
    let actions = mgr.handle(Input::Response {
        peer,
        id: *id,
        response: Response::Status(status_of(&other, 4)),
    });
    assert_eq!(
        actions,
        vec![Action::Disconnect {
            peer,
            block: true,
            reason: "another genesis"
        }]
    );
    assert!(mgr.peer_statuses().is_empty());
    assert_eq!(mgr.stats().wrong_genesis, 1);
    // The same through the peer's own status request.
    let peer2 = PeerId::random();
    let actions = mgr.handle(Input::PeerStatus {
        peer: peer2,
        status: status_of(&other, 4),
    });
    assert!(matches!(
        actions.as_slice(),
        [Action::Disconnect { block: true, .. }]
    ));
}

#[test]
fn headers_that_do_not_link_fault_the_peer() {
    let chain = fake_chain(30, 6);
    let mut mgr = manager(&chain, 0);
    let peer = PeerId::random();
    mgr.handle(Input::PeerConnected(peer));
    let actions = mgr.handle(Input::PeerStatus {
        peer,
        status: status_of(&chain, 29),
    });
    let Some((id, _)) = actions.iter().find_map(|a| match a {
        Action::Send {
            id,
            request: Request::GetHeaders { locator, .. },
            ..
        } => Some((*id, locator.clone())),
        _ => None,
    }) else {
        panic!("no headers request: {actions:?}");
    };
    // A gap: heights 1..5 then 7..10.
    let mut bad: Vec<SealedHeader> = chain[1..5].to_vec();
    bad.extend_from_slice(&chain[7..10]);
    let actions = mgr.handle(Input::Response {
        peer,
        id,
        response: Response::Headers(bad),
    });
    assert!(
        !actions.iter().any(|a| matches!(
            a,
            Action::Send {
                request: Request::GetBlocks { .. },
                ..
            }
        )),
        "no blocks asked for from a broken header chain: {actions:?}"
    );
    assert_eq!(mgr.stats().headers, 0);
    assert_eq!(mgr.stats().failures, 1);
}

#[test]
fn orphan_fetches_ancestors_from_the_relayer() {
    let chain = fake_chain(20, 7);
    let mut mgr = manager(&chain, 10);
    let peer = PeerId::random();
    mgr.handle(Input::PeerConnected(peer));
    // The peer's status says nothing new (it was at our height) ...
    let none = mgr.handle(Input::PeerStatus {
        peer,
        status: status_of(&chain, 10),
    });
    assert!(none.is_empty(), "{none:?}");
    // ... then it relays block 19, whose parent we lack.
    let actions = mgr.handle(Input::Orphan {
        peer,
        missing_parent: chain[18].hash(),
    });
    let [
        Action::Send {
            peer: to,
            request: Request::GetHeaders { locator, .. },
            ..
        },
    ] = actions.as_slice()
    else {
        panic!("expected a headers request, got {actions:?}");
    };
    assert_eq!(*to, peer);
    assert_eq!(locator[0], chain[10].hash());
}

// ------------------------------------------------------------------ end to end

const WAIT: Duration = Duration::from_secs(60);

struct TestNode {
    net: NetworkClient,
    svc: support::Services,
    addr: network::Multiaddr,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    disconnected: Arc<std::sync::Mutex<HashSet<PeerId>>>,
}

impl TestNode {
    async fn start(chain: Chain, dial: Option<network::Multiaddr>) -> Self {
        let svc = support::services(chain);
        let chain_id = svc.chain.genesis().chain_id().to_hex();
        let mut cfg = NetworkConfig::new(Keypair::generate_ed25519(), chain_id);
        cfg.listen = vec!["/ip4/127.0.0.1/tcp/0".parse().unwrap()];
        cfg.mdns = false;
        cfg.heartbeat = Duration::from_millis(200);
        cfg.bootstrap = dial.into_iter().collect();
        let (net, mut events, event_loop) = network::new(cfg).unwrap();
        let mut tasks = vec![tokio::spawn(event_loop.run())];
        let metrics = Arc::new(swarm_node::metrics::Metrics::default());
        let sync = sync::spawn_with(
            SyncConfig::default(),
            SyncTiming {
                request_timeout: Duration::from_secs(5),
                status_interval: Duration::from_secs(2),
            },
            sync::Parts {
                chain: svc.chain.clone(),
                mempool: svc.mempool.clone(),
                net: net.clone(),
                metrics,
            },
            svc.supervisor.guard("sync"),
        );
        let addr = loop {
            match tokio::time::timeout(WAIT, events.recv())
                .await
                .unwrap()
                .unwrap()
            {
                NetworkEvent::Listening { address } => break address,
                _ => continue,
            }
        };
        let disconnected = Arc::new(std::sync::Mutex::new(HashSet::new()));
        let seen = Arc::clone(&disconnected);
        // A minimal router: what the node's router (node/src/router.rs) does for sync.
        tasks.push(tokio::spawn(async move {
            while let Some(e) = events.recv().await {
                match e {
                    NetworkEvent::PeerConnected { peer, outbound, .. } => {
                        sync.peer_connected(peer, outbound);
                    }
                    NetworkEvent::PeerDisconnected { peer } => {
                        seen.lock().unwrap().insert(peer);
                        sync.peer_disconnected(peer);
                    }
                    NetworkEvent::InboundRequest { peer, id, data } => {
                        sync.inbound_request(peer, id, data);
                    }
                    _ => {}
                }
            }
        }));
        Self {
            net,
            svc,
            addr,
            tasks,
            disconnected,
        }
    }

    async fn stop(self) {
        for t in &self.tasks {
            t.abort();
        }
        drop(self.net);
        self.svc.service.shutdown().await;
    }
}

fn open(dir: &std::path::Path, g: swarm_chain::Genesis) -> Chain {
    Chain::open(dir, g).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn late_joiner_syncs_a_stored_chain_and_foreign_genesis_is_dropped() {
    let (da, db, dc) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let mut chain_a = open(da.path(), kit::genesis());
    kit::grow(&mut chain_a, 24, 1);
    let tip_a = chain_a.tip();
    let a = TestNode::start(chain_a, None).await;

    // The late joiner starts at genesis and dials A.
    let started = Instant::now();
    let b = TestNode::start(open(db.path(), kit::genesis()), Some(a.addr.clone())).await;
    let mut tip_rx = b.svc.chain.watch_tip();
    tokio::time::timeout(WAIT, async {
        while tip_rx.borrow().info.hash != tip_a.hash {
            tip_rx.changed().await.unwrap();
        }
    })
    .await
    .expect("late joiner did not reach the peer's tip");
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "synced {} blocks in {secs:.2} s ({:.0} blocks/s incl. connect)",
        tip_a.height,
        tip_a.height as f64 / secs
    );
    assert_eq!(b.svc.chain.tip().model_root, tip_a.model_root);

    // A node of another genesis dials A: it is disconnected (it speaks another chain's
    // sync protocol, so its status never arrives) and does not stay connected.
    let other = kit::genesis_with(
        "another-chain",
        swarm_chain::aggregate::AggregationRule::Mean,
        kit::adam(),
    );
    let c = TestNode::start(open(dc.path(), other), Some(a.addr.clone())).await;
    let c_id = c.net.local_peer_id();
    tokio::time::timeout(WAIT, async {
        loop {
            if a.disconnected.lock().unwrap().contains(&c_id) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("peer of another genesis still connected");
    assert_eq!(c.svc.chain.tip().height, 0, "nothing synced across genesis");
    let peers_of_a: Vec<PeerId> = a
        .net
        .peers()
        .await
        .unwrap()
        .iter()
        .map(|p| p.peer)
        .collect();
    assert!(
        peers_of_a.contains(&b.net.local_peer_id()),
        "the honest peer stays"
    );

    c.stop().await;
    b.stop().await;
    a.stop().await;
}

/// Sync throughput with blocks of the real model's size (35 k parameters, 3 updates a
/// block, ~420 KB): prints blocks/s and MB/s. Run with `--ignored --nocapture`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "measurement, not a check"]
async fn sync_throughput_full_size_blocks() {
    const DIM: usize = 35_000;
    let blocks: u64 = std::env::var("SYNC_BLOCKS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let g = || {
        kit::genesis_dim(
            "swarm-sync-bench",
            swarm_chain::aggregate::AggregationRule::Mean,
            kit::adam(),
            DIM,
        )
    };
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut chain_a = open(da.path(), g());
    let built = Instant::now();
    kit::grow(&mut chain_a, blocks, 1);
    let build_secs = built.elapsed().as_secs_f64();
    let tip_a = chain_a.tip();
    let block_bytes = chain_a.block_bytes(&tip_a.hash).unwrap().unwrap().len();
    let a = TestNode::start(chain_a, None).await;
    let started = Instant::now();
    let b = TestNode::start(open(db.path(), g()), Some(a.addr.clone())).await;
    let mut tip_rx = b.svc.chain.watch_tip();
    tokio::time::timeout(Duration::from_secs(600), async {
        while tip_rx.borrow().info.hash != tip_a.hash {
            tip_rx.changed().await.unwrap();
        }
    })
    .await
    .unwrap();
    let secs = started.elapsed().as_secs_f64();
    let mb = (blocks as f64 * block_bytes as f64) / 1e6;
    eprintln!(
        "{blocks} blocks of {block_bytes} bytes: built+validated locally in {build_secs:.2} s \
         ({:.1} blocks/s); synced in {secs:.2} s = {:.1} blocks/s, {:.1} MB/s (download + validate + store)",
        blocks as f64 / build_secs,
        blocks as f64 / secs,
        mb / secs
    );
    b.stop().await;
    a.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restarted_node_catches_up_and_compact_blocks_fetch_missing_updates() {
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut chain_a = open(da.path(), kit::genesis());
    kit::grow(&mut chain_a, 12, 40);
    // B stored the first 5 blocks before it went down.
    {
        let mut chain_b = open(db.path(), kit::genesis());
        for h in 1..=5 {
            let blk = chain_a.block_at(h).unwrap().unwrap().into_unchecked();
            chain_b.accept_block(blk, kit::NOW).unwrap();
        }
    }
    // One more block that only A has, to be relayed compactly after the sync.
    let extra = kit::mine_on(&chain_a, chain_a.tip().hash, 99);
    let tip_before_extra = chain_a.tip();
    let a = TestNode::start(chain_a, None).await;
    let chain_b = open(db.path(), kit::genesis());
    assert_eq!(chain_b.tip().height, 5, "resumes from its store");
    let b = TestNode::start(chain_b, Some(a.addr.clone())).await;
    let mut tip_rx = b.svc.chain.watch_tip();
    tokio::time::timeout(WAIT, async {
        while tip_rx.borrow().info.hash != tip_before_extra.hash {
            tip_rx.changed().await.unwrap();
        }
    })
    .await
    .expect("restarted node did not catch up");

    // A accepts the extra block (its updates leave A's mempool, if they were there); B
    // receives it as a compact block from A and must fetch all three updates by id.
    let compact = extra.to_compact();
    a.svc
        .chain
        .submit_block(extra, swarm_node::chain_service::BlockOrigin::Mined)
        .await
        .unwrap()
        .unwrap();
    let metrics = Arc::new(swarm_node::metrics::Metrics::default());
    let ctx = swarm_node::compact::CompactCtx {
        chain: b.svc.chain.clone(),
        mempool: b.svc.mempool.clone(),
        net: b.net.clone(),
        metrics: Arc::clone(&metrics),
        fetches: swarm_node::fetch_slots::FetchSlots::default(),
    };
    use swarm_chain::Encode as _;
    let out =
        swarm_node::compact::process_gossip(&ctx, &compact.encode(), a.net.local_peer_id()).await;
    assert_eq!(
        out.validation,
        swarm_node::network::Validation::Accept,
        "{out:?}"
    );
    assert_eq!(b.svc.chain.tip().hash, compact.header.hash());
    assert_eq!(metrics.compact_fetched_updates.get(), 3);
    // Relayed again: already known, ignored, nothing fetched.
    let again =
        swarm_node::compact::process_gossip(&ctx, &compact.encode(), a.net.local_peer_id()).await;
    assert_eq!(again.validation, swarm_node::network::Validation::Ignore);
    assert_eq!(metrics.compact_fetched_updates.get(), 3);
    // A mangled copy (ids out of order) is rejected before anything is fetched.
    let mut bad = compact.clone();
    bad.ids.swap(0, 2);
    let out = swarm_node::compact::process_gossip(&ctx, &bad.encode(), a.net.local_peer_id()).await;
    assert_eq!(out.validation, swarm_node::network::Validation::Reject);
    assert_eq!(metrics.blocks_rejected.mutated.get(), 1);

    b.stop().await;
    a.stop().await;
}

#[test]
fn failed_headers_request_moves_to_another_peer() {
    let chain = fake_chain(40, 8);
    let mut mgr = manager(&chain, 0);
    let (a, b) = (PeerId::random(), PeerId::random());
    mgr.handle(Input::PeerConnected(a));
    mgr.handle(Input::PeerConnected(b));
    // `a` claims the most work, so it is asked first.
    let first = mgr.handle(Input::PeerStatus {
        peer: a,
        status: status_of(&chain, 39),
    });
    let Some(id) = first.iter().find_map(|x| match x {
        Action::Send {
            peer,
            id,
            request: Request::GetHeaders { .. },
        } if *peer == a => Some(*id),
        _ => None,
    }) else {
        panic!("no headers request to a: {first:?}");
    };
    let none = mgr.handle(Input::PeerStatus {
        peer: b,
        status: status_of(&chain, 38),
    });
    assert!(none.is_empty(), "one headers request at a time: {none:?}");
    let retry = mgr.handle(Input::Failed { peer: a, id });
    assert!(
        retry.iter().any(|x| matches!(x, Action::Send { peer, request: Request::GetHeaders { .. }, .. } if *peer == b)),
        "the headers request moves to b: {retry:?}"
    );
}
