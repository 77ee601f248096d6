//! Targets: the compact 32-bit form a header carries, and the 256-bit value it denotes.
//!
//! The header stores the target as Bitcoin's `nBits`: one size byte (the value's length
//! in bytes) and a 23-bit mantissa, with bit 23 a sign bit. [`Target::from_compact`]
//! accepts exactly the forms Bitcoin's `GetCompact` produces: it rejects negative,
//! overflowing and zero values, and any second spelling of a value (a mantissa with a
//! leading zero byte, or low bits a small size byte throws away). So a target has one
//! encoding, and a header one byte string.
//!
//! A hash meets a target when the 32-byte sha256d output, read as a **big-endian**
//! 256-bit integer, is `<=` the target. Big-endian means the hash's hex display is its
//! byte order with the leading zeros first, as a reader expects (Bitcoin reads the hash
//! little-endian and so displays it reversed; we do not copy that).

use std::fmt;

use ruint::aliases::U256;
use serde::{Deserialize, Deserializer, Serialize, Serializer, de};

use crate::error::ConsensusError;

/// Bit 23 of a compact value: the sign of the mantissa.
const SIGN_BIT: u32 = 0x0080_0000;
/// The 23 mantissa bits of a compact value.
const MANTISSA_MASK: u32 = 0x007f_ffff;

/// A target in compact form, exactly as the header carries it (any `u32` is a possible
/// encoding; [`Target::from_compact`] decides whether it is a valid one).
///
/// Serialised (genesis.json) as a hex string, `"0x1d00ffff"`; a plain integer is also
/// accepted on input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CompactTarget(pub u32);

impl CompactTarget {
    /// The raw 32-bit value.
    #[must_use]
    pub const fn to_u32(self) -> u32 {
        self.0
    }
}

impl fmt::Display for CompactTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#010x}", self.0)
    }
}

