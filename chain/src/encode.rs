//! The one canonical binary codec for everything that is hashed, signed or sent.
//!
//! Rules (DESIGN.md §3, encoding): fixed-width little-endian integers, `u32` length
//! prefixes, `f32` as its IEEE-754 bit pattern, no maps, no optional fields. Every value
//! has exactly one encoding, so `encode(decode(b)) == b` for every accepted `b`.
//!
//! Decoding is bounds-checked and never panics: a [`Reader`] hands out sub-slices only
//! after checking they exist, and every length prefix is compared against the genesis-
//! derived [`DecodeLimits`] *before* anything is allocated for it. A decoder that does not
//! consume its whole input fails with `TrailingBytes`.

use crate::error::ChainError;

/// Size bounds from genesis that decoding enforces before allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Exact length every update vector must have.
    pub param_count: u32,
    /// Most update messages one block may carry.
    pub max_updates: u32,
    /// Largest encoded update message in bytes.
    pub max_msg_bytes: u32,
    /// Largest encoded block (header + body) in bytes.
    pub max_block_bytes: u32,
    /// Most proof-of-work shares one update may carry (0 when genesis weighs no shares).
    pub max_shares: u32,
    /// How update vectors are encoded.
    pub codec: crate::codec::UpdateCodec,
}

/// Values with a canonical binary form.
pub trait Encode {
    /// Appends the canonical encoding to `out`.
    fn encode_to(&self, out: &mut Vec<u8>);

    /// Exact length of the encoding in bytes (used to size buffers and check limits
    /// without encoding).
    fn encoded_len(&self) -> usize;

    /// The canonical encoding as a fresh vector.
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.encoded_len());
        self.encode_to(&mut out);
        out
    }
}

/// Values that decode from the canonical form under genesis limits.
pub trait Decode: Sized {
    /// Reads one value from `r`, leaving the reader after it.
    fn decode_from(r: &mut Reader<'_>, limits: &DecodeLimits) -> Result<Self, ChainError>;

    /// Decodes a whole buffer: exactly one value and nothing after it.
    fn decode(bytes: &[u8], limits: &DecodeLimits) -> Result<Self, ChainError> {
        let mut r = Reader::new(bytes);
        let v = Self::decode_from(&mut r, limits)?;
        r.finish()?;
        Ok(v)
    }
}

/// A bounds-checked cursor over an input buffer.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    /// Starts reading `buf` from its beginning.
    #[must_use]
    pub const fn new(buf: &'a [u8]) -> Self {
        Self { rest: buf }
    }

    /// Bytes not yet read.
    #[must_use]
    pub const fn remaining(&self) -> usize {
        self.rest.len()
    }

    /// The next `n` bytes, or `UnexpectedEnd` if fewer are left.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], ChainError> {
        let Some((head, tail)) = self.rest.split_at_checked(n) else {
            return Err(ChainError::UnexpectedEnd {
                needed: n,
                remaining: self.rest.len(),
            });
        };
        self.rest = tail;
        Ok(head)
    }

    /// The next `N` bytes as an array.
    pub fn array<const N: usize>(&mut self) -> Result<[u8; N], ChainError> {
        let s = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        Ok(out)
    }

    /// A little-endian `u32`.
    pub fn u32(&mut self) -> Result<u32, ChainError> {
        self.array().map(u32::from_le_bytes)
    }

    /// A little-endian `u64`.
    pub fn u64(&mut self) -> Result<u64, ChainError> {
        self.array().map(u64::from_le_bytes)
    }

    /// An `f32` from its little-endian bit pattern (every pattern, NaNs included, is kept
    /// bit-exact so re-encoding reproduces the input; validation rejects non-finite values).
    pub fn f32(&mut self) -> Result<f32, ChainError> {
        self.u32().map(f32::from_bits)
    }

    /// Succeeds only if every byte was consumed.
    pub fn finish(self) -> Result<(), ChainError> {
        if self.rest.is_empty() {
            Ok(())
        } else {
            Err(ChainError::TrailingBytes {
                got: self.rest.len(),
            })
        }
    }
}

/// Appends f32 values as little-endian bit patterns, without a length prefix.
pub fn put_f32_slice(out: &mut Vec<u8>, v: &[f32]) {
    out.reserve(v.len().saturating_mul(4));
    for x in v {
        out.extend_from_slice(&x.to_bits().to_le_bytes());
    }
}

/// The f32 values whose little-endian bit patterns `bytes` holds (bit-exact, NaN payloads
/// included; a trailing partial word is ignored: callers pass whole words).
#[must_use]
pub fn f32s_from_le(bytes: &[u8]) -> Vec<f32> {
    let (words, _) = bytes.as_chunks::<4>();
    words.iter().map(|w| f32::from_le_bytes(*w)).collect()
}
