//! The `swarm-node` command line: parsing and validation only, so that every malformed
//! flag fails at start with one clear line.

use std::{net::SocketAddr, path::PathBuf};

use clap::Parser;
use libp2p::Multiaddr;

use crate::NodeError;

/// One swarm-rl worker node: trains PPO on its local arm, gossips updates, mines blocks.
#[derive(Debug, Clone, Parser)]
#[command(name = "swarm-node", version, about)]
pub struct Cli {
    /// Genesis file of the chain to join.
    #[arg(long, value_name = "FILE")]
    pub genesis: PathBuf,
    /// Log lines: `text` (coloured only on a terminal, never with `NO_COLOR` set) or
    /// `json` (one object a line, for log collectors). `RUST_LOG` picks the levels.
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Data directory (block store, node key).
    #[arg(long, value_name = "DIR", default_value = "swarm-node-data")]
    pub data_dir: PathBuf,
    /// Listen address (a multiaddr); the default picks a free port on all interfaces.
    #[arg(long, value_name = "MULTIADDR", default_value = "/ip4/0.0.0.0/tcp/0", value_parser = parse_multiaddr)]
    pub listen: Multiaddr,
    /// Address other machines reach this node at (a multiaddr, e.g. the public IP and the
    /// forwarded port behind NAT; repeatable): told to peers by identify and the DHT
    /// beside the listen addresses.
    #[arg(long = "announce", value_name = "MULTIADDR", value_parser = parse_multiaddr)]
    pub announce: Vec<Multiaddr>,
    /// Bootstrap peer to dial and keep connected (repeatable).
    #[arg(long = "peer", value_name = "MULTIADDR", value_parser = parse_multiaddr)]
    pub peers: Vec<Multiaddr>,
    /// RPC (HTTP + JSON) address; port 0 picks a free one.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:0")]
    pub rpc: SocketAddr,
    /// Do not mine.
    #[arg(long)]
    pub no_mine: bool,
    /// Do not train.
    #[arg(long)]
    pub no_train: bool,
    /// Train alone with no network (the baseline).
    #[arg(long, conflicts_with_all = ["peers", "no_train"])]
    pub solo: bool,
    /// Turn off mDNS LAN discovery.
    #[arg(long)]
    pub no_mdns: bool,
    /// Override a local arm parameter that genesis allows to differ (repeatable).
    #[arg(long = "env", value_name = "KEY=VALUE", value_parser = parse_env_override)]
    pub env: Vec<(String, String)>,
    /// Seed of the local environment and training randomness.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Keep every block body (an archival node, for serving full history and `swarm-cli
    /// verify` from genesis). Without it, bodies older than `--keep-blocks` are deleted;
    /// headers, summaries and recent model snapshots stay.
    #[arg(long, conflicts_with = "keep_blocks")]
    pub archive: bool,
    /// Block bodies to keep below the tip when pruning (at least 64; branches forking
    /// deeper are refused).
    #[arg(long, value_name = "N", default_value_t = swarm_chain::blocktree::DEFAULT_KEEP_BLOCKS,
        value_parser = clap::value_parser!(u64).range(64..))]
    pub keep_blocks: u64,
    /// Differential privacy: clip each update to this L2 norm and add Gaussian noise of
    /// `--dp-noise` times it to every value before signing (needs `--dp-noise`).
    #[arg(long, value_name = "C", requires = "dp_noise")]
    pub dp_clip: Option<f64>,
    /// The noise multiplier sigma: noise standard deviation = sigma * C (needs `--dp-clip`).
    #[arg(long, value_name = "SIGMA", requires = "dp_clip")]
    pub dp_noise: Option<f64>,
    /// The delta epsilon is stated at.
    #[arg(long, value_name = "DELTA", default_value_t = 1e-5)]
    pub dp_delta: f64,
    /// Stop publishing updates before epsilon would pass this (needs `--dp-clip`).
    #[arg(long, value_name = "EPSILON", requires = "dp_clip")]
    pub dp_epsilon_budget: Option<f64>,
    /// Print the `model` values genesis must carry for its arm and model sections
    /// (obs_dim, param_count, actor_params, model_root) as JSON, and exit.
    #[arg(long)]
    pub print_genesis_values: bool,
    /// Publish this node's own updates straight to gossip instead of along a Dandelion
    /// stem of random peers first (faster by a hop or few; the first gossiper is then the
    /// signer). Relaying other nodes' stems stays on.
    #[arg(long)]
    pub no_stem: bool,
    /// Chance that a stem relay publishes rather than passing the update on (mean stem
    /// length 1 / P relays, capped by the swarm's size: a stem never revisits a node).
    #[arg(long, value_name = "P", default_value_t = crate::stem::DEFAULT_FLUFF, value_parser = parse_probability)]
    pub stem_fluff: f64,
    /// Log what this node sees of every update (first relayer, time) as JSON lines, for
    /// `swarm-cli linkage`. Grows ~130 bytes an update: a measurement aid, not for days.
    #[arg(long, value_name = "FILE")]
    pub observe_log: Option<PathBuf>,
    /// Train every round from the tip's model with fresh optimizer moments, and wait for
    /// the next tip after each update: nothing this node keeps between rounds then shapes
    /// its next update, so its updates cannot be linked by their direction. Costs the wall
    /// time spent waiting for blocks.
    #[arg(long)]
    pub unlinkable: bool,
}

