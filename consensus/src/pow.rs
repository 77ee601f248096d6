//! Proof of work: `sha256d(header) <= target`, its check, and the miner's nonce search.
//!
//! The chain encodes a header into [`HEADER_LEN`] bytes whose last 64-byte SHA-256 chunk
//! (bytes 128..168) holds only the miner's key and the nonce (bytes [`NONCE_OFFSET`]..168).
//! The first SHA-256 then reads three chunks — two fixed by the template, one holding the
//! miner, the nonce and the padding — so [`search`] compresses the two fixed chunks once
//! (the *midstate*) and per nonce runs one compression for the last chunk plus one for
//! the second SHA-256 (a 32-byte input is one padded block): two compressions per nonce,
//! against three for a plain sha256d of an 80-byte Bitcoin header.
//!
//! Shares. [`search_with_shares`] also reports every hash that meets an easier share
//! target on the way (the chain weighs updates by such shares): the same hashes, one
//! extra comparison each, so a node's block search and its share search are one search.
//!
//! Hardware: `sha2::compress256` (sha2 0.10.9, feature `compress`) is the crate's own
//! block function. On x86/x86_64 `sha2::sha256` selects its `x86` backend, whose
//! `compress` asks `cpufeatures` (CPUID, cached in an atomic after the first call)
//! whether the CPU has `sha`, `sse2`, `ssse3` and `sse4.1`, and then runs the SHA-NI
//! rounds (`_mm_sha256rnds2_epu32`, `_mm_sha256msg1/2_epu32`); otherwise the portable
//! `soft` backend. Only the `force-soft*` features would bypass the check, and nothing
//! here enables them. So both [`sha256d`] and [`search`] use the SHA extensions on a CPU
//! that has them (this machine reports `sha_ni`), and the same code runs everywhere else.
//!
//! The search is a pure loop over a nonce range: it reads no clock and starts no thread.
//! The node runs it on its miner thread and stops it through the `cancel` flag, which is
//! polled every [`CANCEL_CHECK_INTERVAL`] nonces (well under a millisecond of hashing).

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

use sha2::digest::generic_array::GenericArray;
use sha2::digest::typenum::U64;
use sha2::{Digest, Sha256, compress256};

use crate::error::ConsensusError;
use crate::target::Target;

/// Length of an encoded header in bytes.
pub const HEADER_LEN: usize = 168;

/// Offset of the little-endian `u64` nonce: the header's last 8 bytes, in its last
/// 64-byte chunk (which starts at byte 128).
pub const NONCE_OFFSET: usize = 160;

/// How many nonces [`search`] hashes between two reads of its cancel flag.
pub const CANCEL_CHECK_INTERVAL: u64 = 4096;

const BLOCK_LEN: usize = 64;
/// Where the last chunk starts: everything before it is the midstate's.
const TAIL_START: usize = 2 * BLOCK_LEN;
/// The nonce's offset inside the last chunk.
const TAIL_NONCE: usize = NONCE_OFFSET - TAIL_START;
const _: () = assert!(
    TAIL_START <= NONCE_OFFSET && NONCE_OFFSET + 8 == HEADER_LEN && HEADER_LEN + 9 <= 3 * BLOCK_LEN
);

/// SHA-256 initial hash value (FIPS 180-4, 5.3.3).
const IV: [u32; 8] = [
    0x6a09_e667,
    0xbb67_ae85,
    0x3c6e_f372,
    0xa54f_f53a,
    0x510e_527f,
    0x9b05_688c,
    0x1f83_d9ab,
    0x5be0_cd19,
];

/// Message length of a header in bits, as SHA-256 padding records it.
const HEADER_BITS: u64 = (HEADER_LEN as u64) * 8;
/// Message length of a SHA-256 digest in bits (the second hash's input).
const DIGEST_BITS: u64 = 256;

/// sha256(sha256(data)), the block hash function.
#[must_use]
pub fn sha256d(data: &[u8]) -> [u8; 32] {
    Sha256::digest(Sha256::digest(data)).into()
}

/// Checks a header's proof of work and returns its hash (big-endian, display order).
///
/// # Errors
/// [`ConsensusError::HeaderLength`] if `header` is not [`HEADER_LEN`] bytes;
/// [`ConsensusError::PowAboveTarget`] if `sha256d(header) > target`.
pub fn check_pow(header: &[u8], target: &Target) -> Result<[u8; 32], ConsensusError> {
    if header.len() != HEADER_LEN {
        return Err(ConsensusError::HeaderLength {
            got: header.len(),
            expected: HEADER_LEN,
        });
    }
    let hash = sha256d(header);
    if target.is_met_by(&hash) {
        Ok(hash)
    } else {
        Err(ConsensusError::PowAboveTarget {
            hash,
            target: *target,
        })
    }
}

