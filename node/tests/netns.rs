//! Nodes on separate hosts: three `swarm-node` processes, each in its own network
//! namespace with its own address on a virtual bridge (scripts/netns.sh), first over
//! plain links, then with 300 ms one way and 1 % of the p2p packets lost on every link.
//! Asserted for both: the three converge on one chain (their best chains share every
//! block up to a few below the lowest tip) and it learns (the chain's mean return over
//! its last third of blocks beats its first third). Block propagation (p50/p90) and the
//! stale-update share are printed (scripts/netns.sh report), the figures of
//! results/netns.md.
//!
//! Needs root, `ip netns` and nft (Debian's nftables; scripts/test.sh installs it when
//! it can). Without them the test says why and passes, unless `SWARM_REQUIRE_NETNS` is
//! set, as scripts/test.sh sets it when they are there.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use swarm_api::{BlockId, RpcClient};

const NODES: usize = 3;
const SUBNET: &str = "10.78.0";
/// Blocks a node's best chain may differ in below its tip and still count as the same
/// chain (a fork at the tip resolves within a few blocks).
const TIP_FORK: u64 = 6;

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/netns.sh")
}

/// Where the binaries are: beside `swarm-node`, with the relay among its examples.
fn bin_dir() -> PathBuf {
    Path::new(support::procs::SWARM_NODE)
        .parent()
        .unwrap()
        .to_owned()
}

fn why_not() -> Option<String> {
    let root = Command::new("id").arg("-u").output().ok()?;
    if String::from_utf8_lossy(&root.stdout).trim() != "0" {
        return Some("not root".to_owned());
    }
    if Command::new("nft").arg("--version").output().is_err() {
        return Some("nft not found (Debian package nftables)".to_owned());
    }
    let probe = format!("swt-probe-{}", std::process::id());
    let made = Command::new("ip").args(["netns", "add", &probe]).status();
    let _ = Command::new("ip").args(["netns", "del", &probe]).status();
    if !made.is_ok_and(|s| s.success()) {
        return Some("cannot create a network namespace".to_owned());
    }
    let relay = bin_dir().join("examples/delay_relay");
    if !relay.exists() {
        return Some(format!("{} not built", relay.display()));
    }
    None
}

fn netns(dir: &Path, genesis: &Path, args: &[&str]) -> String {
    let out = Command::new("bash")
        .arg(script())
        .args(args)
        .env("NETNS_NAME", "swt")
        .env("NETNS_SUBNET", SUBNET)
        .env("NETNS_DIR", dir)
        .env("NETNS_GENESIS", genesis)
        .env("SWARM_BIN_DIR", bin_dir())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "netns.sh {args:?}: {text}");
    text
}

fn client(i: usize) -> RpcClient {
    RpcClient::with_timeout(
        &format!("http://{SUBNET}.{}:47200", i + 1),
        Duration::from_secs(10),
    )
}

/// Runs the swarm for `secs` on links of `delay_ms` and `loss_pct`, then checks that it
/// is one chain that learns; returns the report.
fn phase(dir: &Path, genesis: &Path, delay_ms: u32, loss_pct: u32, secs: u64) -> String {
    // A genesis dated now: the difficulty rule starts on schedule in every phase.
    let mut spec = support::test_spec(0x1e10_0000);
    // The devnet's block interval and difficulty rule: blocks come about a second apart
    // within a few half-lives, slow enough for 300 ms links to carry them.
    spec.target_block_ms = 1_000;
    spec.half_life_ms = 10_000;
    let written = support::write_genesis(genesis.parent().unwrap(), &spec);
    assert_eq!(written, genesis);
    let _ = netns(dir, genesis, &["down"]);
    netns(
        dir,
        genesis,
        &[
            "up",
            &NODES.to_string(),
            &delay_ms.to_string(),
            &loss_pct.to_string(),
        ],
    );
    let started = Instant::now();
    std::thread::sleep(Duration::from_secs(secs / 2));
    let report = netns(dir, genesis, &["report", &(secs / 2).to_string()]);
    while started.elapsed() < Duration::from_secs(secs) {
        std::thread::sleep(Duration::from_millis(500));
    }
    let clients: Vec<RpcClient> = (0..NODES).map(client).collect();
    let heights: Vec<u64> = clients
        .iter()
        .map(|c| c.status().expect("every node answers").chain.height)
        .collect();
    let low = *heights.iter().min().unwrap();
    assert!(low >= 30, "{delay_ms} ms: heights {heights:?}\n{report}");
    // One chain: the same block at `low - TIP_FORK` everywhere.
    let at = low - TIP_FORK;
    let hashes: Vec<_> = clients
        .iter()
        .map(|c| c.block(BlockId::Height(at)).unwrap().header.hash)
        .collect();
    assert!(
        hashes.iter().all(|h| *h == hashes[0]),
        "{delay_ms} ms: nodes disagree at height {at} (tips {heights:?}): {hashes:?}\n{report}"
    );
    // It learns: episode-weighted mean return of the last third of blocks over the first.
    let sums = clients[0].summaries(1, at).unwrap();
    let mean = |s: &[swarm_api::view::BlockSummary]| {
        let (mut r, mut n) = (0.0, 0u64);
        for b in s {
            if let Some(m) = b.mean_return {
                r += m * b.episodes as f64;
                n += b.episodes;
            }
        }
        r / n.max(1) as f64
    };
    let third = sums.len() / 3;
    let (first, last) = (mean(&sums[..third]), mean(&sums[sums.len() - third..]));
    eprintln!(
        "{delay_ms} ms, {loss_pct} % loss: heights {heights:?}, mean return first third {first:.2}, last third {last:.2}\n{report}"
    );
    assert!(
        last > first + 1.0,
        "{delay_ms} ms: no learning (first third {first:.2}, last {last:.2})\n{report}"
    );
    netns(dir, genesis, &["down"]);
    report
}

/// Takes the namespaces down however the test ends.
struct Down(PathBuf, PathBuf);

impl Drop for Down {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(script())
            .arg("down")
            .env("NETNS_NAME", "swt")
            .env("NETNS_DIR", &self.0)
            .env("NETNS_GENESIS", &self.1)
            .output();
    }
}

#[test]
fn three_hosts_converge_and_learn_over_slow_lossy_links() {
    let test = "three_hosts_converge_and_learn_over_slow_lossy_links";
    if support::skip(test, "SWARM_REQUIRE_NETNS", why_not()) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("state");
    let _cleanup = Down(state.clone(), dir.path().join("genesis.json"));
    let genesis = dir.path().join("genesis.json");
    let plain = phase(&state, &genesis, 0, 0, 70);
    let slow = phase(&state, &genesis, 300, 1, 70);
    eprintln!("plain links:\n{plain}\n300 ms, 1 % loss:\n{slow}");
}
