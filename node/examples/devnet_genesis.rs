//! Writes the devnet genesis (`swarm_worker::genesis::devnet_spec`) with every derived value
//! computed: `cargo run --release -p swarm-node --example devnet_genesis -- genesis.json`.
//! The timestamp is now unless `--timestamp-ms N` is given.

use std::process::ExitCode;

use swarm_worker::genesis::{build_config, devnet_spec};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(out) = args.first() else {
        eprintln!("usage: devnet_genesis OUT.json [--timestamp-ms N]");
        return ExitCode::FAILURE;
    };
    let ts = match args.iter().position(|a| a == "--timestamp-ms") {
        Some(i) => match args.get(i + 1).and_then(|v| v.parse().ok()) {
            Some(v) => v,
            None => {
                eprintln!("--timestamp-ms needs a number");
                return ExitCode::FAILURE;
            }
        },
        None => swarm_node::chain_service::now_ms(),
    };
    let result = build_config(&devnet_spec(ts)).and_then(|c| {
        serde_json::to_string_pretty(&c).map_err(|e| swarm_worker::GenesisError::Field {
            field: "(whole)".to_owned(),
            problem: e.to_string(),
        })
    });
    match result {
        Ok(text) => match std::fs::write(out, text + "\n") {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("writing {out}: {e}");
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
