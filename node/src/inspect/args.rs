//! The `swarm-cli` command line (clap): which chain to read and which command to run.
//! Value parsers reject malformed ids, URLs and counts at parse time with one clear line.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use swarm_chain::MsgId;

use crate::NodeError;
use swarm_api::view::BlockId;

/// How many blocks `blocks` lists without `--from`.
pub const DEFAULT_BLOCKS: u64 = 20;
/// Default `eval --episodes` (the experiment's threshold uses 100 deterministic episodes).
pub const DEFAULT_EPISODES: usize = 100;

/// Inspects a swarm-rl chain through a running node's RPC or a stopped node's data dir.
#[derive(Debug, Clone, Parser)]
#[command(name = "swarm-cli", version, about)]
pub struct Args {
    /// Where the chain is.
    #[command(flatten)]
    pub source: SourceArgs,
    /// Print JSON (for scripts) instead of text.
    #[arg(long, global = true)]
    pub json: bool,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The chain to read: a running node's RPC, or a stopped node's data dir and its genesis.
#[derive(Debug, Clone, clap::Args)]
pub struct SourceArgs {
    /// A running node's RPC, e.g. http://127.0.0.1:47200 (scripts/devnet.sh rpc 0).
    #[arg(long, value_name = "URL", global = true, value_parser = parse_rpc_url, conflicts_with = "data_dir")]
    pub rpc: Option<String>,
    /// A stopped node's data dir (a running node locks it: use --rpc).
    #[arg(long, value_name = "DIR", global = true)]
    pub data_dir: Option<PathBuf>,
    /// The chain's genesis file, for --data-dir (default: genesis.json).
    #[arg(long, value_name = "FILE", global = true, conflicts_with = "rpc")]
    pub genesis: Option<PathBuf>,
}

/// The commands.
#[derive(Debug, Clone, Subcommand)]
pub enum Command {
    /// Chain id, tip, height, work, model root (and a running node's peers, mempool, round).
    Status,
    /// The best tip's header.
    Head,
    /// A block: header fields and each update's pseudonym, env steps, stats and norm.
    Block {
        /// Height (best chain) or block hash.
        #[arg(value_name = "HEIGHT|HASH")]
        id: BlockId,
    },
    /// Best-chain blocks as a table (default: the last 20).
    Blocks {
        /// First height.
        #[arg(long, value_name = "H")]
        from: Option<u64>,
        /// Last height (default: the tip).
        #[arg(long, value_name = "H")]
        to: Option<u64>,
    },
    /// An update message by id (64 hex characters).
    Msg {
        /// Message id.
        #[arg(value_name = "ID")]
        id: MsgId,
    },
    /// Exports the global model after a block: FILE (f32 little-endian) and FILE.json (layout).
    Model {
        /// Height (best chain) or block hash.
        #[arg(value_name = "HEIGHT|HASH")]
        id: BlockId,
        /// The parameter file to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Re-validates the stored best chain from genesis, every rule including model_root.
    Verify,
    /// The learning curve the chain records, per block (optionally as CSV and SVG files).
    Curve {
        /// Write the curve as CSV.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Draw the curve as SVG.
        #[arg(long, value_name = "FILE")]
        svg: Option<PathBuf>,
    },
    /// Evaluates the global model after a block on a local arm with genesis' task.
    Eval {
        /// Height (best chain) or block hash.
        #[arg(value_name = "HEIGHT|HASH")]
        id: BlockId,
        /// Deterministic episodes to run.
        #[arg(long, value_name = "K", default_value_t = DEFAULT_EPISODES, value_parser = parse_episodes)]
        episodes: usize,
        /// Seed of the episodes' start states.
        #[arg(long, value_name = "S", default_value_t = 0)]
        seed: u64,
        /// Under a genesis with private layers: a node's own (its data dir's
        /// private_layers.bin) to evaluate with the chain's shared layers; without it,
        /// genesis's untrained initial ones.
        #[arg(long, value_name = "FILE")]
        private_layers: Option<PathBuf>,
    },
    /// The pseudonym attacker: with every node's `--observe-log`, how often a coalition of
    /// nodes tells which node signed each update on the chain, and links a node's
    /// updates across blocks, against chance.
    Linkage {
        /// Every node's observation log (one file per node).
        #[arg(long = "observations", value_name = "FILE", required = true, num_args = 1..)]
        observations: Vec<PathBuf>,
        /// Coalition sizes to evaluate (every subset of each size).
        #[arg(long, value_name = "K", value_delimiter = ',', default_value = "1")]
        coalition: Vec<usize>,
    },
}

/// Accepts `http://HOST:PORT[/]` or a bare `HOST:PORT` (http is implied); the RPC is plain
/// HTTP on loopback, so https is refused rather than silently downgraded.
///
/// # Errors
/// A URL of another scheme, or without a host.
pub fn parse_rpc_url(s: &str) -> Result<String, String> {
    let s = s.trim();
    let url = if s.contains("://") {
        s.to_owned()
    } else {
        format!("http://{s}")
    };
    let rest = url.strip_prefix("http://").ok_or_else(|| {
        format!("RPC URL {s:?}: expected http://HOST:PORT (the node's RPC is plain HTTP)")
    })?;
    let rest = rest.trim_end_matches('/');
    if rest.is_empty() || rest.starts_with(':') || rest.contains('/') {
        return Err(format!("RPC URL {s:?}: expected http://HOST:PORT"));
    }
    Ok(format!("http://{rest}"))
}

fn parse_episodes(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(k) if (1..=1_000_000).contains(&k) => Ok(k),
        _ => Err(format!(
            "episodes {s:?}: expected a count from 1 to 1000000"
        )),
    }
}

/// The heights `blocks` lists: `--to` defaults to the tip, `--from` to the last
/// [`DEFAULT_BLOCKS`] up to `--to`.
///
/// # Errors
/// `NotFound` for a `--from` above the tip; `Arg` when `--from` is above `--to`.
pub fn block_range(from: Option<u64>, to: Option<u64>, tip: u64) -> Result<(u64, u64), NodeError> {
    let to = to.unwrap_or(tip).min(tip);
    let from = from.unwrap_or_else(|| to.saturating_sub(DEFAULT_BLOCKS - 1));
    if from > tip {
        return Err(NodeError::NotFound(format!(
            "height {from} (the tip is at {tip})"
        )));
    }
    if from > to {
        return Err(NodeError::Usage(format!(
            "--from {from} is above --to {to}"
        )));
    }
    Ok((from, to))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpc_urls() {
        assert_eq!(
            parse_rpc_url("127.0.0.1:47200").unwrap(),
            "http://127.0.0.1:47200"
        );
        assert_eq!(
            parse_rpc_url("http://localhost:1/").unwrap(),
            "http://localhost:1"
        );
        assert!(
            parse_rpc_url("https://x:1")
                .unwrap_err()
                .contains("plain HTTP")
        );
        assert!(parse_rpc_url("http://").is_err());
        assert!(parse_rpc_url("http://h:1/status").is_err());
    }

    #[test]
    fn ranges() {
        assert_eq!(block_range(None, None, 5).unwrap(), (0, 5));
        assert_eq!(block_range(None, None, 100).unwrap(), (81, 100));
        assert_eq!(block_range(Some(3), Some(999), 10).unwrap(), (3, 10));
        assert!(matches!(
            block_range(Some(11), None, 10),
            Err(NodeError::NotFound(_))
        ));
        assert!(matches!(
            block_range(Some(4), Some(2), 10),
            Err(NodeError::Usage(_))
        ));
    }
}
