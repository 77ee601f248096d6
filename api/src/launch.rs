//! Starting a `swarm-node` process from outside it (the simulation's `--nodes` mode, the
//! node's process tests): the command line of a node on 127.0.0.1, as `swarm-node`'s
//! `cli.rs` spells its flags, and free ports to give it.

use std::net::TcpListener;
use std::path::Path;

/// A `swarm-node` on 127.0.0.1: its files, ports, peers and seed.
#[derive(Debug, Clone, Copy)]
pub struct LocalNode<'a> {
    /// genesis.json.
    pub genesis: &'a Path,
    /// Its data dir.
    pub data_dir: &'a Path,
    /// The p2p port it listens on.
    pub p2p_port: u16,
    /// The RPC port it listens on.
    pub rpc_port: u16,
    /// The p2p ports it dials (its own is skipped).
    pub peers: &'a [u16],
    /// `--seed`.
    pub seed: u64,
    /// `--solo`: no network at all.
    pub solo: bool,
}

impl LocalNode<'_> {
    /// The command line: `--genesis`, `--data-dir`, `--listen`, `--rpc`, `--no-mdns`,
    /// `--seed`, `--solo` if asked, a `--peer` for every other port.
    #[must_use]
    pub fn args(&self) -> Vec<String> {
        let mut args = vec![
            "--genesis".to_owned(),
            self.genesis.display().to_string(),
            "--data-dir".to_owned(),
            self.data_dir.display().to_string(),
            "--listen".to_owned(),
            format!("/ip4/127.0.0.1/tcp/{}", self.p2p_port),
            "--rpc".to_owned(),
            format!("127.0.0.1:{}", self.rpc_port),
            "--no-mdns".to_owned(),
            "--seed".to_owned(),
            self.seed.to_string(),
        ];
        if self.solo {
            args.push("--solo".to_owned());
        }
        for p in self.peers.iter().filter(|p| **p != self.p2p_port) {
            args.push("--peer".to_owned());
            args.push(format!("/ip4/127.0.0.1/tcp/{p}"));
        }
        args
    }

    /// Its RPC's base URL (for [`crate::RpcClient`]).
    #[must_use]
    pub fn rpc_url(&self) -> String {
        format!("http://127.0.0.1:{}", self.rpc_port)
    }
}

/// A free TCP port on 127.0.0.1 (bound, then released for a child to take).
///
/// # Errors
/// Binding or reading the address failed.
pub fn free_port() -> std::io::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}
