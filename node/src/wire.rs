//! The sync protocol's payloads (request-response over `/swarm-rl/<chain-id>/sync/1`).
//!
//! Where it sits: [`crate::sync`] builds [`Request`]s and [`Response`]s; this module turns
//! them into the bytes [`crate::network::NetworkClient::request`] carries, with the chain
//! crate's canonical codec (fixed-width little-endian integers, `u32` counts). Chain values
//! (headers, blocks, update messages) are encoded by the chain crate itself; this module
//! only composes them.
//!
//! Every decoder takes the genesis [`DecodeLimits`], checks each count against the protocol
//! bound *before* allocating, sizes buffers from the bytes actually present, and rejects
//! trailing bytes, unknown tags and unknown error codes. So `encode(decode(b)) == b` for
//! every accepted `b`, and no peer can make us allocate by what it claims.
//!
//! Layout: one tag byte, then the variant's fields.
//! - `Request::Status(s)` = 0, status. `GetHeaders` = 1, `u32` n, n x 32 (locator), `u32` max.
//!   `GetBlocks` = 2, `u32` n, n x 32. `GetUpdates` = 3, `u32` n, n x 32. `GetState` = 4,
//!   32 (block hash). `Stem` = 5, one update message (DESIGN.md §4: the Dandelion stem).
//! - `Response::Status` = 0, status. `Headers` = 1, `u32` n, n x 168. `Blocks` = 2, `u32` n,
//!   n x (`u32` len, block). `Updates` = 3, `u32` n, n x update. `Error` = 4, `u16` code.
//!   `State` = 5, `u32` len, the model state's canonical encoding. `Taken` = 6 (a stem
//!   update was valid and is on its way).
//! - Status: genesis 32, tip 32, height `u64`, total work 32 (big-endian U256), anchor
//!   `u64` (the lowest height whose state the peer can serve).

use swarm_chain::encode::Reader;
use swarm_chain::state::ModelState;
use swarm_chain::{Block, BlockHash, Decode, DecodeLimits, Encode, MsgId, SealedHeader, UpdateMsg};
use swarm_consensus::work::Work;

use crate::NodeError;

/// Most hashes in a block locator (Bitcoin's is ~10 + log2(height); 64 covers 2^54 blocks).
pub const MAX_LOCATOR: usize = 64;
/// Most headers one `Headers` response carries (Bitcoin's getheaders limit).
pub const MAX_HEADERS: u32 = 2000;
/// Most block hashes one `GetBlocks` request may name.
pub const MAX_GET_BLOCKS: usize = 64;
/// Page budget of a `Blocks` response: the responder stops adding blocks once the page
/// reaches this size (a single block larger than it is still sent alone). Must stay below
/// the network's `max_response_bytes` (8 MiB by default) minus one block.
pub const BLOCK_PAGE_BYTES: usize = 3 * 1024 * 1024;

/// A peer's view of its chain, exchanged on connect (both directions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// Hash of its genesis block (the chain's identity).
    pub genesis: BlockHash,
    /// Its best tip.
    pub tip: BlockHash,
    /// Height of the tip.
    pub height: u64,
    /// Cumulative work through the tip.
    pub total_work: Work,
    /// Its prune anchor: it has bodies only from about here and states only from here
    /// (0: every height). A fresh node that cannot replay from genesis asks for a
    /// snapshot instead.
    pub anchor: u64,
}

/// Why a request was not answered with data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    /// The request did not decode, or broke a protocol bound.
    Malformed,
    /// The responder failed internally (store error).
    Internal,
    /// The responder is overloaded; ask someone else.
    Busy,
    /// The status names another genesis.
    WrongGenesis,
    /// The responder does not have it (below its prune anchor, or not on its best chain).
    Unavailable,
}

impl ErrorCode {
    const fn to_u16(self) -> u16 {
        match self {
            Self::Malformed => 1,
            Self::Internal => 2,
            Self::Busy => 3,
            Self::WrongGenesis => 4,
            Self::Unavailable => 5,
        }
    }

    const fn from_u16(v: u16) -> Option<Self> {
        match v {
            1 => Some(Self::Malformed),
            2 => Some(Self::Internal),
            3 => Some(Self::Busy),
            4 => Some(Self::WrongGenesis),
            5 => Some(Self::Unavailable),
            _ => None,
        }
    }
}