/// Parses a multiaddr, naming the flag's expected form on failure.
pub fn parse_multiaddr(s: &str) -> Result<Multiaddr, NodeError> {
    s.parse().map_err(|_| NodeError::Arg {
        flag: "multiaddr",
        got: s.to_owned(),
        expected: "a multiaddr such as /ip4/127.0.0.1/tcp/4001",
    })
}

/// Parses a probability in (0, 1].
pub fn parse_probability(s: &str) -> Result<f64, NodeError> {
    match s.parse::<f64>() {
        Ok(p) if p > 0.0 && p <= 1.0 => Ok(p),
        _ => Err(NodeError::Arg {
            flag: "probability",
            got: s.to_owned(),
            expected: "a number in (0, 1]",
        }),
    }
}

/// Parses `KEY=VALUE`: a non-empty key of letters, digits, `_`, `.` or `-`, and a
/// non-empty value.
pub fn parse_env_override(s: &str) -> Result<(String, String), NodeError> {
    let err = || NodeError::Arg {
        flag: "--env",
        got: s.to_owned(),
        expected: "KEY=VALUE with a non-empty key of [A-Za-z0-9_.-] and a non-empty value",
    };
    let (key, value) = s.split_once('=').ok_or_else(err)?;
    let key_ok = !key.is_empty()
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'.' | b'-'));
    if !key_ok || value.is_empty() {
        return Err(err());
    }
    Ok((key.to_owned(), value.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(["swarm-node"].iter().chain(args))
    }

    #[test]
    fn parses_every_flag() {
        let cli = parse(&[
            "--genesis",
            "g.json",
            "--data-dir",
            "d",
            "--listen",
            "/ip4/127.0.0.1/tcp/4001",
            "--announce",
            "/ip4/203.0.113.7/tcp/4001",
            "--peer",
            "/ip4/127.0.0.1/tcp/4002",
            "--peer",
            "/ip4/127.0.0.1/tcp/4003",
            "--rpc",
            "127.0.0.1:8080",
            "--no-mine",
            "--no-mdns",
            "--env",
            "link_mass=1.5",
            "--seed",
            "7",
            "--keep-blocks",
            "500",
            "--dp-clip",
            "0.5",
            "--dp-noise",
            "1.1",
            "--dp-epsilon-budget",
            "8",
            "--no-stem",
            "--stem-fluff",
            "0.5",
            "--observe-log",
            "obs.jsonl",
            "--unlinkable",
        ])
        .unwrap();
        assert!(cli.no_stem && cli.unlinkable);
        assert_eq!(cli.stem_fluff, 0.5);
        assert_eq!(cli.observe_log, Some(PathBuf::from("obs.jsonl")));
        assert_eq!((cli.dp_clip, cli.dp_noise), (Some(0.5), Some(1.1)));
        assert_eq!((cli.dp_delta, cli.dp_epsilon_budget), (1e-5, Some(8.0)));
        assert_eq!(cli.keep_blocks, 500);
        assert!(!cli.archive);
        assert_eq!(cli.peers.len(), 2);
        assert_eq!(cli.announce, ["/ip4/203.0.113.7/tcp/4001".parse().unwrap()]);
        assert_eq!(cli.env, [("link_mass".to_owned(), "1.5".to_owned())]);
        assert!(cli.no_mine && cli.no_mdns && !cli.no_train && !cli.solo);
        assert_eq!(cli.seed, Some(7));
    }

    #[test]
    fn rejects_malformed_values() {
        assert!(parse(&[]).is_err(), "--genesis is required");
        assert!(parse(&["--genesis", "g", "--peer", "127.0.0.1:4001"]).is_err());
        assert!(parse(&["--genesis", "g", "--announce", "203.0.113.7"]).is_err());
        assert!(parse(&["--genesis", "g", "--env", "novalue"]).is_err());
        assert!(parse(&["--genesis", "g", "--env", "=1"]).is_err());
        assert!(parse(&["--genesis", "g", "--env", "k="]).is_err());
        assert!(parse(&["--genesis", "g", "--solo", "--peer", "/ip4/1.2.3.4/tcp/1"]).is_err());
        assert!(parse(&["--genesis", "g", "--keep-blocks", "63"]).is_err());
        assert!(parse(&["--genesis", "g", "--archive", "--keep-blocks", "500"]).is_err());
        assert!(
            parse(&["--genesis", "g", "--dp-noise", "1"]).is_err(),
            "needs --dp-clip"
        );
        assert!(parse(&["--genesis", "g", "--dp-epsilon-budget", "8"]).is_err());
        assert!(parse(&["--genesis", "g", "--dp-clip", "x", "--dp-noise", "1"]).is_err());
        for p in ["0", "1.5", "-0.1", "nan", "x"] {
            assert!(
                parse(&["--genesis", "g", "--stem-fluff", p]).is_err(),
                "{p}"
            );
        }
        let msg = parse_multiaddr("nonsense").unwrap_err().to_string();
        assert!(msg.contains("nonsense") && msg.contains("/ip4/"), "{msg}");
    }
}

/// How `swarm-node` writes its log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object a line.
    Json,
}
