//! The int8, top-k and rand-k update codecs as consensus rules: messages round-trip through their
//! bytes, a block of them validates and its state is computed from the decoded values, and
//! every way a payload can be wrong is refused with its own error (decoding: a scale that
//! is negative, infinite or NaN, the byte -128, a top-k index out of order or past the
//! model, a payload of another codec's length; validation: a message in another codec, a
//! payload byte changed after signing).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use swarm_chain::codec::UpdateCodec;
use swarm_chain::encode::{Decode, DecodeLimits, Encode};
use swarm_chain::testkit::{
    DIM, MemView, accept, block_on, commit_body_and_state, key, next_ts, parts, reject, tiny_with,
    update_vec,
};
use swarm_chain::update::{MSG_FIXED_BYTES, msg_encoded_len};
use swarm_chain::{ChainError, Genesis, GenesisConfig, UpdateMsg, apply_updates};

const CHUNK: u32 = 16;
const INT8: UpdateCodec = UpdateCodec::Int8 { chunk: CHUNK };

/// The tiny genesis with int8 updates (its size limits as the f32 chain's, so an f32
/// message is not refused for its size alone).
fn int8_genesis() -> Genesis {
    tiny_with(|c| c.codec = INT8)
}

/// The limits the int8 fuzz target uses (this genesis's).
const LIMITS: DecodeLimits = DecodeLimits {
    param_count: DIM as u32,
    max_updates: 4,
    max_msg_bytes: 444,
    max_block_bytes: 1948,
    max_shares: 0,
    codec: INT8,
};

fn int8_msg(g: &Genesis, seed: u64) -> UpdateMsg {
    UpdateMsg::sign_with(
        parts(g, g.header().hash(), seed, update_vec(seed)),
        INT8,
        &key(seed),
    )
}

/// Offset of the first payload byte (after chain id, base, pseudonym and the length).
const PAYLOAD: usize = 32 * 3 + 4;

#[test]
fn fuzz_limits_are_the_int8_genesis() {
    assert_eq!(LIMITS, int8_genesis().decode_limits());
}

#[test]
fn an_int8_message_is_a_quarter_of_the_payload_and_round_trips() {
    let g = int8_genesis();
    let m = int8_msg(&g, 1);
    let bytes = m.encode();
    let scales = DIM.div_ceil(CHUNK as usize);
    assert_eq!(bytes.len(), MSG_FIXED_BYTES + 4 * scales + DIM);
    assert_eq!(bytes.len(), msg_encoded_len(&INT8, DIM, 0));
    let d = UpdateMsg::decode(&bytes, &g.decode_limits()).unwrap();
    assert_eq!(d, m);
    assert_eq!(d.encode(), bytes);
    assert_eq!(d.codec(), INT8);
    d.verify_signature().unwrap();
    // The message carries what its payload decodes to, within half a step of the input.
    let input = update_vec(1);
    for (chunk, (xs, ys)) in input
        .chunks(CHUNK as usize)
        .zip(m.update().chunks(CHUNK as usize))
        .enumerate()
    {
        let step = xs.iter().fold(0.0f32, |a, x| a.max(x.abs())) / 127.0;
        for (x, y) in xs.iter().zip(ys) {
            assert!((x - y).abs() <= 0.5001 * step, "chunk {chunk}: {x} vs {y}");
        }
    }
}

#[test]
fn a_block_of_int8_updates_validates_on_its_decoded_values() {
    let g = int8_genesis();
    let mut view = MemView::new(&g);
    let msgs: Vec<_> = (1..=3).map(|s| int8_msg(&g, s)).collect();
    let block = block_on(&g, &view, g.header(), msgs);
    let h = accept(&g, &mut view, block.clone());
    // In block order (the template orders by MsgId).
    let expected = apply_updates(
        &g,
        1,
        &view.state_of(&g.header().hash()),
        block.msgs(),
        |_| None,
    )
    .unwrap();
    assert_eq!(h.model_root, expected.model_root());
    // The block's bytes decode to the same block under the genesis limits.
    let again = swarm_chain::Block::decode(&block.encode(), &g.decode_limits()).unwrap();
    assert_eq!(again.msgs(), block.msgs());
}

