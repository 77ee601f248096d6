//! Update messages: one worker's signed model change for one round.
//!
//! A worker computes `update = base_params - params_after_local_epochs` (one flat f32
//! vector in the rl crate's layout: actor then critic), signs it with a fresh ed25519
//! pseudonym, and gossips the encoded message. Blocks carry these messages.
//!
//! Hashing. The 280 KB payload is hashed exactly once per message (at signing or
//! decoding) into a [`PayloadHash`]; everything else hashes 32-byte digests:
//! - signing digest = `sha256("swarm-rl/update/v1" || chain_id || pseudonym || base ||
//!   payload_hash || samples || episodes || mean_return || success_rate || share_count ||
//!   share hashes)`; the ed25519 signature (`verify_strict` only) is over this digest,
//!   never over the payload; the shares' sha256d hashes commit to their bytes;
//! - `MsgId = sha256("swarm-rl/msgid/v1" || signing digest || signature)`. This is content
//!   addressed (changing any byte of the encoding changes the id: every field is in the
//!   digest, and the signature is hashed in) but avoids hashing the payload a second time.
//!
//! Encoding (canonical, little-endian): chain_id [32], base [32], pseudonym [32],
//! update (u32 length, then the genesis codec's payload, `crate::codec`: f32 bit patterns
//! or int8 with per-chunk scales; `payload_hash` covers those bytes), samples u64, episodes u32, mean_return f32,
//! success_rate f32, shares (u32 count, then that many 168-byte headers: the update's
//! proof-of-work weight, `crate::share`), signature [64]. Decoding checks the vector
//! length against the genesis `param_count`, the share count against the genesis cap and
//! the message size before hashing or allocating, and rejects a
//! pseudonym whose bytes are not the canonical encoding of its curve point (so one key has
//! one pseudonym, and "no pseudonym twice" cannot be dodged).

use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};
use sha2::{Digest, Sha256};

use crate::codec::{Packed, UpdateCodec, pack, unpack};
use crate::encode::{Decode, DecodeLimits, Encode, Reader};
use crate::error::ChainError;
use crate::hash::{BlockHash, ChainId, MsgId, PayloadHash};
use crate::header::{HEADER_LEN, SealedHeader};

const SIGN_TAG: &[u8] = b"swarm-rl/update/v1";
const MSGID_TAG: &[u8] = b"swarm-rl/msgid/v1";

/// Encoded size of a message without its update vector and shares: 3 x 32 + 4 (length)
/// + 8 + 3 x 4 + 4 (share count) + 64.
pub const MSG_FIXED_BYTES: usize = 32 * 3 + 4 + 8 + 4 * 3 + 4 + 64;

/// Encoded size of a message whose update has `param_count` values in `codec` and which
/// carries `shares` shares.
#[must_use]
pub const fn msg_encoded_len(codec: &UpdateCodec, param_count: usize, shares: usize) -> usize {
    MSG_FIXED_BYTES
        .saturating_add(codec.payload_len(param_count))
        .saturating_add(shares.saturating_mul(HEADER_LEN))
}

/// A pseudonym: an ed25519 public key in its 32-byte compressed form.
pub type Pseudonym = [u8; 32];

/// What the worker reports about the round that produced the update (recorded on chain:
/// the learning curve is read from blocks).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Episodes finished during the round.
    pub episodes: u32,
    /// Mean undiscounted return of those episodes.
    pub mean_return: f32,
    /// Fraction of those episodes that reached the goal, in [0, 1].
    pub success_rate: f32,
}

/// The signed fields of a message, as the caller provides them before signing (or as a test
/// builds them to forge a message).
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateParts {
    /// Which chain the update is for (the genesis hash).
    pub chain_id: ChainId,
    /// The block whose model the update was computed on.
    pub base: BlockHash,
    /// Signer's public key (fresh per round).
    pub pseudonym: Pseudonym,
    /// The model change, flat layout (actor then critic). In a message: the values its
    /// payload decodes to.
    pub update: Vec<f32>,
    /// Environment steps used to compute it.
    pub samples: u64,
    /// Round statistics.
    pub stats: UpdateStats,
    /// Proof-of-work shares for this pseudonym on `base` (the update's weight when
    /// genesis weighs by shares; empty otherwise), in ascending hash order.
    pub shares: Vec<SealedHeader>,
}

/// A complete update message. Fields are private: it is built by [`UpdateMsg::sign`],
/// [`UpdateMsg::from_parts`] or decoding, which compute the cached payload hash and id.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateMsg {
    parts: UpdateParts,
    packed: Packed,
    signature: [u8; 64],
    payload_hash: PayloadHash,
    digest: [u8; 32],
    id: MsgId,
}

/// `sha256` of the f32 values' little-endian bytes, streamed without a copy of the payload.
#[must_use]
pub fn payload_hash(update: &[f32]) -> PayloadHash {
    let mut h = Sha256::new();
    let mut buf = [0u8; 4096];
    for chunk in update.chunks(1024) {
        let mut n = 0usize;
        for (dst, x) in buf.chunks_exact_mut(4).zip(chunk) {
            dst.copy_from_slice(&x.to_bits().to_le_bytes());
            n = n.saturating_add(4);
        }
        h.update(buf.get(..n).unwrap_or_default());
    }
    PayloadHash::from_bytes(h.finalize().into())
}

