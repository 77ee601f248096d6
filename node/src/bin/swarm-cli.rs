//! The `swarm-cli` inspection tool: parses the command line, runs the command through
//! [`swarm_node::inspect`], prints its text (or `--json`) and exits 0; on an error prints
//! one line naming what was not found or what to do, and exits 1. `verify` on a chain with
//! a bad block prints its report and exits 2.

use std::process::ExitCode;

use clap::Parser;
use swarm_node::inspect::{self, Args};

fn main() -> ExitCode {
    let args = Args::parse();
    match inspect::run(&args) {
        Ok(out) => {
            if args.json {
                match serde_json::to_string_pretty(&out.json) {
                    Ok(text) => println!("{text}"),
                    Err(e) => {
                        eprintln!("swarm-cli: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                print!("{}", out.text);
            }
            if out.ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("swarm-cli: {e}");
            ExitCode::FAILURE
        }
    }
}
