//! `msgs_root`: the binary Merkle root over a block's MsgIds, in block order.
//!
//! RFC 6962 style so the root is not malleable: leaves are `sha256(0x00 || id)`, inner
//! nodes `sha256(0x01 || left || right)`, and an odd node at the end of a level is promoted
//! unchanged to the next level (never paired with a copy of itself, which is what let
//! Bitcoin's tree give `[a, b, c]` and `[a, b, c, c]` the same root, CVE-2012-2459). The
//! domain tags keep a leaf from posing as an inner node. The result equals RFC 6962's
//! `MTH` (split at the largest power of two below n). The empty list's root is
//! `sha256("")`, also as RFC 6962; only genesis has an empty body, and genesis uses a
//! config hash instead.

use sha2::{Digest, Sha256};

use crate::hash::{MsgId, MsgsRoot};

const LEAF: u8 = 0x00;
const NODE: u8 = 0x01;

fn leaf(id: &MsgId) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update([LEAF]);
    h.update(id.as_bytes());
    h.finalize().into()
}

fn node(l: &[u8; 32], r: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update([NODE]);
    h.update(l);
    h.update(r);
    h.finalize().into()
}

/// Merkle root of `ids` in the given order.
#[must_use]
pub fn msgs_root(ids: &[MsgId]) -> MsgsRoot {
    let mut level: Vec<[u8; 32]> = ids.iter().map(leaf).collect();
    if level.is_empty() {
        return MsgsRoot::from_bytes(Sha256::digest([]).into());
    }
    while level.len() > 1 {
        level = level
            .chunks(2)
            .map(|pair| match pair {
                [l, r] => node(l, r),
                // An odd last node is promoted as it is.
                other => other.first().copied().unwrap_or_default(),
            })
            .collect();
    }
    MsgsRoot::from_bytes(level.first().copied().unwrap_or_default())
}

#[cfg(test)]
#[allow(clippy::arithmetic_side_effects)]
mod tests {
    use super::*;

    fn ids(n: u8) -> Vec<MsgId> {
        (0..n).map(|i| MsgId::from_bytes([i; 32])).collect()
    }

    /// RFC 6962 MTH by its recursive definition, as an independent reference.
    fn mth(ids: &[MsgId]) -> [u8; 32] {
        match ids.len() {
            0 => Sha256::digest([]).into(),
            1 => leaf(&ids[0]),
            n => {
                // Largest power of two strictly below n.
                let k = 1usize << (usize::BITS - 1 - (n - 1).leading_zeros());
                node(&mth(&ids[..k]), &mth(&ids[k..]))
            }
        }
    }

    #[test]
    fn matches_rfc6962_and_is_not_malleable() {
        for n in 0..20u8 {
            let v = ids(n);
            assert_eq!(msgs_root(&v).to_bytes(), mth(&v), "n = {n}");
        }
        let three = ids(3);
        let mut four = three.clone();
        four.push(three[2]);
        assert_ne!(msgs_root(&three), msgs_root(&four));
        let mut swapped = three.clone();
        swapped.swap(0, 1);
        assert_ne!(msgs_root(&three), msgs_root(&swapped));
        // A single leaf is tagged, not the raw id.
        assert_ne!(msgs_root(&ids(1)).to_bytes(), [0; 32]);
    }
}