fn signing_digest(p: &UpdateParts, payload: &PayloadHash) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(SIGN_TAG);
    h.update(p.chain_id.as_bytes());
    h.update(p.pseudonym);
    h.update(p.base.as_bytes());
    h.update(payload.as_bytes());
    h.update(p.samples.to_le_bytes());
    h.update(p.stats.episodes.to_le_bytes());
    h.update(p.stats.mean_return.to_bits().to_le_bytes());
    h.update(p.stats.success_rate.to_bits().to_le_bytes());
    h.update(
        u32::try_from(p.shares.len())
            .unwrap_or(u32::MAX)
            .to_le_bytes(),
    );
    for s in &p.shares {
        h.update(s.hash().as_bytes());
    }
    h.finalize().into()
}

fn msg_id(digest: &[u8; 32], signature: &[u8; 64]) -> MsgId {
    let mut h = Sha256::new();
    h.update(MSGID_TAG);
    h.update(digest);
    h.update(signature);
    MsgId::from_bytes(h.finalize().into())
}

/// True when `bytes` is the canonical compressed encoding of the point it decodes to.
fn canonical_point(bytes: &Pseudonym) -> bool {
    VerifyingKey::from_bytes(bytes)
        .map(|vk| vk.to_edwards().compress().to_bytes() == *bytes)
        .unwrap_or(false)
}

impl UpdateMsg {
    /// Signs `parts` with `key`; the pseudonym field is overwritten with `key`'s public key.
    /// The caller makes a fresh key per round (DESIGN.md §3: a new pseudonym every round).
    /// The update goes out as f32 (a chain with another codec: [`UpdateMsg::sign_with`]).
    #[must_use]
    pub fn sign(parts: UpdateParts, key: &SigningKey) -> Self {
        Self::sign_with(parts, UpdateCodec::F32, key)
    }

    /// Signs `parts` with its update encoded by `codec`: the message's [`UpdateMsg::update`]
    /// is then what the payload decodes to (for a lossy codec, not quite `parts.update`).
    #[must_use]
    pub fn sign_with(mut parts: UpdateParts, codec: UpdateCodec, key: &SigningKey) -> Self {
        parts.pseudonym = key.verifying_key().to_bytes();
        let (packed, decoded) = pack(codec, &parts.base, std::mem::take(&mut parts.update));
        parts.update = decoded;
        let payload_hash = packed.hash(&parts.update);
        let digest = signing_digest(&parts, &payload_hash);
        let signature = key.sign(&digest).to_bytes();
        Self::assemble(parts, packed, signature, payload_hash)
    }

    /// Builds an f32 message from parts and a signature without checking the signature
    /// (tests and tools use it to build invalid messages; validation checks it).
    #[must_use]
    pub fn from_parts(parts: UpdateParts, signature: [u8; 64]) -> Self {
        let payload_hash = payload_hash(&parts.update);
        Self::assemble(parts, Packed::F32, signature, payload_hash)
    }

    fn assemble(
        parts: UpdateParts,
        packed: Packed,
        signature: [u8; 64],
        payload_hash: PayloadHash,
    ) -> Self {
        let digest = signing_digest(&parts, &payload_hash);
        let id = msg_id(&digest, &signature);
        Self {
            parts,
            packed,
            signature,
            payload_hash,
            digest,
            id,
        }
    }

    /// Checks the signature with ed25519 `verify_strict` over the signing digest.
    pub fn verify_signature(&self) -> Result<(), ChainError> {
        let bad = || ChainError::BadSignature { id: self.id };
        let vk = VerifyingKey::from_bytes(&self.parts.pseudonym).map_err(|_| bad())?;
        let sig = Signature::from_bytes(&self.signature);
        vk.verify_strict(&self.digest, &sig).map_err(|_| bad())
    }

    /// The content address.
    #[must_use]
    pub const fn id(&self) -> MsgId {
        self.id
    }

    /// The chain the message is for.
    #[must_use]
    pub const fn chain_id(&self) -> ChainId {
        self.parts.chain_id
    }

    /// The block whose model the update was computed on.
    #[must_use]
    pub const fn base(&self) -> BlockHash {
        self.parts.base
    }

    /// The signer's public key.
    #[must_use]
    pub const fn pseudonym(&self) -> &Pseudonym {
        &self.parts.pseudonym
    }

    /// The model change (flat layout), as decoded from the payload.
    #[must_use]
    pub fn update(&self) -> &[f32] {
        &self.parts.update
    }

    /// The codec the payload is in.
    #[must_use]
    pub fn codec(&self) -> UpdateCodec {
        self.packed.codec()
    }

    /// Environment steps used.
    #[must_use]
    pub const fn samples(&self) -> u64 {
        self.parts.samples
    }

    /// Round statistics.
    #[must_use]
    pub const fn stats(&self) -> UpdateStats {
        self.parts.stats
    }

