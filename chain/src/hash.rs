//! Hash and id newtypes: the names by which blocks, messages, models and chains are
//! referred to everywhere else in the crate.
//!
//! Each is a distinct type over `[u8; 32]` with a private field, so a `MsgId` can never be
//! passed where a `BlockHash` is expected. They print and serialise (serde) as lowercase
//! hex; the canonical binary encoding (encode.rs) writes the raw 32 bytes.

use std::fmt;
use std::str::FromStr;

use sha2::{Digest, Sha256};

/// SHA-256 of `data`.
#[must_use]
pub fn sha256(data: &[u8]) -> [u8; 32] {
    Sha256::digest(data).into()
}

/// Double SHA-256 of `data` (`sha256(sha256(data))`), the block-hash function.
#[must_use]
pub fn sha256d(data: &[u8]) -> [u8; 32] {
    Sha256::digest(Sha256::digest(data)).into()
}

/// Error from parsing a hash from hex text (wrong length or a non-hex character).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected 64 hex characters for a 32-byte hash: {0}")]
pub struct ParseHashError(String);

macro_rules! hash_newtype {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
        pub struct $name([u8; 32]);

        impl $name {
            /// All zero bytes (the genesis block's parent, for example).
            pub const ZERO: Self = Self([0; 32]);

            /// Wraps raw bytes.
            #[must_use]
            pub const fn from_bytes(bytes: [u8; 32]) -> Self {
                Self(bytes)
            }

            /// The raw bytes.
            #[must_use]
            pub const fn as_bytes(&self) -> &[u8; 32] {
                &self.0
            }

            /// The raw bytes, by value.
            #[must_use]
            pub const fn to_bytes(self) -> [u8; 32] {
                self.0
            }

            /// Lowercase hex of the 32 bytes.
            #[must_use]
            pub fn to_hex(&self) -> String {
                hex::encode(self.0)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&hex::encode(self.0))
            }
        }

        impl fmt::Debug for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{}({})", stringify!($name), hex::encode(self.0))
            }
        }

        impl FromStr for $name {
            type Err = ParseHashError;

            fn from_str(s: &str) -> Result<Self, Self::Err> {
                let mut out = [0u8; 32];
                hex::decode_to_slice(s, &mut out)
                    .map_err(|e| ParseHashError(format!("{s:?}: {e}")))?;
                Ok(Self(out))
            }
        }

        impl AsRef<[u8]> for $name {
            fn as_ref(&self) -> &[u8] {
                &self.0
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(&hex::encode(self.0))
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let s = <std::borrow::Cow<'de, str>>::deserialize(d)?;
                s.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}

hash_newtype!(
    /// `sha256d(header bytes)`: names a block.
    BlockHash
);
hash_newtype!(
    /// Content address of an update message (see `UpdateMsg::id`).
    MsgId
);
hash_newtype!(
    /// `sha256(params bytes || optimizer state bytes)` of a model state.
    ModelRoot
);
hash_newtype!(
    /// The genesis block's hash: names the chain; every update message carries it.
    ChainId
);
hash_newtype!(
    /// `sha256` of an update's f32 payload bytes (what the signature digest commits to).
    PayloadHash
);
hash_newtype!(
    /// Root of the binary Merkle tree over a block's MsgIds (see merkle.rs).
    MsgsRoot
);

impl From<BlockHash> for ChainId {
    fn from(h: BlockHash) -> Self {
        Self(h.0)
    }
}

impl From<ChainId> for BlockHash {
    fn from(c: ChainId) -> Self {
        Self(c.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_roundtrip_and_serde() {
        let h = BlockHash::from_bytes(sha256(b"abc"));
        assert_eq!(
            h.to_string(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let parsed: BlockHash = h.to_string().parse().unwrap();
        assert_eq!(parsed, h);
        let json = serde_json::to_string(&h).unwrap();
        assert_eq!(json, format!("\"{h}\""));
        let back: BlockHash = serde_json::from_str(&json).unwrap();
        assert_eq!(back, h);
        assert!("00".parse::<BlockHash>().is_err());
        assert!(serde_json::from_str::<MsgId>("\"zz\"").is_err());
    }
}