/// What one peer asks another.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// "Here is my status; what is yours?"
    Status(Status),
    /// Best-chain headers after the first locator hash the responder has on its best chain.
    GetHeaders {
        /// Block locator (newest first), at most [`MAX_LOCATOR`].
        locator: Vec<BlockHash>,
        /// Most headers wanted, at most [`MAX_HEADERS`].
        max: u32,
    },
    /// Full blocks by hash (answered in order, stopping at the page budget or the first
    /// unknown hash).
    GetBlocks {
        /// At most [`MAX_GET_BLOCKS`].
        hashes: Vec<BlockHash>,
    },
    /// Update messages by id (compact-block reconstruction).
    GetUpdates {
        /// At most genesis `max_updates`.
        ids: Vec<MsgId>,
    },
    /// The whole model state after a best-chain block (snapshot sync).
    GetState {
        /// The block.
        block: BlockHash,
    },
    /// "Pass this update on along the stem, or fluff it" (the sender may be its signer or
    /// a relay; the receiver cannot tell which).
    Stem(Box<UpdateMsg>),
}

/// The answer to a [`Request`].
#[derive(Debug, Clone, PartialEq)]
pub enum Response {
    /// The responder's status.
    Status(Status),
    /// Headers in chain order.
    Headers(Vec<SealedHeader>),
    /// Full blocks, a prefix of what was asked for.
    Blocks(Vec<Block>),
    /// The update messages the responder had, in the order asked.
    Updates(Vec<UpdateMsg>),
    /// The model state asked for (checked by the asker against the block's header).
    State(ModelState),
    /// No data.
    Error(ErrorCode),
    /// The stem update was valid; the receiver passes it on.
    Taken,
}

// ------------------------------------------------------------------ encoding helpers

fn put_u32_len(out: &mut Vec<u8>, n: usize) {
    // Every list here is bounded far below u32::MAX by the protocol constants.
    out.extend_from_slice(&u32::try_from(n).unwrap_or(u32::MAX).to_le_bytes());
}

fn put_hashes<'a>(out: &mut Vec<u8>, hashes: impl ExactSizeIterator<Item = &'a [u8; 32]>) {
    put_u32_len(out, hashes.len());
    for h in hashes {
        out.extend_from_slice(h);
    }
}

fn chain_err(what: &'static str) -> impl Fn(swarm_chain::ChainError) -> NodeError + Copy {
    move |e| NodeError::Wire {
        what,
        reason: e.to_string(),
    }
}

/// Reads a `u32` count and checks it against `max` before anything is allocated.
fn count(r: &mut Reader<'_>, what: &'static str, max: usize) -> Result<usize, NodeError> {
    let n = r.u32().map_err(chain_err(what))?;
    let n = usize::try_from(n).unwrap_or(usize::MAX);
    if n > max {
        return Err(NodeError::WireLimit {
            what,
            got: n as u64,
            expected: max as u64,
        });
    }
    Ok(n)
}

/// `n` 32-byte values; the capacity is bounded by the bytes present, not by `n` alone.
fn hashes<T>(
    r: &mut Reader<'_>,
    what: &'static str,
    max: usize,
    make: fn([u8; 32]) -> T,
) -> Result<Vec<T>, NodeError> {
    let n = count(r, what, max)?;
    let mut out = Vec::with_capacity(n.min(r.remaining() / 32));
    for _ in 0..n {
        out.push(make(r.array().map_err(chain_err(what))?));
    }
    Ok(out)
}

fn finish(r: Reader<'_>, what: &'static str) -> Result<(), NodeError> {
    r.finish().map_err(chain_err(what))
}

impl Status {
    const LEN: usize = 32 + 32 + 8 + 32 + 8;

    fn encode_to(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(self.genesis.as_bytes());
        out.extend_from_slice(self.tip.as_bytes());
        out.extend_from_slice(&self.height.to_le_bytes());
        out.extend_from_slice(&self.total_work.to_be_bytes());
        out.extend_from_slice(&self.anchor.to_le_bytes());
    }

    fn decode_from(r: &mut Reader<'_>) -> Result<Self, NodeError> {
        let e = chain_err("status");
        let genesis = BlockHash::from_bytes(r.array().map_err(e)?);
        let tip = BlockHash::from_bytes(r.array().map_err(e)?);
        let height = r.u64().map_err(e)?;
        let total_work = Work::from_be_bytes(r.array().map_err(e)?);
        let anchor = r.u64().map_err(e)?;
        Ok(Self {
            genesis,
            tip,
            height,
            total_work,
            anchor,
        })
    }
}

