//! # swarm-chain: what a block means
//!
//! Where it sits: below the node and the simulation, above `swarm-consensus` (which
//! knows only headers, targets and work). It owns the meaning of a block and knows
//! nothing of networks, threads or clocks: every function takes the time it needs.
//!
//! Data flow: the node decodes bytes from the network into unchecked values; `validate`
//! checks a block against its parent (through a [`validate::ChainView`]) and the genesis
//! rules, computing the block's state with the same transition (`state::apply_updates`)
//! that the miner's template uses; only checked blocks reach the store and the block
//! tree, which chooses the best chain.
//!
//! ```text
//!  bytes --encode/header/update/block--> Block<Unchecked>
//!        --validate (rules 1-7, ChainView)--> Validated (Block<Checked> + ModelState)
//!        --blocktree::Chain::accept_block--> store (one transaction) + fork choice
//!  candidates --template::build_template--> Template (header, msgs, state) --> miner
//! ```
//!
//! Modules:
//!
//! | module | holds |
//! |---|---|
//! | [`hash`], [`encode`], [`header`], [`update`], [`block`], [`merkle`] | the values and their canonical encodings |
//! | [`genesis`] | genesis.json: limits, rules, block 0, the initial state |
//! | [`codec`] | update codecs (f32, int8 with per-chunk scales, top-k, rand-k): the payload's wire form |
//! | [`share`] | proof-of-work shares: an update's aggregation weight |
//! | [`lag`] | staleness weights: what an update on an older base counts for |
//! | [`aggregate`] | the aggregation rules (mean, trimmed mean, ...) over a block's updates |
//! | [`state`] | the model state, its `model_root`, and the state transition (`apply_updates`) |
//! | [`validate`] | the consensus rules a block must pass, and [`ChainView`] |
//! | [`template`] | the block template a miner searches nonces for |
//! | [`store`] | the block store (redb: blocks, index, kept states, tip, the prune floor) |
//! | [`summary`] | what a block's body reported, kept after pruning (the learning curve) |
//! | [`blocktree`] | [`blocktree::Chain`]: the block tree, fork choice, reorgs, orphans ([`orphans`]) |
//! | [`snapshot`] | starting a chain from checked headers, one block's state and its window |
//! | [`error`] | [`ChainError`] and its [`Disposition`] |
//! | `testkit` (feature `testkit`) | builders for tests: the tiny genesis, a view, signed updates, a block miner |

// Consensus code: no panics from unwraps or indexing, no unchecked arithmetic.
#![deny(
    clippy::unwrap_used,
    clippy::indexing_slicing,
    clippy::arithmetic_side_effects
)]

pub mod aggregate;
pub mod block;
pub mod blocktree;
pub mod codec;
pub mod encode;
pub mod error;
pub mod genesis;
pub mod hash;
pub mod header;
pub mod lag;
pub mod merkle;
pub mod orphans;
pub mod share;
pub mod snapshot;
pub mod state;
pub mod store;
pub mod summary;
pub mod template;
#[cfg(feature = "testkit")]
pub mod testkit;
pub mod update;
pub mod validate;

pub use block::{Block, Checked, CompactBlock, Unchecked};
pub use encode::{Decode, DecodeLimits, Encode};
pub use error::{ChainError, Disposition};
pub use genesis::{Genesis, GenesisConfig};
pub use hash::{BlockHash, ChainId, ModelRoot, MsgId, MsgsRoot, PayloadHash};
pub use header::{HEADER_LEN, Header, SealedHeader};
pub use state::apply_updates;
pub use template::{Template, build_template};
pub use update::{UpdateMsg, UpdateParts, UpdateStats};
pub use validate::{ChainView, Rejected, Validated, validate_block};