#[test]
fn an_f32_message_in_an_int8_block_is_wrong_codec() {
    let g = int8_genesis();
    let view = MemView::new(&g);
    let good = block_on(&g, &view, g.header(), vec![int8_msg(&g, 1)]);
    let f32_msg = UpdateMsg::sign(parts(&g, g.header().hash(), 2, update_vec(2)), &key(2));
    let (h, mut msgs) = good.into_parts();
    msgs.push(f32_msg);
    let mut header = h.unseal();
    header.timestamp_ms = next_ts(g.header());
    let bad = commit_body_and_state(&g, &view.state_of(&g.header().hash()), header, msgs);
    let e = reject(&g, &view, bad);
    assert!(
        matches!(&e, ChainError::WrongCodec { index: 1, got, expected }
            if got == "f32" && expected == "int8/16"),
        "{e}"
    );
}

#[test]
fn each_bad_int8_payload_is_refused_with_its_own_error() {
    let g = int8_genesis();
    let limits = g.decode_limits();
    let bytes = int8_msg(&g, 3).encode();
    let scale_at = |i: usize| PAYLOAD + 4 * i;
    let q_at = |j: usize| PAYLOAD + 4 * DIM.div_ceil(CHUNK as usize) + j;
    for (name, bits) in [
        ("negative", (-1.0f32).to_bits()),
        ("minus zero", (-0.0f32).to_bits()),
        ("infinite", f32::INFINITY.to_bits()),
        ("nan", f32::NAN.to_bits()),
    ] {
        let mut b = bytes.clone();
        b[scale_at(2)..scale_at(2) + 4].copy_from_slice(&bits.to_le_bytes());
        let e = UpdateMsg::decode(&b, &limits).unwrap_err();
        assert!(
            matches!(e, ChainError::EncodedScale { chunk: 2, bits: got } if got == bits),
            "{name}: {e}"
        );
    }
    let mut b = bytes.clone();
    b[q_at(5)] = 0x80;
    let e = UpdateMsg::decode(&b, &limits).unwrap_err();
    assert!(matches!(e, ChainError::EncodedQuant { index: 5 }), "{e}");

    // Another codec's payload length does not decode.
    let f32_bytes =
        UpdateMsg::sign(parts(&g, g.header().hash(), 4, update_vec(4)), &key(4)).encode();
    assert!(UpdateMsg::decode(&f32_bytes, &limits).is_err());
    assert!(UpdateMsg::decode(&bytes, &swarm_chain::testkit::tiny().decode_limits()).is_err());

    // A payload byte changed after signing decodes but is no longer the signed payload.
    let mut b = bytes;
    b[q_at(9)] ^= 0x01;
    let m = UpdateMsg::decode(&b, &limits).unwrap();
    assert!(matches!(
        m.verify_signature(),
        Err(ChainError::BadSignature { .. })
    ));
}

#[test]
fn genesis_refuses_an_int8_chunk_out_of_range() {
    for chunk in [0, swarm_chain::codec::MAX_INT8_CHUNK + 1] {
        let mut c: GenesisConfig = swarm_chain::testkit::tiny_config();
        c.codec = UpdateCodec::Int8 { chunk };
        let e = c.check().unwrap_err();
        assert!(
            matches!(
                &e,
                ChainError::GenesisField {
                    field: "codec.chunk",
                    ..
                }
            ),
            "{e}"
        );
    }
}

#[test]
fn a_genesis_without_codec_hashes_as_before_and_int8_changes_the_chain() {
    let f32_chain = swarm_chain::testkit::tiny();
    let explicit = tiny_with(|c| c.codec = UpdateCodec::F32);
    assert_eq!(f32_chain.chain_id(), explicit.chain_id());
    assert_ne!(int8_genesis().chain_id(), f32_chain.chain_id());
}

proptest! {
    #[test]
    fn int8_messages_round_trip_and_mutations_stay_canonical(
        values in prop::collection::vec(-4.0f32..4.0, DIM),
        flips in prop::collection::vec((any::<usize>(), 1u8..), 0..4),
    ) {
        let g = int8_genesis();
        let m = UpdateMsg::sign_with(parts(&g, g.header().hash(), 7, values), INT8, &key(7));
        let bytes = m.encode();
        let d = UpdateMsg::decode(&bytes, &LIMITS).unwrap();
        prop_assert_eq!(&d, &m);
        let mut mutated = bytes;
        for (at, x) in flips {
            let i = at % mutated.len();
            mutated[i] ^= x;
        }
        if let Ok(x) = UpdateMsg::decode(&mutated, &LIMITS) {
            prop_assert_eq!(x.encode(), mutated);
        }
    }
}

