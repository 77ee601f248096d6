//! The canonical codec: `decode(encode(x)) == x` for every value, `encode(decode(b)) == b`
//! for every accepted `b` (mutated encodings included), no panics on any input, and the
//! fuzz seed corpora in `fuzz/corpus/` run through the same decoders as the fuzz targets.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::type_complexity)]

use proptest::prelude::*;
use swarm_chain::encode::{Decode, DecodeLimits, Encode};
use swarm_chain::testkit::{DIM, key, tiny, tiny_config};
use swarm_chain::{
    Block, BlockHash, ChainId, CompactBlock, Header, ModelRoot, MsgId, MsgsRoot, SealedHeader,
    Unchecked, UpdateMsg, UpdateParts, UpdateStats,
};
use swarm_consensus::CompactTarget;

/// The limits the fuzz targets use (the tiny genesis's).
const LIMITS: DecodeLimits = DecodeLimits {
    param_count: DIM as u32,
    max_updates: 4,
    max_msg_bytes: 444,
    max_block_bytes: 1948,
    max_shares: 0,
    codec: swarm_chain::codec::UpdateCodec::F32,
};

/// [`LIMITS`] with room for three shares per message.
const SHARE_LIMITS: DecodeLimits = DecodeLimits {
    max_msg_bytes: 444 + 3 * 168,
    max_shares: 3,
    ..LIMITS
};

#[test]
fn fuzz_limits_are_the_tiny_genesis() {
    assert_eq!(LIMITS, tiny_config().decode_limits());
}

fn arb_hash() -> impl Strategy<Value = [u8; 32]> {
    prop::array::uniform32(any::<u8>())
}

prop_compose! {
    fn arb_header()(
        height in any::<u64>(),
        parent in arb_hash(),
        timestamp_ms in any::<u64>(),
        target in any::<u32>(),
        msgs_root in arb_hash(),
        model_root in arb_hash(),
        update_count in any::<u32>(),
        body_bytes in any::<u32>(),
        miner in arb_hash(),
        nonce in any::<u64>(),
    ) -> Header {
        Header {
            version: 1,
            height,
            parent: BlockHash::from_bytes(parent),
            timestamp_ms,
            target: CompactTarget(target),
            msgs_root: MsgsRoot::from_bytes(msgs_root),
            model_root: ModelRoot::from_bytes(model_root),
            update_count,
            body_bytes,
            miner,
            nonce,
        }
    }
}

prop_compose! {
    /// Any bit patterns for the floats (NaNs included): the codec must keep them exactly.
    fn arb_msg()(
        chain_id in arb_hash(),
        base in arb_hash(),
        key_seed in any::<u64>(),
        bits in prop::collection::vec(any::<u32>(), DIM),
        samples in any::<u64>(),
        episodes in any::<u32>(),
        mean_return in any::<u32>(),
        success_rate in any::<u32>(),
    ) -> UpdateMsg {
        let parts = UpdateParts {
            chain_id: ChainId::from_bytes(chain_id),
            base: BlockHash::from_bytes(base),
            pseudonym: [0; 32],
            update: bits.into_iter().map(f32::from_bits).collect(),
            samples,
            stats: UpdateStats {
                episodes,
                mean_return: f32::from_bits(mean_return),
                success_rate: f32::from_bits(success_rate),
            },
            shares: Vec::new(),
        };
        UpdateMsg::sign(parts, &key(key_seed))
    }
}

fn arb_block() -> impl Strategy<Value = Block<Unchecked>> {
    (arb_header(), prop::collection::vec(arb_msg(), 0..=4))
        .prop_map(|(h, msgs)| Block::new(h.seal(), msgs))
}

fn arb_compact() -> impl Strategy<Value = CompactBlock> {
    (arb_header(), prop::collection::vec(arb_hash(), 0..=4)).prop_map(|(h, ids)| CompactBlock {
        header: h.seal(),
        ids: ids.into_iter().map(MsgId::from_bytes).collect(),
    })
}

