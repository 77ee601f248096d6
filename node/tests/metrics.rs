//! `/metrics` of a running node, read with an OpenMetrics parser: the exposition parses,
//! every family the node exports is there with its type, and the values agree with what
//! the node did (a round trained, blocks, a peer, bytes on the wire) and with `/status`.

#![allow(clippy::unwrap_used)]

mod support;

use std::collections::HashMap;
use std::time::Duration;

use openmetrics_parser::{MetricsExposition, OpenMetricsType, OpenMetricsValue};
use swarm_api::RpcClient;
use swarm_api::view::StatusView;
use swarm_node::node::Node;

type Exposition = MetricsExposition<OpenMetricsType, OpenMetricsValue>;

async fn status(rpc: &RpcClient) -> StatusView {
    support::rpc(rpc, |c| c.status()).await.unwrap()
}

/// Every sample of `family` as (labels, value).
fn samples(e: &Exposition, family: &str) -> Vec<(HashMap<String, String>, f64)> {
    let f = e
        .families
        .get(family)
        .unwrap_or_else(|| panic!("no family {family}"));
    f.iter_samples()
        .map(|s| {
            let labels = s
                .get_labelset()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            let v = match &s.value {
                OpenMetricsValue::Counter(c) => c.value.as_f64(),
                OpenMetricsValue::Gauge(g) => g.as_f64(),
                other => panic!("{family}: unexpected sample {other:?}"),
            };
            (labels, v)
        })
        .collect()
}

/// The one unlabelled sample of `family`.
fn single(e: &Exposition, family: &str) -> f64 {
    match samples(e, family).as_slice() {
        [(labels, v)] if labels.is_empty() => *v,
        other => panic!("{family}: expected one unlabelled sample, got {other:?}"),
    }
}

/// `family`'s samples summed by the value of `label`.
fn by_label(e: &Exposition, family: &str, label: &str) -> HashMap<String, f64> {
    let mut sums = HashMap::new();
    for (labels, v) in samples(e, family) {
        *sums.entry(labels[label].clone()).or_insert(0.0) += v;
    }
    sums
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_nodes_metrics_parse_and_agree_with_what_it_did() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let mut opts = support::options(&genesis, &dir.path().join("a"), Vec::new(), 1);
    opts.rpc = Some("127.0.0.1:0".parse().unwrap());
    let a = Node::start(opts).await.unwrap();
    let addr = support::listen_addr(&a).await;
    let peer_opts = support::options(&genesis, &dir.path().join("b"), vec![addr], 2);
    let b = Node::start(peer_opts).await.unwrap();
    let rpc = support::client(a.rpc_addr().unwrap());
    support::eventually(
        Duration::from_secs(90),
        "a round, 2 blocks and a peer",
        || {
            let a = &a;
            async move {
                let peers = a.net().unwrap().peers().await.map_or(0, |p| p.len());
                a.metrics().rounds.get() >= 1 && a.chain().tip().height >= 2 && peers == 1
            }
        },
    )
    .await;

    // Blocks keep coming: take a scrape between two /status answers at the same height.
    let mut scrape = None;
    for _ in 0..50 {
        let before = status(&rpc).await;
        let (content_type, text) = support::rpc(&rpc, |c| c.metrics_scrape()).await.unwrap();
        let after = status(&rpc).await;
        if before.chain.height == after.chain.height {
            scrape = Some((after, content_type, text));
            break;
        }
    }
    let (status, content_type, text) = scrape.expect("a scrape between two blocks");
    assert_eq!(content_type, swarm_node::metrics::CONTENT_TYPE);
    let e = openmetrics_parser::openmetrics::parse_openmetrics(&text)
        .unwrap_or_else(|err| panic!("/metrics does not parse: {err:?}\n{text}"));

    use OpenMetricsType::{Counter, Gauge};
    for (family, kind) in [
        ("swarm_height", Gauge),
        ("swarm_peers", Gauge),
        ("swarm_mempool_updates", Gauge),
        ("swarm_mempool_bytes", Gauge),
        ("swarm_blocks_accepted", Counter),
        ("swarm_blocks_rejected", Counter),
        ("swarm_blocks_orphaned", Counter),
        ("swarm_blocks_mined", Counter),
        ("swarm_compact_full_hits", Counter),
        ("swarm_compact_fetched_updates", Counter),
        ("swarm_compact_fetches_refused", Counter),
        ("swarm_updates_accepted", Counter),
        ("swarm_updates_rejected", Counter),
        ("swarm_updates_ignored", Counter),
        ("swarm_reorgs", Counter),
        ("swarm_sync_headers", Counter),
        ("swarm_sync_blocks", Counter),
        ("swarm_sync_request_failures", Counter),
        ("swarm_peers_wrong_genesis", Counter),
        ("swarm_rounds", Counter),
        ("swarm_own_updates_included", Counter),
        ("swarm_rounds_foreseen", Counter),
        ("swarm_hash_rate", Gauge),
        ("swarm_round_seconds", Gauge),
        ("swarm_phase_seconds", Counter),
        ("swarm_mean_return", Gauge),
        ("swarm_success_rate", Gauge),
        ("swarm_dp_epsilon", Gauge),
        ("libp2p_bandwidth_bytes", Counter),
    ] {
        let f = e.families.get(family);
        assert_eq!(f.map(|f| &f.family_type), Some(&kind), "{family}\n{text}");
        for (labels, v) in samples(&e, family) {
            assert!(
                v.is_finite() && (kind == Gauge || v >= 0.0),
                "{family}{labels:?} {v}"
            );
        }
    }

    // The gauges read live agree with /status, taken at the same height.
    let height = single(&e, "swarm_height");
    assert_eq!(Some(height), Some(status.chain.height as f64), "{status:?}");
    assert_eq!(single(&e, "swarm_peers"), 1.0);
    assert_eq!(
        Some(single(&e, "swarm_peers")),
        Some(status.live.peers as f64)
    );
    // Every best-chain block was mined here or accepted from the peer.
    let blocks = single(&e, "swarm_blocks_mined") + single(&e, "swarm_blocks_accepted");
    assert!(blocks >= height, "{blocks} blocks counted, height {height}");
    assert!(single(&e, "swarm_rounds") >= 1.0);
    let success = single(&e, "swarm_success_rate");
    assert!((0.0..=1.0).contains(&success), "{success}");

    // Per phase: a round trained, so training took time; the last round's gauges too.
    let phases = ["train", "wait", "publish", "mine", "validate"];
    let total = by_label(&e, "swarm_phase_seconds", "phase");
    let last = by_label(&e, "swarm_round_seconds", "phase");
    for p in phases {
        assert!(total.contains_key(p) && last.contains_key(p), "phase {p}");
    }
    assert_eq!(total.len(), phases.len());
    assert!(total["train"] > 0.0, "{total:?}");
    assert!(last["train"] > 0.0, "{last:?}");
    let reasons = by_label(&e, "swarm_blocks_rejected", "reason");
    let mut names: Vec<&str> = reasons.keys().map(String::as_str).collect();
    names.sort_unstable();
    assert_eq!(names, ["internal", "invalid", "mutated", "transient"]);

    // libp2p's bytes on the wire, both ways, in the same exposition.
    let wire = by_label(&e, "libp2p_bandwidth_bytes", "direction");
    assert!(wire.get("Outbound").is_some_and(|n| *n > 0.0), "{wire:?}");
    assert!(wire.get("Inbound").is_some_and(|n| *n > 0.0), "{wire:?}");
    let (sent, received) = a.metrics().wire_bytes();
    assert!(sent > 0 && received > 0);

    b.shutdown().await;
    a.shutdown().await;
}
