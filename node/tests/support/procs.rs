//! The tests' one harness for child processes of the workspace's binaries (and the
//! scripts that start them): [`run`] runs one to its end and returns its exit code and
//! output ([`cli`] for `swarm-cli`); [`Proc`] is a long-running `swarm-node`, for faults
//! an in-process node cannot play (kill -9). A node listens on ports the test picks on
//! 127.0.0.1, logs to a file in its data dir's parent, is read through swarm-api's RPC
//! client, and is killed when dropped, so a failing test leaves no process behind.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use swarm_api::launch::LocalNode;
use swarm_api::view::StatusView;
use swarm_api::{BlockId, RpcClient};
use swarm_chain::BlockHash;

/// The `swarm-node` binary cargo built for these tests.
pub const SWARM_NODE: &str = env!("CARGO_BIN_EXE_swarm-node");
/// The `swarm-cli` binary cargo built for these tests.
pub const SWARM_CLI: &str = env!("CARGO_BIN_EXE_swarm-cli");

/// A finished child process.
#[derive(Debug)]
pub struct Run {
    /// Its exit code (-1: killed by a signal).
    pub code: i32,
    /// What it printed.
    pub stdout: String,
    /// What it logged.
    pub stderr: String,
}

impl Run {
    /// Whether it exited 0.
    pub fn success(&self) -> bool {
        self.code == 0
    }
}

/// Runs `program` with `args` to its end, in `dir` (the test's working directory when
/// `None`), with `env` added to the environment.
pub fn run<S: AsRef<std::ffi::OsStr>>(
    program: impl AsRef<std::ffi::OsStr>,
    args: &[S],
    dir: Option<&Path>,
    env: &[(&str, &std::ffi::OsStr)],
) -> Run {
    let mut cmd = Command::new(program);
    cmd.args(args).stdin(Stdio::null());
    if let Some(d) = dir {
        cmd.current_dir(d);
    }
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8(out.stdout).unwrap(),
        stderr: String::from_utf8(out.stderr).unwrap(),
    }
}

/// Runs `swarm-cli` with `args`.
pub fn cli<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Run {
    run(SWARM_CLI, args, None, &[])
}

/// A free TCP port on 127.0.0.1 (bound, then released for the child to take).
pub fn free_port() -> u16 {
    swarm_api::launch::free_port().unwrap()
}

/// One `swarm-node` process and how to start it again on the same data dir.
pub struct Proc {
    pub name: String,
    pub rpc: SocketAddr,
    pub p2p_port: u16,
    pub data_dir: PathBuf,
    args: Vec<String>,
    log: PathBuf,
    child: Option<Child>,
}

impl Proc {
    /// Starts `swarm-node` on `genesis` with its own ports, dialling every port in `peers`.
    pub fn spawn(
        name: &str,
        genesis: &Path,
        root: &Path,
        p2p_port: u16,
        peers: &[u16],
        seed: u64,
    ) -> Self {
        let rpc_port = free_port();
        let data_dir = root.join(name);
        let args = LocalNode {
            genesis,
            data_dir: &data_dir,
            p2p_port,
            rpc_port,
            peers,
            seed,
            solo: false,
        }
        .args();
        let mut proc = Self {
            name: name.to_owned(),
            rpc: SocketAddr::from(([127, 0, 0, 1], rpc_port)),
            p2p_port,
            data_dir,
            args,
            log: root.join(format!("{name}.log")),
            child: None,
        };
        proc.start();
        proc
    }

    /// (Re)starts the process with its original arguments (the log is appended to).
    pub fn start(&mut self) {
        assert!(self.child.is_none(), "{} is already running", self.name);
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let child = Command::new(SWARM_NODE)
            .args(&self.args)
            .env(
                "RUST_LOG",
                std::env::var("NODE_LOG").unwrap_or_else(|_| "info".to_owned()),
            )
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        self.child = Some(child);
    }

    /// SIGKILL: no shutdown path runs, the store sees whatever was on disk.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().unwrap();
            c.wait().unwrap();
        }
    }

    /// The last lines of the node's log (for failure messages).
    pub fn log_tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }

    /// swarm-api's client of the node's RPC.
    pub fn client(&self) -> RpcClient {
        super::client(self.rpc)
    }

    /// `/status`, or `None` while the RPC is not up (or the process is down).
    pub async fn status(&self) -> Option<StatusView> {
        super::rpc(&self.client(), |c| c.status()).await.ok()
    }

    /// Height of the tip by `/status`.
    pub async fn height(&self) -> Option<u64> {
        Some(self.status().await?.chain.height)
    }

    /// A counter or gauge from `/metrics` (`swarm_<name>`).
    pub async fn metric(&self, name: &str) -> Option<f64> {
        let name = name.to_owned();
        super::rpc(&self.client(), move |c| c.metric(&name))
            .await
            .ok()
            .flatten()
    }

    /// Header timestamps (ms) of best-chain heights `from..=to`.
    pub async fn timestamps(&self, from: u64, to: u64) -> Option<Vec<u64>> {
        let count = to.checked_sub(from)? + 1;
        let headers = super::rpc(&self.client(), move |c| c.headers(from, count))
            .await
            .ok()?;
        Some(headers.iter().map(|h| h.timestamp_ms).collect())
    }

    /// Whether the node's store holds block `hash` (any branch).
    pub async fn has_block(&self, hash: BlockHash) -> bool {
        super::rpc(&self.client(), move |c| c.block(BlockId::Hash(hash)))
            .await
            .is_ok()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}
