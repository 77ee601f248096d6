//! Update codecs: how an update's vector travels, is hashed and is read back.
//!
//! Sits between the worker's f32 update and everything downstream of decoding. Genesis
//! picks one codec for the whole chain; the signed `payload_hash` is over the codec's own
//! payload bytes, and every consumer (norm checks, aggregation, state) reads the decoded
//! f32 vector, so the state rule never sees the wire form. Decoding is part of consensus:
//! one IEEE multiply per value (`f32(q) * scale`), so every machine reads the same bits.
//!
//! - `f32`: `n` little-endian bit patterns (4 bytes a value).
//! - `int8 { chunk: L }`: `ceil(n / L)` f32 scales, then `n` signed bytes; value `j` is
//!   `f32(q_j) * scale[j / L]`. About a quarter of f32's bytes. Each scale is finite and
//!   not negative, each `q_j` in `-127..=127` (so a chunk's range is symmetric and
//!   `-128` never needs a meaning). The worker's quantiser (`pack`) rounds to nearest,
//!   ties to even, against `scale = max|x| / 127`; other quantisers are valid too, since
//!   only decoding is a rule.
//! - `top_k { k, chunk: L }`: `k` u32 indices, strictly ascending and below `n`, then the
//!   `k` kept values as int8 (`ceil(k / L)` scales, `k` bytes); every other value is
//!   +0.0. The worker keeps the `k` largest magnitudes; what it leaves out stays in its
//!   local model and goes out with its next update (error feedback, `swarm-worker`'s
//!   `LocalModel::sent`), the recipe of deep gradient compression.
//! - `rand_k { k, chunk: L }`: the `k` values of the base block's mask, as int8
//!   (`ceil(k / L)` scales, `k` bytes); every other value is +0.0. No indices travel:
//!   with `o = u64_le(base[0..8]) mod n`, value `j` is kept iff `p = (j + o) mod n` has
//!   `floor((p + 1) k / n) > floor(p k / n)`, exactly `k` values evenly spread and rotated
//!   by the base. Every update on one base shares its mask, so a coordinate-wise rule
//!   (median, trimmed mean) sees all of a block's updates on each kept value; top-k's
//!   supports differ per worker, and a median of three vectors that are each zero where
//!   the other two are not is zero. The random mask of structured updates (Konečný et
//!   al. 2016) with error feedback (rand-k with memory, Stich et al. 2018).

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::encode::{f32s_from_le, put_f32_slice};
use crate::error::ChainError;
use crate::hash::{BlockHash, PayloadHash};

/// Largest `int8` chunk genesis may choose (one scale per 2^20 values is already less than
/// a byte per million).
pub const MAX_INT8_CHUNK: u32 = 1 << 20;

/// The chain's update codec (genesis `codec`; absent means `f32`).
///
/// JSON: `{"kind":"f32"}`, `{"kind":"int8","chunk":1024}`,
/// `{"kind":"top_k","k":2816,"chunk":1024}`, `{"kind":"rand_k","k":14300,"chunk":1024}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum UpdateCodec {
    /// Raw f32 bit patterns.
    #[default]
    F32,
    /// Signed bytes with one f32 scale per `chunk` values.
    Int8 {
        /// Values per scale, `1..=MAX_INT8_CHUNK`.
        chunk: u32,
    },
    /// The `k` largest values, by index, as int8 with one scale per `chunk` of them.
    TopK {
        /// Values kept, `1..=param_count`.
        k: u32,
        /// Kept values per scale, `1..=MAX_INT8_CHUNK`.
        chunk: u32,
    },
    /// The `k` values of the base's shared mask ([`rand_k_mask`]) as int8 with one scale
    /// per `chunk` of them.
    RandK {
        /// Values kept, `1..=param_count`.
        k: u32,
        /// Kept values per scale, `1..=MAX_INT8_CHUNK`.
        chunk: u32,
    },
}

impl UpdateCodec {
    /// True for the default (left out of the canonical genesis JSON, so a genesis without
    /// `codec` keeps its chain id).
    #[must_use]
    pub fn is_f32(&self) -> bool {
        *self == Self::F32
    }