/// The template with `nonce` written at [`NONCE_OFFSET`]: the header a found nonce seals.
#[must_use]
pub fn with_nonce(template: &[u8; HEADER_LEN], nonce: u64) -> [u8; HEADER_LEN] {
    let mut header = *template;
    header[NONCE_OFFSET..].copy_from_slice(&nonce.to_le_bytes());
    header
}

/// How a [`search`] over a nonce range ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchOutcome {
    /// `nonce` is the first in the range whose header meets the target; `hash` is the
    /// header's sha256d (big-endian). The nonces tried were `range.start..=nonce`.
    Found {
        /// The winning nonce.
        nonce: u64,
        /// sha256d of the template with that nonce.
        hash: [u8; 32],
    },
    /// No nonce in the range meets the target; all `tried` of them were hashed.
    Exhausted {
        /// Nonces hashed (the range's length).
        tried: u64,
    },
    /// The cancel flag was set; `tried` nonces (from the range's start) were hashed.
    Cancelled {
        /// Nonces hashed before stopping.
        tried: u64,
    },
}

/// Searches `nonces` in order for the first nonce whose header meets `target`.
///
/// The template's own nonce bytes are ignored. `cancel` is read (relaxed) before the
/// first nonce and then every [`CANCEL_CHECK_INTERVAL`] nonces; set it to stop the
/// search, e.g. when the tip changes. `u64::MAX` itself cannot be in a `Range`; search
/// it with `with_nonce` + [`check_pow`] if you must.
#[must_use]
pub fn search(
    template: &[u8; HEADER_LEN],
    nonces: Range<u64>,
    target: &Target,
    cancel: &AtomicBool,
) -> SearchOutcome {
    search_with_shares(template, nonces, target, target, cancel, &mut |_, _| {})
}

/// [`search`], also calling `on_share(nonce, hash)` for every nonce tried whose hash meets
/// `share_target` (the winning nonce included, when it meets both), in nonce order.
#[must_use]
pub fn search_with_shares(
    template: &[u8; HEADER_LEN],
    nonces: Range<u64>,
    target: &Target,
    share_target: &Target,
    cancel: &AtomicBool,
    on_share: &mut dyn FnMut(u64, [u8; 32]),
) -> SearchOutcome {
    let mut hasher = NonceHasher::new(template);
    let target_words = be_words(&target.to_be_bytes());
    let share_words = be_words(&share_target.to_be_bytes());
    let Range { start, end } = nonces;
    let mut next = start;
    while next < end {
        if cancel.load(Ordering::Relaxed) {
            return SearchOutcome::Cancelled {
                tried: next.saturating_sub(start),
            };
        }
        let batch_end = end.min(next.saturating_add(CANCEL_CHECK_INTERVAL));
        for nonce in next..batch_end {
            let hash = hasher.hash_words(nonce);
            // Word-wise lexicographic order on big-endian words is numeric order.
            if hash <= share_words {
                on_share(nonce, be_bytes(hash));
            }
            if hash <= target_words {
                return SearchOutcome::Found {
                    nonce,
                    hash: be_bytes(hash),
                };
            }
        }
        next = batch_end;
    }
    SearchOutcome::Exhausted {
        tried: end.saturating_sub(start),
    }
}

/// The midstate of a header template and the two reusable padded blocks.
#[derive(Debug, Clone)]
pub(crate) struct NonceHasher {
    /// SHA-256 state after the template's first two chunks (bytes 0..128).
    midstate: [u32; 8],
    /// Third chunk: miner (32 bytes), nonce (8), `0x80`, zeros, header length in bits
    /// (big-endian).
    tail: [u8; BLOCK_LEN],
    /// Second hash's only block: first digest (32 bytes), `0x80`, zeros, 256 (big-endian).
    outer: [u8; BLOCK_LEN],
}

impl NonceHasher {
    pub(crate) fn new(template: &[u8; HEADER_LEN]) -> Self {
        let mut midstate = IV;
        let (fixed, last) = template.split_at(TAIL_START);
        let (fixed, _) = fixed.as_chunks::<BLOCK_LEN>();
        for chunk in fixed {
            compress_block(&mut midstate, chunk);
        }
        let mut tail = [0_u8; BLOCK_LEN];
        for (dst, src) in tail.iter_mut().zip(last) {
            *dst = *src;
        }
        tail[HEADER_LEN - TAIL_START] = 0x80;
        tail[BLOCK_LEN - 8..].copy_from_slice(&HEADER_BITS.to_be_bytes());
        let mut outer = [0_u8; BLOCK_LEN];
        outer[32] = 0x80;
        outer[BLOCK_LEN - 8..].copy_from_slice(&DIGEST_BITS.to_be_bytes());
        Self {
            midstate,
            tail,
            outer,
        }
    }