/// Decodes `b` as `T`; if accepted, re-encoding must give `b` back exactly.
fn canonical<T: Decode + Encode>(b: &[u8]) {
    if let Ok(x) = T::decode(b, &LIMITS) {
        assert_eq!(x.encode(), b, "accepted a non-canonical encoding");
    }
}

/// Applies `flips` byte edits to `bytes` (position modulo length, xor value), then maybe
/// truncates or extends.
fn mutate(mut bytes: Vec<u8>, flips: &[(usize, u8)], cut: Option<usize>, extra: &[u8]) -> Vec<u8> {
    if !bytes.is_empty() {
        for &(pos, x) in flips {
            let n = bytes.len();
            bytes[pos % n] ^= x;
        }
    }
    if let Some(c) = cut {
        bytes.truncate(c % (bytes.len() + 1));
    }
    bytes.extend_from_slice(extra);
    bytes
}

fn assert_same_bits(a: &UpdateMsg, b: &UpdateMsg) {
    assert_eq!(a.encode(), b.encode());
    assert_eq!(a.id(), b.id());
    assert_eq!(a.payload_hash(), b.payload_hash());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn header_round_trip(h in arb_header()) {
        let b = h.to_bytes();
        prop_assert_eq!(Header::from_bytes(&b).unwrap(), h);
        let s = SealedHeader::decode(&b, &LIMITS).unwrap();
        prop_assert_eq!(s.hash(), h.hash());
        prop_assert_eq!(s.encode(), b.to_vec());
    }

    #[test]
    fn msg_round_trip(m in arb_msg()) {
        let b = m.encode();
        prop_assert_eq!(b.len(), 444);
        let d = UpdateMsg::decode(&b, &LIMITS).unwrap();
        assert_same_bits(&d, &m);
        // The cached id and payload hash of a decoded message equal the signer's.
        prop_assert!(d.verify_signature().is_ok());
    }

    #[test]
    fn block_round_trip(b in arb_block()) {
        let bytes = b.encode();
        let d = Block::<Unchecked>::decode(&bytes, &LIMITS).unwrap();
        prop_assert_eq!(d.header(), b.header());
        prop_assert_eq!(d.msgs().len(), b.msgs().len());
        for (x, y) in d.msgs().iter().zip(b.msgs()) {
            assert_same_bits(x, y);
        }
        prop_assert_eq!(d.encode(), bytes);
    }

    #[test]
    fn compact_round_trip(c in arb_compact()) {
        let bytes = c.encode();
        prop_assert_eq!(CompactBlock::decode(&bytes, &LIMITS).unwrap(), c);
    }

    #[test]
    fn mutated_encodings_are_rejected_or_canonical(
        b in arb_block(),
        flips in prop::collection::vec((any::<usize>(), 1u8..), 0..4),
        cut in prop::option::of(any::<usize>()),
        extra in prop::collection::vec(any::<u8>(), 0..3),
    ) {
        let bytes = mutate(b.encode(), &flips, cut, &extra);
        canonical::<Block<Unchecked>>(&bytes);
        canonical::<SealedHeader>(&bytes);
        canonical::<CompactBlock>(&bytes);
        if let Some(m) = b.msgs().first() {
            let mb = mutate(m.encode(), &flips, cut, &extra);
            canonical::<UpdateMsg>(&mb);
        }
    }

    /// Messages with shares (any headers: decoding checks only their form) under limits
    /// that allow 3: they round-trip, and every mutation either fails or is canonical.
    #[test]
    fn messages_with_shares_round_trip_and_mutations_stay_canonical(
        m in arb_msg(),
        shares in prop::collection::vec(arb_header(), 0..=3),
        flips in prop::collection::vec((any::<usize>(), 1u8..), 0..4),
        cut in prop::option::of(any::<usize>()),
    ) {
        let (mut parts, signature) = m.into_parts();
        parts.shares = shares.into_iter().map(Header::seal).collect();
        let m = UpdateMsg::from_parts(parts, signature);
        let bytes = m.encode();
        let d = UpdateMsg::decode(&bytes, &SHARE_LIMITS).unwrap();
        prop_assert_eq!(d.id(), m.id());
        prop_assert_eq!(d.shares(), m.shares());
        prop_assert_eq!(&d.encode(), &bytes);
        let mutated = mutate(bytes, &flips, cut, &[]);
        if let Ok(x) = UpdateMsg::decode(&mutated, &SHARE_LIMITS) {
            prop_assert_eq!(x.encode(), mutated);
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        canonical::<Block<Unchecked>>(&bytes);
        canonical::<UpdateMsg>(&bytes);
        canonical::<CompactBlock>(&bytes);
        canonical::<SealedHeader>(&bytes);
    }
}

#[test]
fn message_id_commits_to_every_byte() {
    let g = tiny();
    let m = swarm_chain::testkit::msg(&g, g.header().hash(), 1);
    let bytes = m.encode();
    // Flip one bit in each byte (skipping the pseudonym, whose flips mostly fail to decode,
    // the length prefix, which must equal param_count, and the share count, which must not
    // exceed the limit): every accepted variant has a different id.
    for i in (0..bytes.len()).filter(|i| !(64..100).contains(i) && !(376..380).contains(i)) {
        let mut b = bytes.clone();
        b[i] ^= 1;
        let d = UpdateMsg::decode(&b, &LIMITS).unwrap();
        assert_ne!(d.id(), m.id(), "byte {i}");
    }
}

/// Every checked-in seed runs through the decoders the fuzz targets call.
#[test]
fn fuzz_corpus_seeds_decode_canonically() {
    let targets: [(&str, fn(&[u8])); 4] = [
        ("decode_header", canonical::<SealedHeader>),
        ("decode_update", canonical::<UpdateMsg>),
        ("decode_block", canonical::<Block<Unchecked>>),
        ("decode_compact_block", canonical::<CompactBlock>),
    ];
    let mut accepted = 0;
    for (target, run) in targets {
        let dir = swarm_chain::testkit::fuzz_corpus_dir(target);
        let entries = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{dir:?}: {e}"));
        let mut n = 0;
        for e in entries {
            let bytes = std::fs::read(e.unwrap().path()).unwrap();
            run(&bytes);
            n += 1;
        }
        assert!(n > 0, "no seeds for {target}");
        accepted += n;
    }
    assert!(accepted >= 8);
}

/// Regenerates the seed corpora (run by hand:
/// `cargo test --release -p swarm-chain --test encoding -- --ignored write_fuzz_corpus`).
#[test]
#[ignore = "writes into fuzz/corpus; run by hand to regenerate the seeds"]
fn write_fuzz_corpus() {
    let g = tiny();
    let mut view = swarm_chain::testkit::MemView::new(&g);
    let b1 = swarm_chain::testkit::block_on(
        &g,
        &view,
        g.header(),
        swarm_chain::testkit::msgs(&g, g.chain_id().into(), 2),
    );
    let h1 = swarm_chain::testkit::accept(&g, &mut view, b1.clone());
    let b2 = swarm_chain::testkit::block_on(
        &g,
        &view,
        &h1,
        swarm_chain::testkit::msgs(&g, h1.hash(), 4),
    );
    let write = |target: &str, name: &str, bytes: &[u8]| {
        let dir = swarm_chain::testkit::fuzz_corpus_dir(target);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(name), bytes).unwrap();
    };
    write("decode_header", "genesis", &g.header().to_bytes());
    write("decode_header", "block1", &b1.header().to_bytes());
    write("decode_update", "msg1", &b1.msgs()[0].encode());
    write("decode_update", "msg2", &b2.msgs()[3].encode());
    write("decode_block", "genesis", &g.block().encode());
    write("decode_block", "block1", &b1.encode());
    write("decode_block", "block2-max-size", &b2.encode());
    write("decode_compact_block", "block1", &b1.to_compact().encode());
    write("decode_compact_block", "block2", &b2.to_compact().encode());
}