    /// Payload bytes of an `n`-value vector (saturating: only compared with limits).
    #[must_use]
    pub const fn payload_len(&self, n: usize) -> usize {
        match self {
            Self::F32 => n.saturating_mul(4),
            Self::Int8 { chunk } => scale_count(n, *chunk).saturating_mul(4).saturating_add(n),
            Self::TopK { k, chunk } => {
                let k = *k as usize;
                k.saturating_mul(5)
                    .saturating_add(scale_count(k, *chunk).saturating_mul(4))
            }
            // The int8 payload of the k kept values.
            Self::RandK { k, chunk } => Self::Int8 { chunk: *chunk }.payload_len(*k as usize),
        }
    }

    /// Range check of the genesis field.
    ///
    /// # Errors
    /// `GenesisField` for a chunk outside `1..=MAX_INT8_CHUNK` or a top-k or rand-k `k`
    /// outside `1..=param_count`.
    pub fn check(&self, param_count: u32) -> Result<(), ChainError> {
        let chunk_ok = |chunk: u32| {
            if (1..=MAX_INT8_CHUNK).contains(&chunk) {
                Ok(())
            } else {
                Err(ChainError::GenesisField {
                    field: "codec.chunk",
                    got: chunk.to_string(),
                    expected: format!("1..={MAX_INT8_CHUNK}"),
                })
            }
        };
        match *self {
            Self::F32 => Ok(()),
            Self::Int8 { chunk } => chunk_ok(chunk),
            Self::TopK { k, chunk } | Self::RandK { k, chunk } => {
                if !(1..=param_count).contains(&k) {
                    return Err(ChainError::GenesisField {
                        field: "codec.k",
                        got: k.to_string(),
                        expected: format!("1..={param_count} (model.param_count)"),
                    });
                }
                chunk_ok(chunk)
            }
        }
    }
}

impl std::fmt::Display for UpdateCodec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::F32 => write!(f, "f32"),
            Self::Int8 { chunk } => write!(f, "int8/{chunk}"),
            Self::TopK { k, chunk } => write!(f, "top_k/{k}/int8/{chunk}"),
            Self::RandK { k, chunk } => write!(f, "rand_k/{k}/int8/{chunk}"),
        }
    }
}

/// `ceil(n / chunk)` (0 for a zero chunk, which genesis refuses).
const fn scale_count(n: usize, chunk: u32) -> usize {
    if chunk == 0 {
        0
    } else {
        n.div_ceil(chunk as usize)
    }
}

/// An update's wire form beside its decoded values: what `encode` writes and
/// `payload_hash` covers.
#[derive(Debug, Clone, PartialEq)]
pub enum Packed {
    /// The decoded values are the payload.
    F32,
    /// Quantised values and their scales.
    Int8 {
        /// Values per scale.
        chunk: u32,
        /// One per chunk.
        scales: Vec<f32>,
        /// One per value.
        q: Vec<i8>,
    },
    /// Kept indices, their scales and quantised values.
    TopK {
        /// Kept values per scale.
        chunk: u32,
        /// Ascending.
        idx: Vec<u32>,
        /// One per chunk of kept values.
        scales: Vec<f32>,
        /// One per kept value.
        q: Vec<i8>,
    },
    /// The base mask's values: their scales and quantised values (the indices are the
    /// mask's).
    RandK {
        /// Kept values per scale.
        chunk: u32,
        /// One per chunk of kept values.
        scales: Vec<f32>,
        /// One per kept value, in ascending index order.
        q: Vec<i8>,
    },
}

impl Packed {
    /// The codec this form belongs to.
    #[must_use]
    pub fn codec(&self) -> UpdateCodec {
        match self {
            Self::F32 => UpdateCodec::F32,
            Self::Int8 { chunk, .. } => UpdateCodec::Int8 { chunk: *chunk },
            Self::TopK { chunk, idx, .. } => UpdateCodec::TopK {
                k: u32::try_from(idx.len()).unwrap_or(u32::MAX),
                chunk: *chunk,
            },
            Self::RandK { chunk, q, .. } => UpdateCodec::RandK {
                k: u32::try_from(q.len()).unwrap_or(u32::MAX),
                chunk: *chunk,
            },
        }
    }

