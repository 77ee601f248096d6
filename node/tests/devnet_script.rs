//! `scripts/devnet.sh` end to end, with the binaries cargo built for this test (no nested
//! build): `up 3` in a temporary devnet dir on free ports (with a genesis written at `up`),
//! wait until all three nodes report
//! the same tip at height >= 5, `swarm-cli status --json` against a node's RPC, `down`, and
//! `swarm-cli verify` on a stopped node's data dir. A guard runs `down` however the test
//! ends, so no node outlives it; a user's own devnet (other dir, other ports) is never
//! touched.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;
use support::procs::{self, Run};

mod support;

/// How long the nodes may take to agree on a tip at height >= 5.
const AGREE_WITHIN: Duration = Duration::from_secs(180);
const MIN_HEIGHT: u64 = 5;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

/// A p2p base port such that base..base+3 and base+100..base+103 are free now: in
/// 20000..32100, below Linux's ephemeral range and away from the devnet's default 47100.
fn free_port_base() -> u16 {
    let seed = std::process::id();
    (0..500u32)
        .map(|k| 20_000 + ((seed.wrapping_mul(37).wrapping_add(k * 211)) % 12_000) as u16)
        .find(|&base| {
            (0..3)
                .flat_map(|i| [base + i, base + 100 + i])
                .all(|p| TcpListener::bind(("127.0.0.1", p)).is_ok())
        })
        .expect("free ports")
}

/// A devnet in a temporary dir; dropping it runs `down`.
struct Devnet {
    tmp: tempfile::TempDir,
    port_base: u16,
}

impl Devnet {
    fn new() -> Self {
        Self {
            tmp: tempfile::tempdir().unwrap(),
            port_base: free_port_base(),
        }
    }

    fn dir(&self) -> PathBuf {
        self.tmp.path().join("devnet")
    }

    fn script(&self, args: &[&str]) -> Run {
        let bin_dir = Path::new(procs::SWARM_NODE).parent().unwrap();
        let script = repo().join("scripts/devnet.sh");
        let mut argv = vec![script.as_os_str()];
        argv.extend(args.iter().map(std::ffi::OsStr::new));
        let dir = self.dir();
        let port_base = self.port_base.to_string();
        procs::run(
            "bash",
            &argv,
            None,
            &[
                ("DEVNET_DIR", dir.as_os_str()),
                ("DEVNET_PORT_BASE", port_base.as_ref()),
                ("SWARM_BIN_DIR", bin_dir.as_os_str()),
                ("RUST_LOG", "info".as_ref()),
            ],
        )
    }

    fn rpc_url(&self, i: usize) -> String {
        let out = self.script(&["rpc", &i.to_string()]);
        assert!(out.success());
        out.stdout.trim().to_owned()
    }

