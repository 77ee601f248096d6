//! Block header: the 168-byte record that proof of work seals and that names a block.
//!
//! Layout (little-endian, fixed width; `swarm_consensus` hashes it as bytes):
//!
//! | offset | field          | type          |
//! |-------:|----------------|---------------|
//! |      0 | version        | u32           |
//! |      4 | height         | u64           |
//! |     12 | parent         | [u8; 32]      |
//! |     44 | timestamp_ms   | u64           |
//! |     52 | target         | u32 (compact) |
//! |     56 | msgs_root      | [u8; 32]      |
//! |     88 | model_root     | [u8; 32]      |
//! |    120 | update_count   | u32           |
//! |    124 | body_bytes     | u32           |
//! |    128 | miner          | [u8; 32]      |
//! |    160 | nonce          | u64           |
//!
//! The last 64-byte SHA-256 chunk (bytes 128..168) holds only the miner and the nonce, so
//! the miner hashes bytes 0..128 once per template and reuses that midstate for every
//! nonce. `body_bytes` is the encoded body's length: a receiver can check size limits from
//! the header alone, before fetching or decoding a body. `miner` names who hashed the
//! header: a header that misses its block target but meets the easier share target is a
//! *share* that weighs the update signed by that key (`crate::share`), so every hash a
//! node tries counts for its block search and for its updates' weight at once.

use crate::encode::Reader;
use crate::error::ChainError;

use crate::hash::{BlockHash, ModelRoot, MsgsRoot, sha256d};

/// Encoded header length in bytes, and the nonce's offset in it (the proof-of-work crate's
/// constants: it hashes exactly this layout).
pub use swarm_consensus::{CompactTarget, HEADER_LEN, NONCE_OFFSET};

const _: () = assert!(HEADER_LEN == 168 && NONCE_OFFSET == 160);
/// The only header version this code accepts.
pub const HEADER_VERSION: u32 = 1;

/// An unsealed header: plain data, freely editable (a template while mining).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Format version; must be [`HEADER_VERSION`].
    pub version: u32,
    /// Number of blocks before this one (genesis is 0).
    pub height: u64,
    /// Hash of the parent block ([`BlockHash::ZERO`] for genesis).
    pub parent: BlockHash,
    /// Block time, milliseconds since the Unix epoch.
    pub timestamp_ms: u64,
    /// Proof-of-work target in compact (Bitcoin nBits) form.
    pub target: CompactTarget,
    /// Merkle root of the body's MsgIds (for genesis: hash of the canonical config).
    pub msgs_root: MsgsRoot,
    /// Root of the model state after this block.
    pub model_root: ModelRoot,
    /// Number of update messages in the body.
    pub update_count: u32,
    /// Length of the encoded body in bytes.
    pub body_bytes: u32,
    /// The key that mined this header (an update pseudonym when the header is a share;
    /// zero in genesis; free otherwise).
    pub miner: [u8; 32],
    /// Proof-of-work nonce.
    pub nonce: u64,
}

impl Header {
    /// The canonical 168-byte encoding.
    #[must_use]
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let fields: [&[u8]; 11] = [
            &self.version.to_le_bytes(),
            &self.height.to_le_bytes(),
            self.parent.as_bytes(),
            &self.timestamp_ms.to_le_bytes(),
            &self.target.0.to_le_bytes(),
            self.msgs_root.as_bytes(),
            self.model_root.as_bytes(),
            &self.update_count.to_le_bytes(),
            &self.body_bytes.to_le_bytes(),
            &self.miner,
            &self.nonce.to_le_bytes(),
        ];
        // The field widths sum to HEADER_LEN (checked by the layout test).
        let mut b = [0u8; HEADER_LEN];
        for (dst, src) in b.iter_mut().zip(fields.into_iter().flatten()) {
            *dst = *src;
        }
        b
    }

    /// Decodes exactly [`HEADER_LEN`] bytes. Every 168-byte string decodes to a distinct
    /// header (fixed-width fields, no padding), so the encoding is canonical by construction;
    /// the version is checked here so unknown formats never get further.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ChainError> {
        let b: &[u8; HEADER_LEN] = bytes.try_into().map_err(|_| ChainError::HeaderLength {
            got: bytes.len(),
            expected: HEADER_LEN,
        })?;
        let mut r = Reader::new(b);
        let h = Self {
            version: r.u32()?,
            height: r.u64()?,
            parent: BlockHash::from_bytes(r.array()?),
            timestamp_ms: r.u64()?,
            target: CompactTarget(r.u32()?),
            msgs_root: MsgsRoot::from_bytes(r.array()?),
            model_root: ModelRoot::from_bytes(r.array()?),
            update_count: r.u32()?,
            body_bytes: r.u32()?,
            miner: r.array()?,
            nonce: r.u64()?,
        };
        r.finish()?;
        if h.version != HEADER_VERSION {
            return Err(ChainError::HeaderVersion {
                got: h.version,
                expected: HEADER_VERSION,
            });
        }
        Ok(h)
    }

    /// `sha256d` of the encoding.
    #[must_use]
    pub fn hash(&self) -> BlockHash {
        BlockHash::from_bytes(sha256d(&self.to_bytes()))
    }

    /// Computes the hash once and freezes the header with it.
    #[must_use]
    pub fn seal(self) -> SealedHeader {
        SealedHeader {
            hash: self.hash(),
            header: self,
        }
    }
}