    /// Appends the payload bytes (`values` are the decoded values, used by `F32`).
    pub fn write(&self, values: &[f32], out: &mut Vec<u8>) {
        match self {
            Self::F32 => put_f32_slice(out, values),
            Self::Int8 { scales, q, .. } | Self::RandK { scales, q, .. } => {
                write_int8(scales, q, out);
            }
            Self::TopK { idx, scales, q, .. } => {
                for i in idx {
                    out.extend_from_slice(&i.to_le_bytes());
                }
                write_int8(scales, q, out);
            }
        }
    }

    /// `sha256` of the payload bytes, streamed without a copy of an f32 payload.
    #[must_use]
    pub fn hash(&self, values: &[f32]) -> PayloadHash {
        match self {
            Self::F32 => crate::update::payload_hash(values),
            Self::Int8 { .. } | Self::TopK { .. } | Self::RandK { .. } => {
                let mut bytes = Vec::new();
                self.write(values, &mut bytes);
                PayloadHash::from_bytes(Sha256::digest(&bytes).into())
            }
        }
    }
}

/// Encodes `values`, an update on `base`, with `codec`: the wire form and the values a
/// decoder reads back (for `f32` the values themselves).
#[must_use]
pub fn pack(codec: UpdateCodec, base: &BlockHash, values: Vec<f32>) -> (Packed, Vec<f32>) {
    match codec {
        UpdateCodec::F32 => (Packed::F32, values),
        UpdateCodec::Int8 { chunk } => {
            let (scales, q) = quantise_all(&values, chunk);
            let decoded = dequantise(chunk, &scales, &q);
            (Packed::Int8 { chunk, scales, q }, decoded)
        }
        UpdateCodec::TopK { k, chunk } => {
            let idx = largest(&values, usize::try_from(k).unwrap_or(usize::MAX));
            let (scales, q, decoded) = quantise_kept(&values, &idx, chunk);
            (
                Packed::TopK {
                    chunk,
                    idx,
                    scales,
                    q,
                },
                decoded,
            )
        }
        UpdateCodec::RandK { k, chunk } => {
            let idx = rand_k_mask(base, values.len(), usize::try_from(k).unwrap_or(usize::MAX));
            let (scales, q, decoded) = quantise_kept(&values, &idx, chunk);
            (Packed::RandK { chunk, scales, q }, decoded)
        }
    }
}

/// The values at `idx` quantised as int8 (`chunk` at a time) and what they decode to,
/// scattered back into an `n`-vector of +0.0 (the sparse codecs' wire form and reading).
fn quantise_kept(values: &[f32], idx: &[u32], chunk: u32) -> (Vec<f32>, Vec<i8>, Vec<f32>) {
    let kept: Vec<f32> = idx
        .iter()
        .map(|&i| values.get(i as usize).copied().unwrap_or(0.0))
        .collect();
    let (scales, q) = quantise_all(&kept, chunk);
    let decoded = scatter(values.len(), idx, &dequantise(chunk, &scales, &q));
    (scales, q, decoded)
}

/// The ascending indices `rand_k` keeps of an `n`-value update on `base`: with
/// `o = u64_le(base[0..8]) mod n`, `j` is kept iff `p = (j + o) mod n` has
/// `floor((p + 1) k / n) > floor(p k / n)`. Exactly `min(k, n)` indices, about `n / k`
/// apart, so every value is kept with the same chance `k / n` on a random base.
#[must_use]
pub fn rand_k_mask(base: &BlockHash, n: usize, k: usize) -> Vec<u32> {
    let (Ok(n64), Ok(k64)) = (u64::try_from(n), u64::try_from(k.min(n))) else {
        return Vec::new();
    };
    let Some(o) = base
        .as_bytes()
        .first_chunk::<8>()
        .and_then(|b| u64::from_le_bytes(*b).checked_rem(n64))
    else {
        return Vec::new();
    };
    // The kept p are those with p k < m n <= (p + 1) k for an m in 1..=k, that is
    // p = floor((m n - 1) / k), ascending in m; j = p - o for p >= o, p + n - o below o.
    // n, k < 2^32 (`n` is a u32 on the wire), so m n < 2^64.
    let kept: Vec<u64> = (1..=k64)
        .map(|m| {
            m.saturating_mul(n64)
                .saturating_sub(1)
                .checked_div(k64)
                .unwrap_or(0)
        })
        .collect();
    let split = kept.partition_point(|&p| p < o);
    let (low, high) = kept.split_at(split);
    high.iter()
        .map(|&p| p.saturating_sub(o))
        .chain(low.iter().map(|&p| p.saturating_add(n64).saturating_sub(o)))
        .map(|j| u32::try_from(j).unwrap_or(u32::MAX))
        .collect()
}

