//! Differential privacy on a real `swarm-node` process (`--solo`, the tiny test model):
//! every update it publishes carries Gaussian noise of the set scale (its norm on the
//! chain is `sigma * clip * sqrt(n)`, not the trained update's), `/status` states epsilon
//! as the accountant composes the releases, the node stops publishing before epsilon
//! would pass `--dp-epsilon-budget` (a lone node's chain then stops growing: nothing
//! left to mine), and after a restart it still knows what it spent. Settings that could
//! never publish, or are out of range, are refused at start with a clear error.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use support::procs::{SWARM_NODE, free_port};
use swarm_api::launch::LocalNode;
use swarm_api::view::StatusView;
use swarm_api::{BlockId, RpcClient};
use swarm_worker::privacy::RdpAccountant;

const CLIP: f64 = 0.05;
const SIGMA: f64 = 5.0;
/// sigma 5: epsilon 2.81 after 10 releases (dp_accounting): a handful of updates.
const BUDGET: f64 = 2.0;

struct Node {
    child: Child,
    client: RpcClient,
}

impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(genesis: &Path, data: &Path, log: &Path) -> Node {
    let rpc_port = free_port();
    let args = LocalNode {
        genesis,
        data_dir: data,
        p2p_port: free_port(),
        rpc_port,
        peers: &[],
        seed: 1,
        solo: true,
    }
    .args();
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .unwrap();
    let child = Command::new(SWARM_NODE)
        .args(&args)
        .args([
            "--dp-clip",
            &CLIP.to_string(),
            "--dp-noise",
            &SIGMA.to_string(),
        ])
        .args(["--dp-epsilon-budget", &BUDGET.to_string()])
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    Node {
        child,
        client: RpcClient::with_timeout(
            &format!("http://127.0.0.1:{rpc_port}"),
            Duration::from_secs(5),
        ),
    }
}

fn wait_status(n: &Node, what: &str, ok: impl Fn(&StatusView) -> bool) -> StatusView {
    let started = Instant::now();
    loop {
        if let Ok(s) = n.client.status()
            && ok(&s)
        {
            return s;
        }
        assert!(started.elapsed() < Duration::from_secs(120), "{what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn updates_are_noised_accounted_and_stop_at_the_budget_across_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let (data, log) = (dir.path().join("node"), dir.path().join("node.log"));
    let node = start(&genesis, &data, &log);
    let spent = wait_status(&node, "the budget is spent within 120 s", |s| {
        s.live.privacy.as_ref().is_some_and(|p| p.budget_spent)
    });
    let dp = spent.live.privacy.unwrap();
    eprintln!("{dp:?}");
    assert_eq!(
        (dp.clip, dp.noise_multiplier, dp.delta),
        (CLIP, SIGMA, 1e-5)
    );
    assert!(dp.releases >= 2, "{dp:?}");
    // What the accountant says for that many releases, and within the budget, one more
    // over it.
    let mut a = RdpAccountant::default();
    a.compose_gaussian(SIGMA, dp.releases);
    assert!((a.epsilon(1e-5).0 - dp.epsilon).abs() < 1e-9, "{dp:?}");
    assert!(dp.epsilon <= BUDGET && a.epsilon_after(SIGMA, 1, 1e-5) > BUDGET);

    // Nothing more leaves: the lone node's chain holds exactly the released updates and
    // stops growing.
    std::thread::sleep(Duration::from_secs(3));
    let s = node.client.status().unwrap();
    let height = s.chain.height;
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(node.client.status().unwrap().chain.height, height);
    let mut on_chain = 0;
    for h in 1..=height {
        let b = node.client.block(BlockId::Height(h)).unwrap();
        for m in &b.msgs {
            on_chain += 1;
            let noise = SIGMA * CLIP * (m.params as f64).sqrt();
            // Noise dominates: the norm is the noise's, within 15 % for this n.
            assert!(
                (m.update_norm - noise).abs() < 0.15 * noise,
                "block {h}: update norm {} against the noise's {noise:.3}",
                m.update_norm
            );
        }
    }
    assert!(
        on_chain <= dp.releases && on_chain >= 1,
        "{on_chain} updates on chain, {} released",
        dp.releases
    );
    drop(node);

    // A restart reads the ledger: still spent, still silent.
    let again = start(&genesis, &data, &log);
    let s = wait_status(&again, "the restarted node answers", |s| {
        s.live.privacy.is_some()
    });
    let p = s.live.privacy.unwrap();
    assert_eq!(p.releases, dp.releases);
    assert!(p.budget_spent);
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(again.client.status().unwrap().chain.height, height);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("privacy budget reached"), "{text}");
}

#[test]
fn settings_that_could_never_publish_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x207f_ffff));
    let g = genesis.display().to_string();
    let data = dir.path().join("node").display().to_string();
    let run = |extra: &[&str]| {
        Command::new(SWARM_NODE)
            .args(["--genesis", &g, "--data-dir", &data, "--solo"])
            .args(extra)
            .output()
            .unwrap()
    };
    // Noise of norm ~ 100 * 10 * sqrt(n): far past max_update_norm.
    let out = run(&["--dp-clip", "10", "--dp-noise", "100"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("max_update_norm"), "{err}");
    let out = run(&["--dp-clip=-1", "--dp-noise", "1"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("dp clip must be > 0"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(&["--dp-clip", "1"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--dp-noise"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