impl Serialize for CompactTarget {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for CompactTarget {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl de::Visitor<'_> for Visitor {
            type Value = CompactTarget;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a compact target: a hex string like \"0x1d00ffff\" or a u32")
            }

            fn visit_str<E: de::Error>(self, s: &str) -> Result<CompactTarget, E> {
                let digits = s
                    .strip_prefix("0x")
                    .filter(|d| (1..=8).contains(&d.len()))
                    .ok_or_else(|| E::invalid_value(de::Unexpected::Str(s), &self))?;
                u32::from_str_radix(digits, 16)
                    .map(CompactTarget)
                    .map_err(|_| E::invalid_value(de::Unexpected::Str(s), &self))
            }

            fn visit_u64<E: de::Error>(self, v: u64) -> Result<CompactTarget, E> {
                u32::try_from(v)
                    .map(CompactTarget)
                    .map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// A decoded proof-of-work target: a non-zero 256-bit integer. A header's hash must not
/// exceed it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Target(U256);

impl Target {
    /// The easiest target there is (every hash meets it); useful in tests and as an
    /// upper bound, not reachable from a compact form.
    pub const MAX: Self = Self(U256::MAX);

    /// The smallest target, 1 (only the all-zero hash and 1 meet it).
    pub const MIN: Self = Self(U256::ONE);

    /// Wraps a 256-bit value; zero is not a target.
    ///
    /// # Errors
    /// [`ConsensusError::TargetZero`] for zero.
    pub fn new(value: U256) -> Result<Self, ConsensusError> {
        if value.is_zero() {
            Err(ConsensusError::TargetZero)
        } else {
            Ok(Self(value))
        }
    }

    /// Decodes a compact target, accepting only the canonical encoding of a positive
    /// value below 2^256.
    ///
    /// # Errors
    /// [`ConsensusError::CompactNegative`], [`ConsensusError::CompactOverflow`],
    /// [`ConsensusError::CompactZero`] or [`ConsensusError::CompactNonCanonical`].
    pub fn from_compact(compact: CompactTarget) -> Result<Self, ConsensusError> {
        let bits = compact.0;
        let size = bits >> 24;
        let mantissa = bits & MANTISSA_MASK;
        if mantissa != 0 && bits & SIGN_BIT != 0 {
            return Err(ConsensusError::CompactNegative { compact });
        }
        // Bitcoin's `SetCompact`: value = mantissa * 256^(size - 3).
        let value = if size <= 3 {
            U256::from(mantissa).wrapping_shr(byte_bits(3_u32.saturating_sub(size)))
        } else {
            // `checked_shl` fails exactly when set bits would leave the 256 bits, which
            // is Bitcoin's overflow condition.
            U256::from(mantissa)
                .checked_shl(byte_bits(size.saturating_sub(3)))
                .ok_or(ConsensusError::CompactOverflow { compact })?
        };
        if value.is_zero() {
            return Err(ConsensusError::CompactZero { compact });
        }
        let target = Self(value);
        let expected = target.to_compact();
        if expected != compact {
            return Err(ConsensusError::CompactNonCanonical {
                got: compact,
                expected,
            });
        }
        Ok(target)
    }

    /// Encodes the target in compact form, as Bitcoin's `GetCompact`: the top three bytes
    /// of the value are kept and the rest truncated, so the compact form denotes a value
    /// `<=` this one (equal when the value has at most 23 significant bits after its
    /// leading byte boundary, e.g. any value that itself came from a compact form).
    #[must_use]
    pub fn to_compact(&self) -> CompactTarget {
        // Bitcoin's `GetCompact`. bit_len <= 256, so size <= 32 before the sign fix-up.
        let mut size = u32::try_from(self.0.bit_len().div_ceil(8)).unwrap_or(u32::MAX);
        let [mut mantissa, ..] = if size <= 3 {
            self.0.wrapping_shl(byte_bits(3_u32.saturating_sub(size)))
        } else {
            self.0.wrapping_shr(byte_bits(size.saturating_sub(3)))
        }
        .into_limbs();
        if mantissa & u64::from(SIGN_BIT) != 0 {
            mantissa = mantissa.wrapping_shr(8);
            size = size.saturating_add(1);
        }
        // Now mantissa < 2^23 and size <= 33: both fit their fields exactly.
        let mantissa = u32::try_from(mantissa).unwrap_or(MANTISSA_MASK) & MANTISSA_MASK;
        CompactTarget(size.wrapping_shl(24) | mantissa)
    }

    /// This target made `2^bits` times easier: shifted left by `bits`, saturating at
    /// [`Target::MAX`] (a share target is a block target made easier this way).
    #[must_use]
    pub fn easier_by_log2(&self, bits: u32) -> Self {
        usize::try_from(bits)
            .ok()
            .and_then(|b| self.0.checked_shl(b))
            .map_or(Self::MAX, Self)
    }

    /// The target as a 256-bit integer.
    #[must_use]
    pub const fn as_u256(&self) -> U256 {
        self.0
    }

    /// The target's big-endian bytes (the byte order a hash is compared in).
    #[must_use]
    pub fn to_be_bytes(&self) -> [u8; 32] {
        self.0.to_be_bytes()
    }

    /// Whether a sha256d output meets this target: the hash, read as a big-endian
    /// integer, is `<=` the target.
    #[must_use]
    pub fn is_met_by(&self, hash: &[u8; 32]) -> bool {
        U256::from_be_bytes(*hash) <= self.0
    }
}

/// Bits in `bytes` bytes, as a shift amount.
fn byte_bits(bytes: u32) -> usize {
    usize::try_from(bytes).map_or(usize::MAX, |b| b.saturating_mul(8))
}

impl TryFrom<CompactTarget> for Target {
    type Error = ConsensusError;

    fn try_from(compact: CompactTarget) -> Result<Self, ConsensusError> {
        Self::from_compact(compact)
    }
}

impl fmt::Display for Target {
    /// Hex, 64 digits with leading zeros, so two targets line up by eye.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#066x}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn decode(bits: u32) -> Result<Target, ConsensusError> {
        Target::from_compact(CompactTarget(bits))
    }

    #[test]
    fn known_values() {
        // Bitcoin's genesis nBits: 0xffff * 256^(0x1d - 3).
        let t = decode(0x1d00_ffff).unwrap();
        assert_eq!(t.as_u256(), U256::from(0xffff_u64) << 208);
        assert_eq!(t.to_compact(), CompactTarget(0x1d00_ffff));
        assert_eq!(decode(0x0101_0000).unwrap(), Target::MIN);
        assert_eq!(
            decode(0x0312_3456).unwrap().as_u256(),
            U256::from(0x12_3456_u64)
        );
        assert_eq!(
            decode(0x0412_3456).unwrap().as_u256(),
            U256::from(0x1234_5600_u64)
        );
        // The easiest compact target there is.
        assert_eq!(
            decode(0x2100_ffff).unwrap().as_u256(),
            U256::from(0xffff_u64) << 240
        );
    }

    #[test]
    fn rejects_each_malformed_form_with_its_own_error() {
        let c = CompactTarget;
        assert_eq!(
            decode(0x0480_0001),
            Err(ConsensusError::CompactNegative {
                compact: c(0x0480_0001)
            })
        );
        assert_eq!(
            decode(0x2201_0000),
            Err(ConsensusError::CompactOverflow {
                compact: c(0x2201_0000)
            })
        );
        assert_eq!(
            decode(0x2101_0000),
            Err(ConsensusError::CompactOverflow {
                compact: c(0x2101_0000)
            })
        );
        assert_eq!(
            decode(0x0000_0000),
            Err(ConsensusError::CompactZero { compact: c(0) })
        );
        assert_eq!(
            decode(0x1d00_0000),
            Err(ConsensusError::CompactZero {
                compact: c(0x1d00_0000)
            })
        );
        // Sign bit with a zero mantissa is zero, not negative (as Bitcoin).
        assert_eq!(
            decode(0x0480_0000),
            Err(ConsensusError::CompactZero {
                compact: c(0x0480_0000)
            })
        );
        // Size 1 keeps only the mantissa's top byte: all of 0x0000_7f is shifted out.
        assert_eq!(
            decode(0x0100_007f),
            Err(ConsensusError::CompactZero {
                compact: c(0x0100_007f)
            })
        );
        // Leading zero byte in the mantissa: the value has a shorter spelling.
        assert_eq!(
            decode(0x0400_1234),
            Err(ConsensusError::CompactNonCanonical {
                got: c(0x0400_1234),
                expected: c(0x0312_3400)
            })
        );
        // Low bits a small size throws away.
        assert_eq!(
            decode(0x0112_3456),
            Err(ConsensusError::CompactNonCanonical {
                got: c(0x0112_3456),
                expected: c(0x0112_0000)
            })
        );
        // Overflow-free but over-long: 0xff at size 34 is 0x2100ff00 in canonical form.
        assert_eq!(
            decode(0x2200_00ff),
            Err(ConsensusError::CompactNonCanonical {
                got: c(0x2200_00ff),
                expected: c(0x2100_ff00)
            })
        );
    }

    #[test]
    fn hash_comparison_is_big_endian() {
        let t = decode(0x1d00_ffff).unwrap();
        let mut hash = [0_u8; 32];
        hash[4] = 0xff;
        hash[5] = 0xff;
        assert!(t.is_met_by(&hash), "equal to the target");
        hash[31] = 1;
        assert!(!t.is_met_by(&hash), "one above the target");
        // The same bytes reversed (little-endian reading) would be a tiny number.
        let mut reversed = [0_u8; 32];
        reversed[0] = 1;
        assert!(!t.is_met_by(&reversed));
        assert_eq!(t.to_be_bytes(), {
            let mut b = [0_u8; 32];
            b[4] = 0xff;
            b[5] = 0xff;
            b
        });
    }

    #[test]
    fn zero_is_not_a_target_and_display_is_padded_hex() {
        assert_eq!(Target::new(U256::ZERO), Err(ConsensusError::TargetZero));
        assert_eq!(Target::MIN.to_string(), format!("0x{}1", "0".repeat(63)));
        assert_eq!(CompactTarget(0x0101_0000).to_string(), "0x01010000");
    }

    #[test]
    fn easier_by_log2_shifts_and_saturates() {
        let t = Target::new(U256::from(3_u64) << 200).unwrap();
        assert_eq!(t.easier_by_log2(0), t);
        assert_eq!(t.easier_by_log2(6).as_u256(), U256::from(3_u64) << 206);
        // 3 << 254 still fits; 3 << 255 loses a set bit: saturates.
        assert_eq!(t.easier_by_log2(54).as_u256(), U256::from(3_u64) << 254);
        assert_eq!(t.easier_by_log2(55), Target::MAX);
        assert_eq!(t.easier_by_log2(u32::MAX), Target::MAX);
        assert_eq!(Target::MAX.easier_by_log2(1), Target::MAX);
    }

    #[test]
    fn compact_serde() {
        let c: CompactTarget = serde_json::from_str("\"0x1d00ffff\"").unwrap();
        assert_eq!(c, CompactTarget(0x1d00_ffff));
        assert_eq!(serde_json::to_string(&c).unwrap(), "\"0x1d00ffff\"");
        assert_eq!(
            serde_json::from_str::<CompactTarget>("486604799").unwrap(),
            c
        );
        for bad in [
            "\"1d00ffff\"",
            "\"0x\"",
            "\"0x1d00ffff0\"",
            "\"0xzz\"",
            "4294967296",
            "-1",
        ] {
            assert!(serde_json::from_str::<CompactTarget>(bad).is_err(), "{bad}");
        }
    }

    fn nonzero_u256() -> impl Strategy<Value = U256> {
        (any::<[u8; 32]>(), 0_usize..256)
            .prop_map(|(bytes, shift)| U256::from_be_bytes(bytes) >> shift)
            .prop_filter("non-zero", |v| !v.is_zero())
    }

    proptest! {
        /// Every accepted compact form is the canonical encoding of its value.
        #[test]
        fn accepted_compacts_round_trip(bits in any::<u32>()) {
            if let Ok(t) = decode(bits) {
                prop_assert_eq!(t.to_compact(), CompactTarget(bits));
            }
        }

        /// Encoding any value gives a compact that decodes, to a value <= it that agrees
        /// in its top 16 significant bits at least, and re-encodes to itself.
        #[test]
        fn encode_then_decode(v in nonzero_u256()) {
            let c = Target::new(v).unwrap().to_compact();
            let back = Target::from_compact(c).unwrap();
            prop_assert!(back.as_u256() <= v);
            prop_assert!(v - back.as_u256() < (U256::ONE << v.bit_len().saturating_sub(15)));
            prop_assert_eq!(back.to_compact(), c);
        }

        /// Decoding is exactly Bitcoin's `SetCompact` plus its three flags, with the
        /// canonical check on top.
        #[test]
        fn decode_agrees_with_bitcoin(bits in any::<u32>()) {
            let size = bits >> 24;
            let word = bits & 0x007f_ffff;
            let negative = word != 0 && bits & 0x0080_0000 != 0;
            let overflow = word != 0
                && (size > 34 || (word > 0xff && size > 33) || (word > 0xffff && size > 32));
            let value = if size <= 3 {
                U256::from(word >> (8 * (3 - size)))
            } else if overflow {
                U256::ZERO
            } else {
                U256::from(word) << (8 * (size - 3)) as usize
            };
            match decode(bits) {
                Ok(t) => {
                    prop_assert!(!negative && !overflow);
                    prop_assert_eq!(t.as_u256(), value);
                }
                Err(ConsensusError::CompactNegative { .. }) => prop_assert!(negative),
                Err(ConsensusError::CompactOverflow { .. }) => prop_assert!(!negative && overflow),
                Err(ConsensusError::CompactZero { .. }) => prop_assert!(value.is_zero()),
                Err(ConsensusError::CompactNonCanonical { expected, .. }) => {
                    prop_assert_eq!(decode(expected.0).unwrap().as_u256(), value);
                }
                Err(e) => prop_assert!(false, "unexpected {e}"),
            }
        }
    }
}