/// The indices of the `k` largest magnitudes, ascending (ties: the lower index).
fn largest(values: &[f32], k: usize) -> Vec<u32> {
    let mut order: Vec<u32> = (0..values.len())
        .map(|i| u32::try_from(i).unwrap_or(u32::MAX))
        .collect();
    let mag = |i: &u32| values.get(*i as usize).map_or(0.0, |x| x.abs());
    let by_size = |a: &u32, b: &u32| mag(b).total_cmp(&mag(a)).then(a.cmp(b));
    let k = k.min(order.len());
    if k > 0 && k < order.len() {
        order.select_nth_unstable_by(k.saturating_sub(1), by_size);
    }
    order.truncate(k);
    order.sort_unstable();
    order
}

/// Per-chunk scales (`max|x| / 127`, 0 for an all-zero or non-finite chunk) and the
/// values rounded to them.
fn quantise_all(values: &[f32], chunk: u32) -> (Vec<f32>, Vec<i8>) {
    let step = usize::try_from(chunk).unwrap_or(usize::MAX).max(1);
    let mut scales = Vec::with_capacity(scale_count(values.len(), chunk));
    let mut q = Vec::with_capacity(values.len());
    for part in values.chunks(step) {
        let max = part.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        let scale = if max.is_finite() && max > 0.0 {
            max / 127.0
        } else {
            0.0
        };
        scales.push(scale);
        q.extend(part.iter().map(|&x| quantise(x, scale)));
    }
    (scales, q)
}

/// Nearest of `-127..=127` to `x / scale` (0 for a zero scale or a non-finite ratio).
fn quantise(x: f32, scale: f32) -> i8 {
    let r = (x / scale).round_ties_even();
    if r.is_finite() {
        // Clamped to the i8 range first, so the cast is exact.
        #[allow(clippy::cast_possible_truncation)]
        let v = r.clamp(-127.0, 127.0) as i8;
        v
    } else {
        0
    }
}

/// `f32(q_j) * scales[j / chunk]`, the consensus reading.
fn dequantise(chunk: u32, scales: &[f32], q: &[i8]) -> Vec<f32> {
    let step = usize::try_from(chunk).unwrap_or(usize::MAX).max(1);
    q.chunks(step)
        .zip(scales)
        .flat_map(|(part, &s)| part.iter().map(move |&v| f32::from(v) * s))
        .collect()
}

/// An `n`-vector of +0.0 with `kept[i]` at `idx[i]`.
fn scatter(n: usize, idx: &[u32], kept: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; n];
    for (&i, &x) in idx.iter().zip(kept) {
        if let Some(slot) = out.get_mut(i as usize) {
            *slot = x;
        }
    }
    out
}

