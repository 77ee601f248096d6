//! Blocks: a sealed header plus its ordered update messages, and the compact relay form.
//!
//! Verification lives in the types: [`Block<Unchecked>`] is what decoding or the network
//! hands you; [`Block<Checked>`] is produced only by `validate::validate_block` (and by the
//! crate's own store when it reads back what it stored), and the store accepts only it.
//!
//! Encoding: the 168-byte header, then the body: `u32` update count, then each message's
//! canonical encoding. The header's `body_bytes` commits to the body's encoded length and
//! `update_count` to its count; validation checks both against the body.
//!
//! A [`CompactBlock`] (BIP152-like relay) is the header plus the ordered MsgIds:
//! header, `u32` count, count x 32 bytes.

use std::marker::PhantomData;

use crate::encode::{Decode, DecodeLimits, Encode, Reader};
use crate::error::ChainError;
use crate::hash::{BlockHash, MsgId};
use crate::header::{HEADER_LEN, SealedHeader};
use crate::update::{UpdateMsg, msg_encoded_len};

/// Typestate: not (yet) validated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unchecked;

/// Typestate: passed every consensus rule against its parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checked;

/// A header and its body. `S` is [`Unchecked`] or [`Checked`].
#[derive(Debug, Clone, PartialEq)]
pub struct Block<S = Unchecked> {
    header: SealedHeader,
    msgs: Vec<UpdateMsg>,
    state: PhantomData<S>,
}

/// Encoded length of a body holding `msgs`.
#[must_use]
pub fn body_encoded_len(msgs: &[UpdateMsg]) -> usize {
    msgs.iter()
        .fold(4usize, |n, m| n.saturating_add(m.encoded_len()))
}

/// Appends the body encoding (count, then messages).
pub fn encode_body(msgs: &[UpdateMsg], out: &mut Vec<u8>) {
    let n = u32::try_from(msgs.len()).unwrap_or(u32::MAX);
    out.extend_from_slice(&n.to_le_bytes());
    for m in msgs {
        m.encode_to(out);
    }
}

impl<S> Block<S> {
    /// The sealed header.
    #[must_use]
    pub const fn header(&self) -> &SealedHeader {
        &self.header
    }

    /// The block's hash.
    #[must_use]
    pub const fn hash(&self) -> BlockHash {
        self.header.hash()
    }

    /// The update messages, in block order.
    #[must_use]
    pub fn msgs(&self) -> &[UpdateMsg] {
        &self.msgs
    }

    /// The MsgIds in block order.
    #[must_use]
    pub fn msg_ids(&self) -> Vec<MsgId> {
        self.msgs.iter().map(UpdateMsg::id).collect()
    }

    /// Encoded length of the body.
    #[must_use]
    pub fn body_len(&self) -> usize {
        body_encoded_len(&self.msgs)
    }

    /// Header and messages.
    #[must_use]
    pub fn into_parts(self) -> (SealedHeader, Vec<UpdateMsg>) {
        (self.header, self.msgs)
    }

    /// The compact relay form (header + ids).
    #[must_use]
    pub fn to_compact(&self) -> CompactBlock {
        CompactBlock {
            header: self.header,
            ids: self.msg_ids(),
        }
    }
}

impl Block<Unchecked> {
    /// Assembles a block from parts (a freshly mined block, or one rebuilt from a compact
    /// block and the mempool). Nothing is checked.
    #[must_use]
    pub const fn new(header: SealedHeader, msgs: Vec<UpdateMsg>) -> Self {
        Self {
            header,
            msgs,
            state: PhantomData,
        }
    }

    /// Marks the block checked. Only validation (and the store reading back blocks it
    /// stored after validation) may call this.
    pub(crate) fn assume_checked(self) -> Block<Checked> {
        Block {
            header: self.header,
            msgs: self.msgs,
            state: PhantomData,
        }
    }
}

impl Block<Checked> {
    /// Forgets the check (e.g. to re-validate against a different parent state).
    #[must_use]
    pub fn into_unchecked(self) -> Block<Unchecked> {
        Block::new(self.header, self.msgs)
    }
}

