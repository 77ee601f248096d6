//! What `swarm-node` writes to a log file: a lone networked node (no peers, so every
//! publish fails) runs a few rounds with its stdout in a file. In text it writes no ANSI
//! escape (colour is for terminals), its per-round publish failure stays below INFO, and
//! the progress line is there; with `--log-format json` every line is one JSON object with
//! a level and fields. A wrong format is refused with a clear error.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::procs::SWARM_NODE;
use swarm_api::launch::{LocalNode, free_port};

/// Runs a lone node until its log holds `rounds` progress lines (or 120 s pass), then
/// stops it and returns the log.
fn lone_node_log(extra: &[&str], rounds: usize) -> String {
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1f00_ffff));
    let data = dir.path().join("node");
    let args = LocalNode {
        genesis: &genesis,
        data_dir: &data,
        p2p_port: free_port().unwrap(),
        rpc_port: free_port().unwrap(),
        peers: &[],
        seed: 1,
        solo: false,
    }
    .args();
    let log_path = dir.path().join("node.log");
    let log = std::fs::File::create(&log_path).unwrap();
    let mut child = Command::new(SWARM_NODE)
        .args(&args)
        .args(extra)
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    let start = Instant::now();
    let text = loop {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        let done = text.lines().filter(|l| l.contains("round")).count() >= rounds;
        if done || start.elapsed() > Duration::from_secs(120) {
            break text;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    text
}

#[test]
fn a_log_file_has_no_colour_and_no_per_round_publish_noise() {
    let text = lone_node_log(&[], 4);
    let rounds = text.lines().filter(|l| l.contains(" round ")).count();
    assert!(rounds >= 4, "only {rounds} progress lines:\n{text}");
    assert!(
        !text.contains('\u{1b}'),
        "escape codes in a log file:\n{text}"
    );
    assert!(
        !text.contains("update not published"),
        "per-round publish failure at INFO:\n{text}"
    );
}

#[test]
fn json_logs_are_one_object_a_line() {
    let text = lone_node_log(&["--log-format", "json"], 4);
    let mut levels = 0;
    for line in text.lines() {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"));
        assert!(v["level"].is_string(), "{line}");
        assert!(v["fields"].is_object(), "{line}");
        levels += 1;
    }
    assert!(levels >= 4, "{text}");
    assert!(text.contains(r#""message":"round""#), "{text}");
}

#[test]
fn an_unknown_log_format_is_refused() {
    let out = Command::new(SWARM_NODE)
        .args(["--genesis", "genesis.json", "--log-format", "xml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("invalid value 'xml'") && err.contains("--log-format"),
        "{err}"
    );
}