/// Reads the payload of an `n`-value vector on `base` (`bytes` is exactly
/// `codec.payload_len(n)` long: the caller took that many).
///
/// # Errors
/// `EncodedScale` for a scale that is negative (sign bit set), infinite or NaN;
/// `EncodedQuant` for a byte of value -128; `EncodedIndex` for a top-k index not above
/// the previous one or not below `n`.
pub fn unpack(
    codec: UpdateCodec,
    n: usize,
    base: &BlockHash,
    bytes: &[u8],
) -> Result<(Packed, Vec<f32>), ChainError> {
    match codec {
        UpdateCodec::F32 => Ok((Packed::F32, f32s_from_le(bytes))),
        UpdateCodec::Int8 { chunk } => {
            let (scales, q) = read_int8(bytes, scale_count(n, chunk))?;
            let decoded = dequantise(chunk, &scales, &q);
            Ok((Packed::Int8 { chunk, scales, q }, decoded))
        }
        UpdateCodec::TopK { k, chunk } => {
            let k = usize::try_from(k).unwrap_or(usize::MAX);
            let (idx_bytes, rest) = bytes.split_at(k.saturating_mul(4).min(bytes.len()));
            let (words, _) = idx_bytes.as_chunks::<4>();
            let idx: Vec<u32> = words.iter().map(|c| u32::from_le_bytes(*c)).collect();
            let mut floor = 0u64;
            for (position, &i) in idx.iter().enumerate() {
                if u64::from(i) < floor || usize::try_from(i).map_or(true, |i| i >= n) {
                    return Err(ChainError::EncodedIndex {
                        position: position as u64,
                        index: i,
                    });
                }
                floor = u64::from(i).saturating_add(1);
            }
            let (scales, q) = read_int8(rest, scale_count(k, chunk))?;
            let decoded = scatter(n, &idx, &dequantise(chunk, &scales, &q));
            Ok((
                Packed::TopK {
                    chunk,
                    idx,
                    scales,
                    q,
                },
                decoded,
            ))
        }
        UpdateCodec::RandK { k, chunk } => {
            let k = usize::try_from(k).unwrap_or(usize::MAX);
            let (scales, q) = read_int8(bytes, scale_count(k, chunk))?;
            let idx = rand_k_mask(base, n, k);
            let decoded = scatter(n, &idx, &dequantise(chunk, &scales, &q));
            Ok((Packed::RandK { chunk, scales, q }, decoded))
        }
    }
}

/// The int8 payload [`read_int8`] reads: the scales, then one byte per value.
fn write_int8(scales: &[f32], q: &[i8], out: &mut Vec<u8>) {
    put_f32_slice(out, scales);
    out.extend(q.iter().map(|x| x.to_le_bytes()[0]));
}