impl<S> Encode for Block<S> {
    fn encode_to(&self, out: &mut Vec<u8>) {
        out.reserve(self.encoded_len());
        out.extend_from_slice(&self.header.to_bytes());
        encode_body(&self.msgs, out);
    }

    fn encoded_len(&self) -> usize {
        HEADER_LEN.saturating_add(self.body_len())
    }
}

impl Decode for Block<Unchecked> {
    fn decode_from(r: &mut Reader<'_>, limits: &DecodeLimits) -> Result<Self, ChainError> {
        let header = SealedHeader::from_bytes(r.take(HEADER_LEN)?)?;
        let n = r.u32()?;
        if n > limits.max_updates {
            return Err(ChainError::EncodedTooManyUpdates {
                got: n,
                max: limits.max_updates,
            });
        }
        // Capacity from what the remaining bytes can hold, never from the prefix alone.
        let fit = r
            .remaining()
            .checked_div(msg_encoded_len(
                &limits.codec,
                usize::try_from(limits.param_count).unwrap_or(0),
                0,
            ))
            .unwrap_or(0);
        let mut msgs = Vec::with_capacity(usize::try_from(n).unwrap_or(0).min(fit));
        for _ in 0..n {
            msgs.push(UpdateMsg::decode_from(r, limits)?);
        }
        Ok(Self::new(header, msgs))
    }

    /// Checks the whole input against `max_block_bytes` first, then decodes.
    fn decode(bytes: &[u8], limits: &DecodeLimits) -> Result<Self, ChainError> {
        if bytes.len() > usize::try_from(limits.max_block_bytes).unwrap_or(usize::MAX) {
            return Err(ChainError::EncodedBlockTooLarge {
                got: bytes.len() as u64,
                max: u64::from(limits.max_block_bytes),
            });
        }
        let mut r = Reader::new(bytes);
        let b = Self::decode_from(&mut r, limits)?;
        r.finish()?;
        Ok(b)
    }
}

/// A block as relayed: the header and the ordered MsgIds; the receiver rebuilds the body
/// from its mempool (fetching missing messages by id), then validates the full block.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompactBlock {
    /// The sealed header.
    pub header: SealedHeader,
    /// The body's MsgIds in block order.
    pub ids: Vec<MsgId>,
}

impl Encode for CompactBlock {
    fn encode_to(&self, out: &mut Vec<u8>) {
        out.reserve(self.encoded_len());
        out.extend_from_slice(&self.header.to_bytes());
        let n = u32::try_from(self.ids.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&n.to_le_bytes());
        for id in &self.ids {
            out.extend_from_slice(id.as_bytes());
        }
    }

    fn encoded_len(&self) -> usize {
        HEADER_LEN
            .saturating_add(4)
            .saturating_add(self.ids.len().saturating_mul(32))
    }
}

impl Decode for CompactBlock {
    fn decode_from(r: &mut Reader<'_>, limits: &DecodeLimits) -> Result<Self, ChainError> {
        let header = SealedHeader::from_bytes(r.take(HEADER_LEN)?)?;
        let n = r.u32()?;
        if n > limits.max_updates {
            return Err(ChainError::EncodedTooManyUpdates {
                got: n,
                max: limits.max_updates,
            });
        }
        let mut ids = Vec::with_capacity(
            usize::try_from(n)
                .unwrap_or(0)
                .min(r.remaining().checked_div(32).unwrap_or(0)),
        );
        for _ in 0..n {
            ids.push(MsgId::from_bytes(r.array()?));
        }
        Ok(Self { header, ids })
    }
}

impl Encode for SealedHeader {
    fn encode_to(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_bytes());
    }

    fn encoded_len(&self) -> usize {
        HEADER_LEN
    }
}

impl Decode for SealedHeader {
    fn decode_from(r: &mut Reader<'_>, _limits: &DecodeLimits) -> Result<Self, ChainError> {
        Self::from_bytes(r.take(HEADER_LEN)?)
    }
}