impl Request {
    /// The canonical encoding.
    #[must_use]
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Self::Status(s) => {
                out.reserve(1 + Status::LEN);
                out.push(0);
                s.encode_to(&mut out);
            }
            Self::GetHeaders { locator, max } => {
                out.push(1);
                put_hashes(&mut out, locator.iter().map(BlockHash::as_bytes));
                out.extend_from_slice(&max.to_le_bytes());
            }
            Self::GetBlocks { hashes } => {
                out.push(2);
                put_hashes(&mut out, hashes.iter().map(BlockHash::as_bytes));
            }
            Self::GetUpdates { ids } => {
                out.push(3);
                put_hashes(&mut out, ids.iter().map(MsgId::as_bytes));
            }
            Self::GetState { block } => {
                out.push(4);
                out.extend_from_slice(block.as_bytes());
            }
            Self::Stem(msg) => {
                out.reserve(1 + msg.encoded_len());
                out.push(STEM_TAG);
                msg.encode_to(&mut out);
            }
        }
        out
    }

    /// Decodes a request under the genesis limits (bounds `GetUpdates` by `max_updates`).
    ///
    /// # Errors
    /// `Wire` for an unknown tag, a short input or trailing bytes; `WireLimit` for a list
    /// over its bound.
    pub fn decode(bytes: &[u8], limits: &DecodeLimits) -> Result<Self, NodeError> {
        let what = "request";
        let mut r = Reader::new(bytes);
        let [tag] = r.array::<1>().map_err(chain_err(what))?;
        let req = match tag {
            0 => Self::Status(Status::decode_from(&mut r)?),
            1 => {
                let locator = hashes(&mut r, "locator", MAX_LOCATOR, BlockHash::from_bytes)?;
                let max = r.u32().map_err(chain_err(what))?;
                if max > MAX_HEADERS {
                    return Err(NodeError::WireLimit {
                        what: "getheaders max",
                        got: u64::from(max),
                        expected: u64::from(MAX_HEADERS),
                    });
                }
                Self::GetHeaders { locator, max }
            }
            2 => Self::GetBlocks {
                hashes: hashes(&mut r, "getblocks", MAX_GET_BLOCKS, BlockHash::from_bytes)?,
            },
            3 => Self::GetUpdates {
                ids: hashes(&mut r, "getupdates", max_updates(limits), MsgId::from_bytes)?,
            },
            4 => Self::GetState {
                block: BlockHash::from_bytes(r.array().map_err(chain_err(what))?),
            },
            STEM_TAG => Self::Stem(Box::new(
                UpdateMsg::decode_from(&mut r, limits).map_err(chain_err("update"))?,
            )),
            other => {
                return Err(NodeError::Wire {
                    what,
                    reason: format!("unknown tag {other}"),
                });
            }
        };
        finish(r, what)?;
        Ok(req)
    }
}

/// The tag of [`Request::Stem`].
const STEM_TAG: u8 = 5;

/// Whether request bytes are a stem request (the router hands those to the stem, the
/// rest to sync); the full decode still checks them.
#[must_use]
pub fn is_stem(bytes: &[u8]) -> bool {
    bytes.first() == Some(&STEM_TAG)
}

fn max_updates(limits: &DecodeLimits) -> usize {
    usize::try_from(limits.max_updates).unwrap_or(usize::MAX)
}

/// Most blocks one page can hold: every block is at least a header plus a count, so the
/// network's response limit bounds this; the constant keeps the allocation bound explicit.
const MAX_PAGE_BLOCKS: usize = 4096;