/// A header together with its hash, computed once at sealing. Immutable: the only way to
/// change a field is to unseal, edit and seal again, so the cached hash cannot go stale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SealedHeader {
    header: Header,
    hash: BlockHash,
}

impl SealedHeader {
    /// The header's fields.
    #[must_use]
    pub const fn header(&self) -> &Header {
        &self.header
    }

    /// The cached `sha256d` of the header.
    #[must_use]
    pub const fn hash(&self) -> BlockHash {
        self.hash
    }

    /// Gives up the cached hash to edit the header.
    #[must_use]
    pub const fn unseal(self) -> Header {
        self.header
    }

    /// Decodes and seals a header.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ChainError> {
        Header::from_bytes(bytes).map(Header::seal)
    }
}

impl std::ops::Deref for SealedHeader {
    type Target = Header;

    fn deref(&self) -> &Header {
        &self.header
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_offsets() {
        let h = Header {
            version: HEADER_VERSION,
            height: 0x0102_0304_0506_0708,
            parent: BlockHash::from_bytes([0xaa; 32]),
            timestamp_ms: 0x1122_3344_5566_7788,
            target: CompactTarget(0x1d00_ffff),
            msgs_root: MsgsRoot::from_bytes([0xbb; 32]),
            model_root: ModelRoot::from_bytes([0xcc; 32]),
            update_count: 7,
            body_bytes: 9,
            miner: [0xdd; 32],
            nonce: 0xdead_beef_0000_0001,
        };
        let b = h.to_bytes();
        assert_eq!(&b[4..12], &h.height.to_le_bytes());
        assert_eq!(b[12], 0xaa);
        assert_eq!(&b[52..56], &0x1d00_ffff_u32.to_le_bytes());
        assert_eq!(b[56], 0xbb);
        assert_eq!(b[88], 0xcc);
        assert_eq!(&b[128..160], &[0xdd; 32]);
        assert_eq!(&b[NONCE_OFFSET..], &h.nonce.to_le_bytes());
        assert_eq!(Header::from_bytes(&b).unwrap(), h);
        assert!(Header::from_bytes(&b[..HEADER_LEN - 1]).is_err());
        let sealed = h.seal();
        assert_eq!(sealed.hash(), h.hash());
        assert_eq!(sealed.unseal(), h);
    }

    #[test]
    fn consensus_nonce_search_agrees_with_the_sealed_hash() {
        use std::sync::atomic::AtomicBool;
        use swarm_consensus::{SearchOutcome, Target, search};
        let mut h = Header {
            version: HEADER_VERSION,
            height: 1,
            parent: BlockHash::from_bytes([1; 32]),
            timestamp_ms: 5,
            target: CompactTarget(0x2000_ffff),
            msgs_root: MsgsRoot::from_bytes([2; 32]),
            model_root: ModelRoot::from_bytes([3; 32]),
            update_count: 1,
            body_bytes: 4,
            miner: [4; 32],
            nonce: 0,
        };
        let target = Target::from_compact(h.target).unwrap();
        let found = search(&h.to_bytes(), 0..1 << 20, &target, &AtomicBool::new(false));
        let SearchOutcome::Found { nonce, hash } = found else {
            panic!("no nonce found: {found:?}");
        };
        h.nonce = nonce;
        assert_eq!(h.hash().to_bytes(), hash);
        assert!(target.is_met_by(h.seal().hash().as_bytes()));
    }
}
