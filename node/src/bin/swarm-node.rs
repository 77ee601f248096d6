//! The `swarm-node` daemon: parses the command line, starts a [`swarm_node::node::Node`]
//! and runs it until SIGINT/SIGTERM (exit 0) or an essential task fails (exit 1). Errors
//! at start exit non-zero with one clear line.

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::Parser;
use swarm_node::{
    NodeError,
    cli::{Cli, LogFormat},
    node::{Node, NodeOptions},
};
use swarm_worker::genesis;

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logs(cli.log_format);
    if cli.print_genesis_values {
        return match print_values(&cli) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("swarm-node: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("swarm-node: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(&cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-node: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Levels from `RUST_LOG` (default `info`). Text is coloured only when stdout is a
/// terminal and `NO_COLOR` is unset or empty (no-color.org), so a log file holds no
/// escape codes.
fn init_logs(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt().with_env_filter(filter);
    match format {
        LogFormat::Json => logs.json().init(),
        LogFormat::Text => {
            let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
            logs.with_ansi(std::io::stdout().is_terminal() && !no_color)
                .init();
        }
    }
}

fn print_values(cli: &Cli) -> Result<(), NodeError> {
    let config = genesis::load_config(&cli.genesis)?;
    let values = genesis::compute_values(&config)?;
    let text = serde_json::to_string_pretty(&values).map_err(|e| NodeError::Genesis {
        field: "(values)".to_owned(),
        problem: e.to_string(),
    })?;
    println!("{text}");
    Ok(())
}

async fn run(cli: &Cli) -> Result<(), NodeError> {
    let node = Node::start(NodeOptions::from_cli(cli)).await?;
    node.run_until(shutdown_signal()).await
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() -> Result<(), NodeError> {
    let io = |source| NodeError::Io {
        context: "installing signal handlers".to_owned(),
        source,
    };
    let mut term =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).map_err(io)?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.map_err(io),
        _ = term.recv() => Ok(()),
    }
}
