//! `swarm-genesis OUT.json [--timestamp-ms N]`: writes the devnet genesis
//! (`swarm_worker::genesis::devnet_spec`) with every derived value computed, and prints its
//! chain id.
//!
//! The timestamp is now unless given. Why a fresh genesis per devnet, as `geth --dev` and
//! `anvil` do: the difficulty rule (ASERT) anchors its schedule at the genesis timestamp,
//! so a chain started long after its genesis was written is that far behind schedule and
//! mines at the floor target until it catches up (days of blocks for a genesis a week
//! old). A genesis written at start is on schedule from its first block. The committed
//! genesis.json keeps a fixed timestamp for tests and experiments.

use std::process::ExitCode;

use swarm_worker::genesis::{build_config, devnet_spec};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first().filter(|a| !a.starts_with("--")) else {
        eprintln!("usage: swarm-genesis OUT.json [--timestamp-ms N]");
        return ExitCode::FAILURE;
    };
    let ts = match args.iter().position(|a| a == "--timestamp-ms") {
        Some(i) => match args.get(i + 1).and_then(|v| v.parse().ok()) {
            Some(v) => v,
            None => {
                eprintln!("swarm-genesis: --timestamp-ms needs a number of milliseconds");
                return ExitCode::FAILURE;
            }
        },
        None => swarm_node::chain_service::now_ms(),
    };
    let config = match build_config(&devnet_spec(ts)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("swarm-genesis: {e}");
            return ExitCode::FAILURE;
        }
    };
    let text = match serde_json::to_string_pretty(&config) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("swarm-genesis: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = std::fs::write(out, text + "\n") {
        eprintln!("swarm-genesis: writing {out}: {e}");
        return ExitCode::FAILURE;
    }
    match swarm_worker::genesis::NodeGenesis::load(std::path::Path::new(out)) {
        Ok(g) => {
            println!(
                "wrote {out}: devnet genesis at {ts} ms, chain id {}",
                g.genesis.chain_id()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("swarm-genesis: {out} does not load back: {e}");
            ExitCode::FAILURE
        }
    }
}