    /// sha256d of the template with `nonce`, as big-endian state words.
    #[inline]
    pub(crate) fn hash_words(&mut self, nonce: u64) -> [u32; 8] {
        self.tail[TAIL_NONCE..TAIL_NONCE + 8].copy_from_slice(&nonce.to_le_bytes());
        let mut inner = self.midstate;
        compress_block(&mut inner, &self.tail);
        let (digest, _padding) = self.outer.as_chunks_mut::<4>();
        for (bytes, word) in digest.iter_mut().zip(inner) {
            *bytes = word.to_be_bytes();
        }
        let mut outer = IV;
        compress_block(&mut outer, &self.outer);
        outer
    }
}

/// One SHA-256 compression of one 64-byte block (zero-copy view as sha2's block type).
#[inline]
fn compress_block(state: &mut [u32; 8], block: &[u8; BLOCK_LEN]) {
    let block: &GenericArray<u8, U64> = block.into();
    compress256(state, std::slice::from_ref(block));
}

/// SHA-256 state words to the digest's bytes (big-endian words).
fn be_bytes(words: [u32; 8]) -> [u8; 32] {
    let mut bytes = [0_u8; 32];
    let (chunks, _) = bytes.as_chunks_mut::<4>();
    for (chunk, word) in chunks.iter_mut().zip(words) {
        *chunk = word.to_be_bytes();
    }
    bytes
}