impl Response {
    /// The canonical encoding.
    #[must_use]
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Self::Status(s) => {
                out.reserve(1 + Status::LEN);
                out.push(0);
                s.encode_to(&mut out);
            }
            Self::Headers(hs) => {
                out.reserve(5 + hs.len() * swarm_chain::HEADER_LEN);
                out.push(1);
                put_u32_len(&mut out, hs.len());
                for h in hs {
                    h.encode_to(&mut out);
                }
            }
            Self::Blocks(bs) => {
                out.reserve(5 + bs.iter().map(|b| 4 + b.encoded_len()).sum::<usize>());
                out.push(2);
                put_u32_len(&mut out, bs.len());
                for b in bs {
                    put_u32_len(&mut out, b.encoded_len());
                    b.encode_to(&mut out);
                }
            }
            Self::Updates(ms) => {
                out.reserve(5 + ms.iter().map(Encode::encoded_len).sum::<usize>());
                out.push(3);
                put_u32_len(&mut out, ms.len());
                for m in ms {
                    m.encode_to(&mut out);
                }
            }
            Self::Error(code) => {
                out.push(4);
                out.extend_from_slice(&code.to_u16().to_le_bytes());
            }
            Self::State(state) => {
                let bytes = state.encode();
                out.reserve(5 + bytes.len());
                out.push(5);
                put_u32_len(&mut out, bytes.len());
                out.extend_from_slice(&bytes);
            }
            Self::Taken => out.push(6),
        }
        out
    }

    /// Decodes a response under the genesis limits (each block against `max_block_bytes`,
    /// each message against `param_count` / `max_msg_bytes`, counts against the protocol).
    ///
    /// # Errors
    /// `Wire` / `WireLimit` as for [`Request::decode`].
    pub fn decode(bytes: &[u8], limits: &DecodeLimits) -> Result<Self, NodeError> {
        let what = "response";
        let mut r = Reader::new(bytes);
        let [tag] = r.array::<1>().map_err(chain_err(what))?;
        let resp = match tag {
            0 => Self::Status(Status::decode_from(&mut r)?),
            1 => {
                let n = count(&mut r, "headers", MAX_HEADERS as usize)?;
                let mut hs = Vec::with_capacity(n.min(r.remaining() / swarm_chain::HEADER_LEN));
                for _ in 0..n {
                    hs.push(
                        SealedHeader::decode_from(&mut r, limits).map_err(chain_err("header"))?,
                    );
                }
                Self::Headers(hs)
            }
            2 => {
                let n = count(&mut r, "blocks", MAX_PAGE_BLOCKS)?;
                let min_block = 4 + swarm_chain::HEADER_LEN + 4;
                let mut bs = Vec::with_capacity(n.min(r.remaining() / min_block));
                for _ in 0..n {
                    let len = r.u32().map_err(chain_err("block length"))?;
                    if len > limits.max_block_bytes {
                        return Err(NodeError::WireLimit {
                            what: "block bytes",
                            got: u64::from(len),
                            expected: u64::from(limits.max_block_bytes),
                        });
                    }
                    let body = r
                        .take(usize::try_from(len).unwrap_or(usize::MAX))
                        .map_err(chain_err("block"))?;
                    bs.push(Block::decode(body, limits).map_err(chain_err("block"))?);
                }
                Self::Blocks(bs)
            }
            3 => {
                let n = count(&mut r, "updates", max_updates(limits))?;
                let one = swarm_chain::update::msg_encoded_len(
                    &limits.codec,
                    usize::try_from(limits.param_count).unwrap_or(usize::MAX),
                    0,
                )
                .max(1);
                let mut ms = Vec::with_capacity(n.min(r.remaining() / one));
                for _ in 0..n {
                    ms.push(UpdateMsg::decode_from(&mut r, limits).map_err(chain_err("update"))?);
                }
                Self::Updates(ms)
            }
            4 => {
                let v = u16::from_le_bytes(r.array().map_err(chain_err(what))?);
                let code = ErrorCode::from_u16(v).ok_or_else(|| NodeError::Wire {
                    what,
                    reason: format!("unknown error code {v}"),
                })?;
                Self::Error(code)
            }
            5 => {
                let n = usize::try_from(limits.param_count).unwrap_or(usize::MAX);
                let max = ModelState::max_encoded_len(n);
                let len = r.u32().map_err(chain_err("state length"))?;
                let len = usize::try_from(len).unwrap_or(usize::MAX);
                if len > max {
                    return Err(NodeError::WireLimit {
                        what: "state bytes",
                        got: len as u64,
                        expected: max as u64,
                    });
                }
                let bytes = r.take(len).map_err(chain_err("state"))?;
                Self::State(ModelState::decode(bytes, n).map_err(chain_err("state"))?)
            }
            6 => Self::Taken,
            other => {
                return Err(NodeError::Wire {
                    what,
                    reason: format!("unknown tag {other}"),
                });
            }
        };
        finish(r, what)?;
        Ok(resp)
    }
}