    fn log_tail(&self) -> String {
        (0..3)
            .map(|i| {
                let log = std::fs::read_to_string(self.dir().join(format!("node-{i}.log")))
                    .unwrap_or_default();
                let lines: Vec<&str> = log.lines().collect();
                format!(
                    "node {i}:\n{}",
                    lines[lines.len().saturating_sub(8)..].join("\n")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Drop for Devnet {
    fn drop(&mut self) {
        let _ = self.script(&["down"]);
    }
}

fn status(url: &str) -> Option<Value> {
    let out = procs::cli(&["--rpc", url, "status", "--json"]);
    out.success()
        .then(|| serde_json::from_str(&out.stdout).ok())
        .flatten()
}

/// Polls the nodes until they all report one tip at height >= MIN_HEIGHT.
fn wait_for_agreement(net: &Devnet, urls: &[String]) -> Value {
    let start = Instant::now();
    let mut last = Vec::new();
    while start.elapsed() < AGREE_WITHIN {
        let all: Vec<Option<Value>> = urls.iter().map(|u| status(u)).collect();
        if let Some(first) = all.first().cloned().flatten() {
            let same = all
                .iter()
                .all(|s| s.as_ref().is_some_and(|s| s["tip"] == first["tip"]));
            if same && first["height"].as_u64().unwrap_or(0) >= MIN_HEIGHT {
                return first;
            }
        }
        last = all;
        std::thread::sleep(Duration::from_millis(200));
    }
    panic!(
        "no agreement at height >= {MIN_HEIGHT} within {AGREE_WITHIN:?}; last status {last:?}\n{}",
        net.log_tail()
    );
}

#[test]
fn devnet_script_runs_three_nodes_that_agree_and_verify() {
    let net = Devnet::new();
    let refused = net.script(&["up", "9"]);
    assert!(!refused.success());
    assert!(refused.stderr.contains("N must be 3 to 8"));

    let up = net.script(&["up", "3"]);
    let text = &up.stdout;
    assert!(up.success(), "up failed: {text}{}", up.stderr);
    assert_eq!(
        text.lines().filter(|l| l.starts_with("node ")).count(),
        3,
        "{text}"
    );
    // A fresh genesis (written now, so the difficulty rule is on schedule): not the
    // committed one, whose timestamp is fixed.
    assert!(
        text.contains("wrote ") && text.contains("chain id"),
        "{text}"
    );
    let committed = swarm_worker::genesis::NodeGenesis::load(&repo().join("genesis.json")).unwrap();
    let fresh = swarm_worker::genesis::NodeGenesis::load(&net.dir().join("genesis.json")).unwrap();
    assert_ne!(fresh.genesis.chain_id(), committed.genesis.chain_id());
    let age =
        swarm_node::chain_service::now_ms().saturating_sub(fresh.genesis.header().timestamp_ms);
    assert!(age < 60_000, "the devnet genesis is {age} ms old");
    let again = net.script(&["up", "3"]);
    assert!(!again.success());
    assert!(again.stderr.contains("already running"));

    let urls: Vec<String> = (0..3).map(|i| net.rpc_url(i)).collect();
    assert_eq!(urls[1], format!("http://127.0.0.1:{}", net.port_base + 101));
    let agreed = wait_for_agreement(&net, &urls);

    // swarm-cli status --json against node 1: the devnet's chain, peers connected.
    let s = status(&urls[1]).expect("node 1 answers");
    assert_eq!(s["chain_name"], "swarm-rl-devnet");
    assert_eq!(s["chain_id"], agreed["chain_id"]);
    assert_eq!(s["genesis"], agreed["genesis"]);
    assert!(s["height"].as_u64().unwrap() >= MIN_HEIGHT);
    assert!(s["live"]["peers"].as_u64().unwrap() >= 1, "{s}");

    let st = net.script(&["status"]);
    assert!(st.success());
    let table = &st.stdout;
    assert_eq!(table.lines().count(), 4, "header + 3 nodes:\n{table}");

    // The blocks follow their schedule: the chain came faster than one a second, so the
    // difficulty rule has made the tip's target harder than the genesis one (on the
    // committed genesis, written days earlier, every target stays at the floor).
    let target_of = |hex: &str| {
        let bits = u32::from_str_radix(hex.trim_start_matches("0x"), 16).unwrap();
        swarm_consensus::Target::from_compact(swarm_consensus::CompactTarget(bits)).unwrap()
    };
    let initial =
        swarm_consensus::Target::from_compact(fresh.genesis.config().difficulty.initial_target)
            .unwrap();
    let start = Instant::now();
    let tip_target = loop {
        let s = status(&urls[0]).expect("node 0 answers");
        let height = s["height"].as_u64().unwrap();
        let out = procs::cli(&["--rpc", &urls[0], "head", "--json"]);
        let head: Value = serde_json::from_str(&out.stdout).unwrap();
        let t = target_of(head["target"].as_str().unwrap());
        if (height >= 20 && t < initial) || start.elapsed() > AGREE_WITHIN {
            break (height, t);
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    assert!(
        tip_target.1 < initial,
        "at height {} the tip's target is still the genesis one",
        tip_target.0
    );

    // The block intervals node 0's chain shows, against the genesis target.
    let iv = net.script(&["intervals", "0"]);
    assert!(iv.success(), "intervals: {}{}", iv.stdout, iv.stderr);
    assert!(
        iv.stdout.contains("mean interval") && iv.stdout.contains("target 1000 ms"),
        "{}",
        iv.stdout
    );

    // One line of the resource figures: height, then disk and RSS of each of the 3 nodes.
    let res = net.script(&["resources", "0", "1"]);
    assert!(res.success(), "resources: {}{}", res.stdout, res.stderr);
    let line = res.stdout.lines().nth(1).unwrap_or_default();
    let fields: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(fields.len(), 2 + 3, "{}", res.stdout);
    for (i, f) in fields[2..].iter().enumerate() {
        let (node, figures) = f.split_once(':').unwrap();
        let (disk, rss) = figures.split_once('/').unwrap();
        assert_eq!(node, i.to_string());
        assert!(
            disk.parse::<u64>().unwrap() > 0 && rss.parse::<u64>().unwrap() > 0,
            "{f}"
        );
    }

    let down = net.script(&["down"]);
    assert!(down.success());
    assert_eq!(down.stdout.matches("stopped pid").count(), 3);

    // The stopped node's store re-validates from the devnet's own genesis.
    let node0 = net.dir().join("node-0");
    let genesis = net.dir().join("genesis.json");
    let out = procs::cli(&[
        "--data-dir",
        node0.to_str().unwrap(),
        "--genesis",
        genesis.to_str().unwrap(),
        "verify",
        "--json",
    ]);
    assert!(out.success(), "verify: {}{}", out.stdout, out.stderr);
    let v: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert!(
        v["blocks"].as_u64().unwrap() >= agreed["height"].as_u64().unwrap(),
        "{v}"
    );
}