/// 32 big-endian bytes to eight big-endian words (inverse of [`be_bytes`]).
fn be_words(bytes: &[u8; 32]) -> [u32; 8] {
    let mut words = [0_u32; 8];
    let (chunks, _) = bytes.as_chunks::<4>();
    for (word, chunk) in words.iter_mut().zip(chunks) {
        *word = u32::from_be_bytes(*chunk);
    }
    words
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ruint::aliases::U256;

    use super::*;

    fn reference(header: &[u8; HEADER_LEN]) -> [u8; 32] {
        Sha256::digest(Sha256::digest(header)).into()
    }

    fn template_strategy() -> impl Strategy<Value = [u8; HEADER_LEN]> {
        proptest::collection::vec(any::<u8>(), HEADER_LEN)
            .prop_map(|v| <[u8; HEADER_LEN]>::try_from(v).unwrap())
    }

    proptest! {
        #[test]
        fn midstate_hash_equals_plain_sha256d(
            template in template_strategy(), nonces in proptest::collection::vec(any::<u64>(), 1..8),
        ) {
            let mut hasher = NonceHasher::new(&template);
            for nonce in nonces {
                let header = with_nonce(&template, nonce);
                prop_assert_eq!(be_bytes(hasher.hash_words(nonce)), reference(&header));
                prop_assert_eq!(sha256d(&header), reference(&header));
            }
        }

        /// With an easy target (~1 in 64 hashes meets it) the search finds the *first*
        /// nonce in the range that meets it, and its header passes `check_pow`.
        #[test]
        fn found_nonce_is_the_first_valid_one(template in template_strategy(), start in any::<u64>()) {
            let start = start.min(u64::MAX - 10_000);
            let target = Target::new(U256::MAX >> 6).unwrap();
            let outcome = search(&template, start..start + 10_000, &target, &AtomicBool::new(false));
            let SearchOutcome::Found { nonce, hash } = outcome else {
                return Err(TestCaseError::fail(format!("nothing found: {outcome:?}")));
            };
            let header = with_nonce(&template, nonce);
            prop_assert_eq!(check_pow(&header, &target), Ok(hash));
            prop_assert_eq!(hash, reference(&header));
            for earlier in start..nonce {
                prop_assert!(!target.is_met_by(&reference(&with_nonce(&template, earlier))));
            }
        }

        /// Shares are exactly the nonces tried whose hash meets the share target, in order,
        /// up to and including the winner.
        #[test]
        fn shares_are_every_tried_hash_under_the_share_target(
            template in template_strategy(), start in 0..u64::MAX / 2,
        ) {
            let target = Target::new(U256::MAX >> 10).unwrap();
            let share_target = Target::new(U256::MAX >> 4).unwrap();
            let mut shares = Vec::new();
            let outcome = search_with_shares(
                &template, start..start + 4_000, &target, &share_target,
                &AtomicBool::new(false), &mut |n, h| shares.push((n, h)),
            );
            let last = match outcome {
                SearchOutcome::Found { nonce, .. } => nonce,
                SearchOutcome::Exhausted { .. } => start + 3_999,
                SearchOutcome::Cancelled { .. } => return Err(TestCaseError::fail("cancelled")),
            };
            let expected: Vec<_> = (start..=last)
                .map(|n| (n, reference(&with_nonce(&template, n))))
                .filter(|(_, h)| share_target.is_met_by(h))
                .collect();
            prop_assert!(!expected.is_empty());
            prop_assert_eq!(shares, expected);
        }

        /// The easiest target accepts the first nonce, whose hash must equal sha256d of
        /// that header (checks the search's own hash output for arbitrary nonces).
        #[test]
        fn max_target_takes_the_first_nonce(template in template_strategy(), start in 0..u64::MAX) {
            let outcome = search(&template, start..start + 1, &Target::MAX, &AtomicBool::new(false));
            prop_assert_eq!(
                outcome,
                SearchOutcome::Found { nonce: start, hash: reference(&with_nonce(&template, start)) }
            );
        }
    }

    #[test]
    fn exhausted_counts_every_nonce() {
        let template = [7_u8; HEADER_LEN];
        let cancel = AtomicBool::new(false);
        // Target 1 is met only by hashes 0 and 1: never, in practice.
        let n = 3 * CANCEL_CHECK_INTERVAL + 5;
        assert_eq!(
            search(&template, 10..10 + n, &Target::MIN, &cancel),
            SearchOutcome::Exhausted { tried: n }
        );
        assert_eq!(
            search(&template, 5..5, &Target::MIN, &cancel),
            SearchOutcome::Exhausted { tried: 0 }
        );
        #[allow(clippy::reversed_empty_ranges)]
        let backwards = search(&template, 9..5, &Target::MIN, &cancel);
        assert_eq!(backwards, SearchOutcome::Exhausted { tried: 0 });
    }

    #[test]
    fn cancel_flag_stops_the_search() {
        let template = [7_u8; HEADER_LEN];
        let cancel = AtomicBool::new(true);
        assert_eq!(
            search(&template, 0..u64::MAX, &Target::MIN, &cancel),
            SearchOutcome::Cancelled { tried: 0 }
        );
    }

    #[test]
    fn cancel_from_another_thread_stops_within_one_batch() {
        let template = [9_u8; HEADER_LEN];
        let cancel = AtomicBool::new(false);
        std::thread::scope(|s| {
            let miner = s.spawn(|| search(&template, 0..u64::MAX, &Target::MIN, &cancel));
            std::thread::sleep(std::time::Duration::from_millis(20));
            cancel.store(true, Ordering::Relaxed);
            let outcome = miner.join().unwrap();
            let SearchOutcome::Cancelled { tried } = outcome else {
                panic!("expected Cancelled, got {outcome:?}");
            };
            assert_eq!(
                tried % CANCEL_CHECK_INTERVAL,
                0,
                "stops on a batch boundary"
            );
        });
    }

    #[test]
    fn check_pow_rejects_wrong_length_and_high_hash() {
        assert_eq!(
            check_pow(&[0; 80], &Target::MAX),
            Err(ConsensusError::HeaderLength {
                got: 80,
                expected: HEADER_LEN
            })
        );
        let header = [1_u8; HEADER_LEN];
        let hash = reference(&header);
        // A target one below the hash fails, the hash itself passes.
        let exact = Target::new(U256::from_be_bytes(hash)).unwrap();
        assert_eq!(check_pow(&header, &exact), Ok(hash));
        let below = Target::new(U256::from_be_bytes(hash) - U256::ONE).unwrap();
        assert_eq!(
            check_pow(&header, &below),
            Err(ConsensusError::PowAboveTarget {
                hash,
                target: below
            })
        );
    }

    #[test]
    fn with_nonce_writes_little_endian_at_the_offset() {
        let header = with_nonce(&[0; HEADER_LEN], 0x0102_0304_0506_0708);
        assert_eq!(header[NONCE_OFFSET..], [8, 7, 6, 5, 4, 3, 2, 1]);
        assert!(header[..NONCE_OFFSET].iter().all(|&b| b == 0));
    }

    #[test]
    fn sha256d_known_answer() {
        // sha256d("") = 5df6e0e2761359d30a8275058e299fcc0381534545f55cf43e41983f5d4c9456
        let expected = "5df6e0e2761359d30a8275058e299fcc0381534545f55cf43e41983f5d4c9456";
        let got: String = sha256d(b"").iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(got, expected);
    }
}