/// The codec targets' checked-in seeds decode canonically under their limits.
#[test]
fn codec_fuzz_seeds_decode_canonically() {
    for (target, limits) in [
        ("decode_update_int8", LIMITS),
        ("decode_update_top_k", TOP_K_LIMITS),
        ("decode_update_rand_k", RAND_K_LIMITS),
    ] {
        let mut accepted = 0;
        for e in std::fs::read_dir(swarm_chain::testkit::fuzz_corpus_dir(target)).unwrap() {
            let bytes = std::fs::read(e.unwrap().path()).unwrap();
            let m = UpdateMsg::decode(&bytes, &limits).unwrap();
            assert_eq!(m.encode(), bytes);
            accepted += 1;
        }
        assert!(accepted >= 2, "{target}");
    }
}

/// Regenerates the codec seeds (run by hand:
/// `cargo test --release -p swarm-chain --test codec -- --ignored write_codec_fuzz_corpus`).
#[test]
#[ignore = "writes into fuzz/corpus; run by hand to regenerate the seeds"]
fn write_codec_fuzz_corpus() {
    let int8 = int8_genesis();
    let top_k = tiny_with(|c| c.codec = TOP_K);
    let rand_k = tiny_with(|c| c.codec = RAND_K);
    let write = |target: &str, msgs: [UpdateMsg; 2]| {
        std::fs::create_dir_all(swarm_chain::testkit::fuzz_corpus_dir(target)).unwrap();
        for (i, m) in msgs.iter().enumerate() {
            std::fs::write(
                swarm_chain::testkit::fuzz_corpus_dir(target).join(format!("msg{}", i + 1)),
                m.encode(),
            )
            .unwrap();
        }
    };
    write(
        "decode_update_int8",
        [int8_msg(&int8, 1), int8_msg(&int8, 2)],
    );
    write(
        "decode_update_top_k",
        [top_k_msg(&top_k, 1), top_k_msg(&top_k, 2)],
    );
    write(
        "decode_update_rand_k",
        [rand_k_msg(&rand_k, 1), rand_k_msg(&rand_k, 2)],
    );
}

const TOP_K: UpdateCodec = UpdateCodec::TopK { k: 8, chunk: 4 };

/// The top-k fuzz target's limits (the tiny genesis with [`TOP_K`]).
const TOP_K_LIMITS: DecodeLimits = DecodeLimits {
    codec: TOP_K,
    ..LIMITS
};

fn top_k_msg(g: &Genesis, seed: u64) -> UpdateMsg {
    UpdateMsg::sign_with(
        parts(g, g.header().hash(), seed, update_vec(seed)),
        TOP_K,
        &key(seed),
    )
}

#[test]
fn a_block_of_top_k_updates_validates_and_each_bad_index_is_refused() {
    let g = tiny_with(|c| c.codec = TOP_K);
    assert_eq!(g.decode_limits(), TOP_K_LIMITS);
    let mut view = MemView::new(&g);
    let msgs: Vec<_> = (1..=3).map(|s| top_k_msg(&g, s)).collect();
    // Eight values kept of 64, the rest +0.0; 8 x 4 index bytes + 2 scales + 8 bytes.
    assert_eq!(
        msgs[0].update().iter().filter(|x| x.to_bits() != 0).count(),
        8
    );
    assert_eq!(msgs[0].encode().len(), MSG_FIXED_BYTES + 32 + 8 + 8);
    let block = block_on(&g, &view, g.header(), msgs);
    accept(&g, &mut view, block);

    let bytes = top_k_msg(&g, 4).encode();
    let index = |b: &mut Vec<u8>, j: usize, i: u32| {
        b[PAYLOAD + 4 * j..PAYLOAD + 4 * j + 4].copy_from_slice(&i.to_le_bytes());
    };
    let first = u32::from_le_bytes(bytes[PAYLOAD..PAYLOAD + 4].try_into().unwrap());
    for (name, j, i) in [
        ("past param_count", 7, DIM as u32),
        ("repeated", 1, first),
        ("descending", 1, 0),
    ] {
        let mut b = bytes.clone();
        if name == "descending" {
            index(&mut b, 0, first.max(1));
        }
        index(&mut b, j, i);
        let e = UpdateMsg::decode(&b, &TOP_K_LIMITS).unwrap_err();
        assert!(
            matches!(e, ChainError::EncodedIndex { position, index }
                if position == j as u64 && index == i),
            "{name}: {e}"
        );
    }
}