/// `count` scales, then one signed byte per remaining byte, each checked.
fn read_int8(bytes: &[u8], count: usize) -> Result<(Vec<f32>, Vec<i8>), ChainError> {
    let (scale_bytes, q_bytes) = bytes.split_at(count.saturating_mul(4).min(bytes.len()));
    let scales = f32s_from_le(scale_bytes);
    if let Some((chunk, s)) = scales
        .iter()
        .enumerate()
        .find(|(_, s)| !s.is_finite() || s.is_sign_negative())
    {
        return Err(ChainError::EncodedScale {
            chunk: chunk as u64,
            bits: s.to_bits(),
        });
    }
    let q: Vec<i8> = q_bytes.iter().map(|b| i8::from_le_bytes([*b])).collect();
    if let Some(index) = q.iter().position(|&v| v == i8::MIN) {
        return Err(ChainError::EncodedQuant {
            index: index as u64,
        });
    }
    Ok((scales, q))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A base for codecs that do not read it.
    const Z: BlockHash = BlockHash::from_bytes([0; 32]);

    #[test]
    fn payload_len_counts_one_scale_per_started_chunk() {
        let c = UpdateCodec::Int8 { chunk: 4 };
        assert_eq!(c.payload_len(0), 0);
        assert_eq!(c.payload_len(1), 5);
        assert_eq!(c.payload_len(4), 8);
        assert_eq!(c.payload_len(5), 13);
        assert_eq!(UpdateCodec::F32.payload_len(5), 20);
        let t = UpdateCodec::TopK { k: 5, chunk: 4 };
        assert_eq!(t.payload_len(1000), 5 * 4 + 2 * 4 + 5);
    }

    #[test]
    fn top_k_keeps_the_largest_and_reads_back_through_its_bytes() {
        let values = vec![0.1, -3.0, 0.0, 2.0, -0.5, 2.0, 0.2];
        let codec = UpdateCodec::TopK { k: 3, chunk: 2 };
        let (packed, decoded) = pack(codec, &Z, values.clone());
        let Packed::TopK { idx, .. } = &packed else {
            panic!("top-k form expected");
        };
        // |-3.0| first, then the two 2.0s.
        assert_eq!(idx, &[1, 3, 5]);
        assert_eq!(packed.codec(), codec);
        let mut bytes = Vec::new();
        packed.write(&decoded, &mut bytes);
        assert_eq!(bytes.len(), codec.payload_len(values.len()));
        let (again, read) = unpack(codec, values.len(), &Z, &bytes).unwrap();
        assert_eq!(again, packed);
        assert_eq!(read, decoded);
        assert_eq!(decoded[0].to_bits(), 0);
        assert_eq!(decoded[1], -3.0);
        assert!((decoded[3] - 2.0).abs() < 0.01);
        // Indices out of order, repeated, or past n.
        for (bad, position) in [([3u32, 1, 5], 1), ([1, 1, 5], 1), ([1, 3, 7], 2)] {
            let mut b = bytes.clone();
            for (j, i) in bad.iter().enumerate() {
                b[4 * j..4 * j + 4].copy_from_slice(&i.to_le_bytes());
            }
            assert!(
                matches!(
                    unpack(codec, values.len(), &Z, &b),
                    Err(ChainError::EncodedIndex { position: p, .. }) if p == position
                ),
                "{bad:?}"
            );
        }
    }

    /// The mask by its definition, one value at a time.
    #[allow(clippy::arithmetic_side_effects)]
    fn mask_by_definition(base: &BlockHash, n: u64, k: u64) -> Vec<u32> {
        let o = u64::from_le_bytes(base.as_bytes()[..8].try_into().unwrap()) % n;
        (0..n)
            .filter(|j| {
                let p = (j + o) % n;
                (p + 1) * k / n > p * k / n
            })
            .map(|j| j as u32)
            .collect()
    }

    #[test]
    fn rand_k_mask_matches_its_definition_and_keeps_exactly_k() {
        for (seed, n, k) in [
            (1u8, 10u64, 3u64),
            (2, 10, 10),
            (3, 7, 1),
            (4, 72_714, 14_300),
            (5, 1000, 999),
        ] {
            for shift in 0..4u8 {
                let base = BlockHash::from_bytes(Sha256::digest([seed, shift]).into());
                let mask = rand_k_mask(&base, n as usize, k as usize);
                assert_eq!(mask, mask_by_definition(&base, n, k), "n {n} k {k}");
                assert_eq!(mask.len() as u64, k);
                assert!(mask.windows(2).all(|w| w[0] < w[1]));
            }
        }
        // Every value is kept over the rotations: the mask moves with the base.
        let n = 100usize;
        let mut seen = vec![false; n];
        for b in 0..200u8 {
            let base = BlockHash::from_bytes(Sha256::digest([b]).into());
            for i in rand_k_mask(&base, n, 20) {
                seen[i as usize] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn rand_k_shares_one_mask_per_base_and_reads_back_through_its_bytes() {
        let n = 1000;
        let values: Vec<f32> = (0..n)
            .map(|i| ((i * 7919) % 211) as f32 * 0.01 - 1.0)
            .collect();
        let codec = UpdateCodec::RandK { k: 100, chunk: 32 };
        let base = BlockHash::from_bytes([7; 32]);
        let (packed, decoded) = pack(codec, &base, values.clone());
        assert_eq!(packed.codec(), codec);
        let mut bytes = Vec::new();
        packed.write(&decoded, &mut bytes);
        assert_eq!(bytes.len(), codec.payload_len(n));
        let (again, read) = unpack(codec, n, &base, &bytes).unwrap();
        assert_eq!(again, packed);
        assert_eq!(
            read.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            decoded.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        let mask = rand_k_mask(&base, n, 100);
        for (j, (&x, &y)) in values.iter().zip(&decoded).enumerate() {
            if mask.binary_search(&(j as u32)).is_ok() {
                assert!((x - y).abs() <= 0.01, "value {j}: {x} vs {y}");
            } else {
                assert_eq!(y.to_bits(), 0, "value {j} is off the mask");
            }
        }
        // Another worker's update on the same base is nonzero on the same values only.
        let other: Vec<f32> = values.iter().map(|x| -x).collect();
        let (_, theirs) = pack(codec, &base, other);
        assert!(
            decoded
                .iter()
                .zip(&theirs)
                .all(|(a, b)| (*a == 0.0) == (*b == 0.0))
        );
        // The same bytes on another base decode elsewhere.
        let (_, elsewhere) = unpack(codec, n, &BlockHash::from_bytes([8; 32]), &bytes).unwrap();
        assert_ne!(elsewhere, read);
        // Bad scale and -128 as for int8.
        let mut b = bytes.clone();
        b[0..4].copy_from_slice(&(-1.0f32).to_le_bytes());
        assert!(matches!(
            unpack(codec, n, &base, &b),
            Err(ChainError::EncodedScale { chunk: 0, .. })
        ));
        let mut b = bytes.clone();
        let last = b.len() - 1;
        b[last] = 0x80;
        assert!(matches!(
            unpack(codec, n, &base, &b),
            Err(ChainError::EncodedQuant { index: 99 })
        ));
    }

    #[test]
    fn int8_roundtrips_through_its_bytes_and_stays_within_half_a_step() {
        let values: Vec<f32> = (0..1000)
            .map(|i| ((i * 7919) % 211) as f32 * 0.013 - 1.3)
            .collect();
        let codec = UpdateCodec::Int8 { chunk: 64 };
        let (packed, decoded) = pack(codec, &Z, values.clone());
        let mut bytes = Vec::new();
        packed.write(&decoded, &mut bytes);
        assert_eq!(bytes.len(), codec.payload_len(values.len()));
        let (again, read) = unpack(codec, values.len(), &Z, &bytes).unwrap();
        assert_eq!(again, packed);
        assert_eq!(
            read.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            decoded.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        let Packed::Int8 { scales, .. } = &packed else {
            panic!("int8 form expected");
        };
        for (j, (x, y)) in values.iter().zip(&decoded).enumerate() {
            let s = scales[j / 64];
            assert!((x - y).abs() <= 0.5 * s * 1.0001, "value {j}: {x} vs {y}");
        }
    }

    #[test]
    fn int8_zero_chunk_has_zero_scale_and_reads_back_as_positive_zeros() {
        let (packed, decoded) = pack(
            UpdateCodec::Int8 { chunk: 2 },
            &Z,
            vec![0.0, -0.0, 1.0, -2.0],
        );
        let Packed::Int8 { scales, q, .. } = &packed else {
            panic!("int8 form expected");
        };
        assert_eq!(scales[0].to_bits(), 0);
        assert_eq!(q, &[0, 0, 64, -127]);
        assert_eq!(decoded[0].to_bits(), 0);
        assert_eq!(decoded[1].to_bits(), 0);
        assert_eq!(decoded[3], -2.0);
    }

    #[test]
    fn int8_decoding_refuses_bad_scales_and_minus_128() {
        let codec = UpdateCodec::Int8 { chunk: 2 };
        let good = |scale: f32, q: [u8; 2]| {
            let mut b = scale.to_bits().to_le_bytes().to_vec();
            b.extend_from_slice(&q);
            b
        };
        assert!(unpack(codec, 2, &Z, &good(0.5, [1, 0xff])).is_ok());
        for s in [-0.0f32, -1.0, f32::INFINITY, f32::NAN] {
            assert!(
                matches!(
                    unpack(codec, 2, &Z, &good(s, [1, 1])),
                    Err(ChainError::EncodedScale { chunk: 0, .. })
                ),
                "scale {s}"
            );
        }
        assert!(matches!(
            unpack(codec, 2, &Z, &good(0.5, [1, 0x80])),
            Err(ChainError::EncodedQuant { index: 1 })
        ));
    }

    #[test]
    fn codec_json_is_tagged_and_refuses_unknown_fields() {
        let c: UpdateCodec = serde_json::from_str(r#"{"kind":"int8","chunk":1024}"#).unwrap();
        assert_eq!(c, UpdateCodec::Int8 { chunk: 1024 });
        assert_eq!(
            serde_json::to_string(&c).unwrap(),
            r#"{"kind":"int8","chunk":1024}"#
        );
        assert!(serde_json::from_str::<UpdateCodec>(r#"{"kind":"int8","chunk":1,"x":2}"#).is_err());
        assert!(UpdateCodec::Int8 { chunk: 0 }.check(10).is_err());
        assert!(
            UpdateCodec::Int8 {
                chunk: MAX_INT8_CHUNK + 1
            }
            .check(10)
            .is_err()
        );
        assert!(UpdateCodec::TopK { k: 10, chunk: 4 }.check(10).is_ok());
        assert!(UpdateCodec::TopK { k: 11, chunk: 4 }.check(10).is_err());
        assert!(UpdateCodec::TopK { k: 0, chunk: 4 }.check(10).is_err());
    }
}