    /// The proof-of-work shares (ascending hash order in a valid message).
    #[must_use]
    pub fn shares(&self) -> &[SealedHeader] {
        &self.parts.shares
    }

    /// The 64-byte signature.
    #[must_use]
    pub const fn signature(&self) -> &[u8; 64] {
        &self.signature
    }

    /// `sha256` of the update payload.
    #[must_use]
    pub const fn payload_hash(&self) -> PayloadHash {
        self.payload_hash
    }

    /// The 32-byte digest the signature is over.
    #[must_use]
    pub const fn signing_digest(&self) -> &[u8; 32] {
        &self.digest
    }

    /// The signed fields.
    #[must_use]
    pub const fn parts(&self) -> &UpdateParts {
        &self.parts
    }

    /// Gives the fields back (to edit and re-sign, or to reuse the vector).
    #[must_use]
    pub fn into_parts(self) -> (UpdateParts, [u8; 64]) {
        (self.parts, self.signature)
    }
}

impl Encode for UpdateMsg {
    fn encode_to(&self, out: &mut Vec<u8>) {
        let p = &self.parts;
        out.reserve(self.encoded_len());
        out.extend_from_slice(p.chain_id.as_bytes());
        out.extend_from_slice(p.base.as_bytes());
        out.extend_from_slice(&p.pseudonym);
        let n = u32::try_from(p.update.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&n.to_le_bytes());
        self.packed.write(&p.update, out);
        out.extend_from_slice(&p.samples.to_le_bytes());
        out.extend_from_slice(&p.stats.episodes.to_le_bytes());
        out.extend_from_slice(&p.stats.mean_return.to_bits().to_le_bytes());
        out.extend_from_slice(&p.stats.success_rate.to_bits().to_le_bytes());
        let count = u32::try_from(p.shares.len()).unwrap_or(u32::MAX);
        out.extend_from_slice(&count.to_le_bytes());
        for s in &p.shares {
            out.extend_from_slice(&s.to_bytes());
        }
        out.extend_from_slice(&self.signature);
    }

    fn encoded_len(&self) -> usize {
        msg_encoded_len(
            &self.packed.codec(),
            self.parts.update.len(),
            self.parts.shares.len(),
        )
    }
}

impl Decode for UpdateMsg {
    fn decode_from(r: &mut Reader<'_>, limits: &DecodeLimits) -> Result<Self, ChainError> {
        let size = msg_encoded_len(
            &limits.codec,
            usize::try_from(limits.param_count).unwrap_or(usize::MAX),
            0,
        );
        let max = usize::try_from(limits.max_msg_bytes).unwrap_or(usize::MAX);
        if size > max {
            return Err(ChainError::MsgTooLarge {
                got: size as u64,
                max: u64::from(limits.max_msg_bytes),
            });
        }
        let chain_id = ChainId::from_bytes(r.array()?);
        let base = BlockHash::from_bytes(r.array()?);
        let pseudonym: Pseudonym = r.array()?;
        if !canonical_point(&pseudonym) {
            return Err(ChainError::NonCanonicalPseudonym {
                pseudonym: hex::encode(pseudonym),
            });
        }
        // Length first, then the payload hash straight from the input bytes (no re-encode).
        let n = r.u32()?;
        if n != limits.param_count {
            return Err(ChainError::EncodedUpdateLength {
                got: n,
                expected: limits.param_count,
            });
        }
        let payload_len = limits
            .codec
            .payload_len(usize::try_from(n).unwrap_or(usize::MAX));
        let payload_bytes = r.take(payload_len)?;
        let payload_hash = PayloadHash::from_bytes(Sha256::digest(payload_bytes).into());
        let (packed, update) = unpack(
            limits.codec,
            usize::try_from(n).unwrap_or(usize::MAX),
            &base,
            payload_bytes,
        )?;
        let samples = r.u64()?;
        let stats = UpdateStats {
            episodes: r.u32()?,
            mean_return: r.f32()?,
            success_rate: r.f32()?,
        };
        let count = r.u32()?;
        if count > limits.max_shares {
            return Err(ChainError::EncodedTooManyShares {
                got: count,
                max: limits.max_shares,
            });
        }
        let shares = (0..count)
            .map(|_| SealedHeader::from_bytes(r.take(HEADER_LEN)?))
            .collect::<Result<Vec<_>, _>>()?;
        let signature: [u8; 64] = r.array()?;
        let parts = UpdateParts {
            chain_id,
            base,
            pseudonym,
            update,
            samples,
            stats,
            shares,
        };
        Ok(Self::assemble(parts, packed, signature, payload_hash))
    }

    fn decode(bytes: &[u8], limits: &DecodeLimits) -> Result<Self, ChainError> {
        if bytes.len() > usize::try_from(limits.max_msg_bytes).unwrap_or(usize::MAX) {
            return Err(ChainError::MsgTooLarge {
                got: bytes.len() as u64,
                max: u64::from(limits.max_msg_bytes),
            });
        }
        let mut r = Reader::new(bytes);
        let v = Self::decode_from(&mut r, limits)?;
        r.finish()?;
        Ok(v)
    }
}
