//! # swarm-chain: what a block means
//!
//! Data flow: the node decodes bytes from the network (`encode`, `header`, `update`,
//! `block`) into unchecked values; `validate` checks a block against its parent (through a
//! [`validate::ChainView`]) and the genesis rules (`genesis`), using the same
//! aggregate + apply path (`template`, `aggregate`, `state`) that the miner uses to build
//! block templates; only checked blocks reach the store and the fork-choice tree.

pub mod aggregate;
pub mod block;
pub mod encode;
pub mod error;
pub mod genesis;
pub mod hash;
pub mod header;
pub mod merkle;
pub mod orphans;
pub mod state;
pub mod store;
pub mod template;
#[cfg(feature = "testkit")]
pub mod testkit;
pub mod tree;
pub mod update;
pub mod validate;

pub use block::{Block, Checked, CompactBlock, Unchecked};
pub use encode::{Decode, DecodeLimits, Encode};
pub use error::{ChainError, Disposition};
pub use genesis::{Genesis, GenesisConfig};
pub use hash::{BlockHash, ChainId, ModelRoot, MsgId, MsgsRoot, PayloadHash};
pub use header::{HEADER_LEN, Header, SealedHeader};
pub use template::{Template, apply_updates, build_template};
pub use update::{UpdateMsg, UpdateParts, UpdateStats};
pub use validate::{ChainView, Rejected, Validated, validate_block};