#[test]
fn genesis_refuses_a_top_k_or_rand_k_beyond_the_model() {
    let k = DIM as u32 + 1;
    for codec in [
        UpdateCodec::TopK { k, chunk: 4 },
        UpdateCodec::RandK { k, chunk: 4 },
    ] {
        let mut c: GenesisConfig = swarm_chain::testkit::tiny_config();
        c.codec = codec;
        let e = c.check().unwrap_err();
        assert!(
            matches!(
                &e,
                ChainError::GenesisField {
                    field: "codec.k",
                    ..
                }
            ),
            "{codec}: {e}"
        );
    }
}

const RAND_K: UpdateCodec = UpdateCodec::RandK { k: 8, chunk: 4 };

/// The rand-k fuzz target's limits (the tiny genesis with [`RAND_K`]).
const RAND_K_LIMITS: DecodeLimits = DecodeLimits {
    codec: RAND_K,
    ..LIMITS
};

/// `update_vec` moved off zero, so that every kept value decodes to a nonzero one.
fn rand_k_msg(g: &Genesis, seed: u64) -> UpdateMsg {
    let values = update_vec(seed).iter().map(|x| x + 1.0 / 128.0).collect();
    UpdateMsg::sign_with(
        parts(g, g.header().hash(), seed, values),
        RAND_K,
        &key(seed),
    )
}

#[test]
fn a_block_of_rand_k_updates_shares_the_base_mask_and_the_median_keeps_it() {
    let g = tiny_with(|c| {
        c.codec = RAND_K;
        c.aggregation = swarm_chain::aggregate::AggregationRule::Median;
    });
    assert_eq!(g.decode_limits(), RAND_K_LIMITS);
    let mut view = MemView::new(&g);
    let msgs: Vec<_> = (1..=3).map(|s| rand_k_msg(&g, s)).collect();
    let mask = swarm_chain::codec::rand_k_mask(&g.header().hash(), DIM, 8);
    for m in &msgs {
        // No indices on the wire: 2 scales + 8 bytes.
        assert_eq!(m.encode().len(), MSG_FIXED_BYTES + 8 + 8);
        for (j, x) in m.update().iter().enumerate() {
            let on_mask = mask.binary_search(&(j as u32)).is_ok();
            assert_eq!(on_mask, x.to_bits() != 0, "value {j}");
        }
    }
    // The median of three updates on one mask moves every masked value (top-k's median
    // of three different supports would be zero almost everywhere).
    let before = view.state_of(&g.header().hash()).params().to_vec();
    let block = block_on(&g, &view, g.header(), msgs);
    let hash = block.header().hash();
    accept(&g, &mut view, block);
    let after = view.state_of(&hash).params().to_vec();
    let moved: Vec<u32> = (0..DIM as u32)
        .filter(|&j| before[j as usize].to_bits() != after[j as usize].to_bits())
        .collect();
    assert_eq!(moved, mask);

    // A rand-k payload is the int8 one without indices: its checks are int8's.
    let bytes = rand_k_msg(&g, 4).encode();
    let mut b = bytes.clone();
    b[PAYLOAD..PAYLOAD + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(
        UpdateMsg::decode(&b, &RAND_K_LIMITS),
        Err(ChainError::EncodedScale { chunk: 0, .. })
    ));
    let mut b = bytes;
    b[PAYLOAD + 8 + 3] = 0x80;
    assert!(matches!(
        UpdateMsg::decode(&b, &RAND_K_LIMITS),
        Err(ChainError::EncodedQuant { index: 3 })
    ));
}
