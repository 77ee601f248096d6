//! `swarm-cli`: inspection of a chain, from a running node's RPC or a stopped node's data
//! directory, with the same output for both.
//!
//! Data flow:
//!
//! ```text
//!  args (clap) --> source::open --> dyn Source  (RpcSource: HTTP to /status, /blocks, ...;
//!                                                StoreSource: swarm_chain's Chain over the
//!                                                data dir's redb file)
//!              --> command: status | head | block | blocks | msg | model | verify | curve | eval
//!                  (view: plain serialisable values; verify: replay into a fresh Chain;
//!                   curve: CSV + SVG; eval: swarm_rl::round::evaluate; export: f32 file)
//!              --> Output { json, text } --> the binary prints one of them
//! ```
//!
//! Every command reads the chain only through [`source::Source`], so the two back ends
//! cannot drift apart: both fill the same `swarm_api::view` types (the RPC's own JSON).

pub mod args;
pub mod curve;
pub mod eval;
pub mod export;
pub mod linkage;
pub mod render;
pub mod source;
pub mod verify;

use crate::NodeError;
use serde::Serialize;
use serde_json::Value;
use swarm_api::view::BlockId;

pub use args::{Args, Command};

/// What a command produced: the `--json` form, the human form, and whether the command
/// found what it was asked to check (`verify` on a bad chain is not a failure to run,
/// but it must exit non-zero for scripts).
#[derive(Debug, Clone)]
pub struct Output {
    /// The machine-readable result.
    pub json: Value,
    /// The human-readable result (tables, one value per line).
    pub text: String,
    /// False when the command ran but its check failed.
    pub ok: bool,
}

impl Output {
    fn new<T: Serialize>(value: &T, text: String) -> Result<Self, NodeError> {
        Ok(Self {
            json: serde_json::to_value(value).map_err(|e| NodeError::Internal(e.to_string()))?,
            text,
            ok: true,
        })
    }
}

/// Runs one command of `args` against the source it names.
///
/// # Errors
/// The source cannot be opened (no such data dir, a dir in use by a running node, an
/// unreachable RPC), or what the command asked for was not found.
pub fn run(args: &Args) -> Result<Output, NodeError> {
    let source = source::open(&args.source)?;
    let src = source.as_ref();
    match &args.command {
        Command::Status => {
            let s = src.status()?;
            Output::new(&s, render::status(&s))
        }
        Command::Head => {
            let tip = src.status()?.chain.tip;
            let h = src.header(BlockId::Hash(tip))?;
            Output::new(&h, render::header(&h))
        }
        Command::Block { id } => {
            let b = src.block(*id)?;
            Output::new(&b, render::block(&b))
        }
        Command::Blocks { from, to } => {
            let tip = src.status()?.chain.height;
            let (from, to) = args::block_range(*from, *to, tip)?;
            let rows = src.summaries(from, to)?;
            Output::new(&rows, render::summaries(&rows))
        }
        Command::Msg { id } => {
            let m = src.msg(*id)?;
            Output::new(&m, render::msg(&m))
        }
        Command::Model { id, out } => {
            let layout = export::export(src, *id, out)?;
            Output::new(&layout, render::layout(&layout, out))
        }
        Command::Verify => {
            let report = verify::verify(src)?;
            let mut o = Output::new(&report, render::verify(&report))?;
            o.ok = report.is_ok();
            Ok(o)
        }
        Command::Curve { csv, svg } => {
            let rows = curve::rows(src)?;
            curve::write_files(&rows, csv.as_deref(), svg.as_deref())?;
            let mut text = render::curve(&rows);
            for p in [csv, svg].into_iter().flatten() {
                text.push_str(&format!("wrote {}\n", p.display()));
            }
            Output::new(&rows, text)
        }
        Command::Eval {
            id,
            episodes,
            seed,
            private_layers,
        } => {
            let e = eval::eval(src, *id, *episodes, *seed, private_layers.as_deref())?;
            Output::new(&e, render::eval(&e))
        }
        Command::Linkage {
            observations,
            coalition,
        } => {
            let r = linkage::linkage(src, observations, coalition)?;
            Output::new(&r, render::linkage(&r))
        }
    }
}
