//! Sync-protocol payloads: every request and response round-trips bit-exactly, and
//! arbitrary or mutated bytes are rejected (or decode to a canonical value) without panics
//! or allocations by claimed lengths.

#![allow(clippy::unwrap_used)]

mod support;
use swarm_chain::state::ModelState;
use swarm_chain::testkit as kit;

use proptest::prelude::*;
use swarm_chain::{
    Block, BlockHash, DecodeLimits, Genesis, Header, ModelRoot, MsgId, MsgsRoot, SealedHeader,
    UpdateMsg,
};
use swarm_consensus::CompactTarget;
use swarm_consensus::work::Work;
use swarm_node::wire::{
    ErrorCode, MAX_GET_BLOCKS, MAX_HEADERS, MAX_LOCATOR, Request, Response, Status,
};

fn genesis() -> &'static Genesis {
    static G: std::sync::OnceLock<Genesis> = std::sync::OnceLock::new();
    G.get_or_init(kit::genesis)
}

fn limits() -> DecodeLimits {
    genesis().decode_limits()
}

fn msgs(seed: u64, n: usize) -> Vec<UpdateMsg> {
    kit::updates(genesis(), BlockHash::from_bytes([seed as u8; 32]), seed, n)
}

prop_compose! {
    fn arb_hash()(b in any::<[u8; 32]>()) -> [u8; 32] { b }
}

prop_compose! {
    fn arb_header()(
        height in any::<u64>(), parent in arb_hash(), ts in any::<u64>(), target in any::<u32>(),
        mr in arb_hash(), md in arb_hash(), count in any::<u32>(), body in any::<u32>(),
        miner in arb_hash(), nonce in any::<u64>(),
    ) -> SealedHeader {
        Header {
            version: swarm_chain::header::HEADER_VERSION,
            height,
            parent: BlockHash::from_bytes(parent),
            timestamp_ms: ts,
            target: CompactTarget(target),
            msgs_root: MsgsRoot::from_bytes(mr),
            model_root: ModelRoot::from_bytes(md),
            update_count: count,
            body_bytes: body,
            miner,
            nonce,
        }
        .seal()
    }
}

prop_compose! {
    fn arb_status()(
        g in arb_hash(), t in arb_hash(), height in any::<u64>(), w in arb_hash(),
        anchor in any::<u64>(),
    ) -> Status {
        Status {
            genesis: BlockHash::from_bytes(g),
            tip: BlockHash::from_bytes(t),
            height,
            total_work: Work::from_be_bytes(w),
            anchor,
        }
    }
}

fn arb_request() -> impl Strategy<Value = Request> {
    prop_oneof![
        arb_status().prop_map(Request::Status),
        (
            prop::collection::vec(arb_hash(), 0..=MAX_LOCATOR),
            0..=MAX_HEADERS
        )
            .prop_map(|(l, max)| Request::GetHeaders {
                locator: l.into_iter().map(BlockHash::from_bytes).collect(),
                max,
            }),
        prop::collection::vec(arb_hash(), 0..=MAX_GET_BLOCKS).prop_map(|h| Request::GetBlocks {
            hashes: h.into_iter().map(BlockHash::from_bytes).collect(),
        }),
        prop::collection::vec(arb_hash(), 0..=8).prop_map(|ids| Request::GetUpdates {
            ids: ids.into_iter().map(MsgId::from_bytes).collect(),
        }),
        arb_hash().prop_map(|b| Request::GetState {
            block: BlockHash::from_bytes(b),
        }),
        (0u64..1000).prop_map(|seed| Request::Stem(Box::new(msgs(seed, 1).remove(0)))),
    ]
}

fn arb_response() -> impl Strategy<Value = Response> {
    prop_oneof![
        arb_status().prop_map(Response::Status),
        prop::collection::vec(arb_header(), 0..40).prop_map(Response::Headers),
        prop::collection::vec((arb_header(), 0u64..1000, 0usize..3), 0..4).prop_map(|bs| {
            Response::Blocks(
                bs.into_iter()
                    .map(|(h, seed, n)| Block::new(h, msgs(seed, n)))
                    .collect(),
            )
        }),
        (0u64..1000, 0usize..5).prop_map(|(seed, n)| Response::Updates(msgs(seed, n))),
        prop_oneof![
            Just(ErrorCode::Malformed),
            Just(ErrorCode::Internal),
            Just(ErrorCode::Busy),
            Just(ErrorCode::WrongGenesis),
            Just(ErrorCode::Unavailable)
        ]
        .prop_map(Response::Error),
        any::<u32>().prop_map(|seed| {
            // A state of the genesis model's size (the decoder takes no other).
            let n = limits().param_count as usize;
            let params = (0..n)
                .map(|i| ((i as u32 ^ seed) % 1000) as f32 / 7.0)
                .collect();
            let state = ModelState::genesis(params, &genesis().config().server_optimizer).unwrap();
            Response::State(state)
        }),
        Just(Response::Taken),
    ]
}

fn mutate(mut bytes: Vec<u8>, flips: &[(usize, u8)], cut: Option<usize>, extra: &[u8]) -> Vec<u8> {
    for (i, x) in flips {
        if !bytes.is_empty() {
            let n = bytes.len();
            bytes[i % n] ^= x;
        }
    }
    if let Some(c) = cut {
        bytes.truncate(c % (bytes.len() + 1));
    }
    bytes.extend_from_slice(extra);
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn request_round_trip(r in arb_request()) {
        let bytes = r.encode();
        let back = Request::decode(&bytes, &limits()).unwrap();
        prop_assert_eq!(&back, &r);
        prop_assert_eq!(back.encode(), bytes);
    }

    #[test]
    fn response_round_trip(r in arb_response()) {
        let bytes = r.encode();
        let back = Response::decode(&bytes, &limits()).unwrap();
        // Bit-exact equality through the encoding (f32 NaN payloads included).
        prop_assert_eq!(back.encode(), bytes);
        prop_assert_eq!(back, r);
    }

    #[test]
    fn mutated_payloads_are_rejected_or_canonical(
        r in arb_response(), q in arb_request(),
        flips in prop::collection::vec((any::<usize>(), 1u8..), 0..4),
        cut in prop::option::of(any::<usize>()),
        extra in prop::collection::vec(any::<u8>(), 0..3),
    ) {
        let b = mutate(r.encode(), &flips, cut, &extra);
        if let Ok(v) = Response::decode(&b, &limits()) {
            prop_assert_eq!(v.encode(), b);
        }
        let b = mutate(q.encode(), &flips, cut, &extra);
        if let Ok(v) = Request::decode(&b, &limits()) {
            prop_assert_eq!(v.encode(), b);
        }
    }

    #[test]
    fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        if let Ok(v) = Request::decode(&bytes, &limits()) {
            prop_assert_eq!(v.encode(), bytes.clone());
        }
        if let Ok(v) = Response::decode(&bytes, &limits()) {
            prop_assert_eq!(v.encode(), bytes);
        }
    }
}

#[test]
fn trailing_bytes_and_unknown_tags_are_rejected() {
    let mut b = Request::GetBlocks { hashes: vec![] }.encode();
    b.push(0);
    assert!(Request::decode(&b, &limits()).is_err());
    assert!(Request::decode(&[9], &limits()).is_err());
    assert!(Response::decode(&[9], &limits()).is_err());
    assert!(
        Response::decode(&[4, 99, 0], &limits()).is_err(),
        "unknown error code"
    );
    assert!(Request::decode(&[], &limits()).is_err());
}

#[test]
fn oversized_counts_are_rejected_before_allocating() {
    // A locator claiming u32::MAX hashes with none present.
    let mut b = vec![1u8];
    b.extend_from_slice(&u32::MAX.to_le_bytes());
    let e = Request::decode(&b, &limits()).unwrap_err().to_string();
    assert!(e.contains("locator"), "{e}");
    // One over each bound.
    let too_many = Request::GetHeaders {
        locator: vec![BlockHash::ZERO; MAX_LOCATOR + 1],
        max: 1,
    };
    assert!(Request::decode(&too_many.encode(), &limits()).is_err());
    let too_far = Request::GetHeaders {
        locator: vec![],
        max: MAX_HEADERS + 1,
    };
    assert!(Request::decode(&too_far.encode(), &limits()).is_err());
    let ids = Request::GetUpdates {
        ids: vec![MsgId::ZERO; limits().max_updates as usize + 1],
    };
    assert!(Request::decode(&ids.encode(), &limits()).is_err());
    // A block length prefix over max_block_bytes.
    let mut b = vec![2u8];
    b.extend_from_slice(&1u32.to_le_bytes());
    b.extend_from_slice(&(limits().max_block_bytes + 1).to_le_bytes());
    let e = Response::decode(&b, &limits()).unwrap_err().to_string();
    assert!(e.contains("block bytes"), "{e}");
}

// ------------------------------------------------------------------ compact blocks

mod compact {
    use super::kit;
    use swarm_chain::blocktree::Chain;
    use swarm_chain::{Disposition, Encode};
    use swarm_node::NodeError;
    use swarm_node::compact::{Partial, check};

    fn block() -> (swarm_chain::Block, swarm_chain::DecodeLimits) {
        let dir = tempfile::tempdir().unwrap();
        let mut chain = Chain::open(dir.path(), kit::genesis()).unwrap();
        kit::grow(&mut chain, 2, 5);
        let b = chain.block_at(2).unwrap().unwrap().into_unchecked();
        (b, chain.genesis().decode_limits())
    }

    fn disposition(e: NodeError) -> Disposition {
        match e {
            NodeError::Chain(c) => c.disposition(),
            other => panic!("not a chain error: {other}"),
        }
    }

    #[test]
    fn checked_compact_rebuilds_from_pieces() {
        let (b, limits) = block();
        let c = b.to_compact();
        // Header + count + 32 bytes per update, whatever the update size.
        assert_eq!(
            c.encoded_len(),
            swarm_chain::HEADER_LEN + 4 + 32 * b.msgs().len()
        );
        check(&c, &limits).unwrap();
        let msgs = b.msgs().to_vec();
        let mut p = Partial::new(c);
        assert_eq!(p.missing().len(), msgs.len());
        // The "mempool" has the first message, plus one that is not in the block.
        let stranger = kit::updates(&kit::genesis(), b.header().parent, 999, 1);
        assert_eq!(p.fill(msgs[..1].iter().cloned().chain(stranger)), 1);
        assert_eq!(p.missing(), b.msg_ids()[1..].to_vec());
        assert!(p.take_block().is_none());
        // The peer answers the rest.
        assert_eq!(p.fill(msgs[1..].iter().cloned()), msgs.len() - 1);
        assert_eq!(p.take_block().unwrap(), b);
    }

    #[test]
    fn mangled_compact_blocks_are_mutated_not_invalid() {
        let (b, limits) = block();
        let mut swapped = b.to_compact();
        swapped.ids.swap(0, 1);
        assert_eq!(
            disposition(check(&swapped, &limits).unwrap_err()),
            Disposition::Mutated
        );
        let mut short = b.to_compact();
        short.ids.pop();
        let e = check(&short, &limits).unwrap_err();
        assert!(e.to_string().contains("updates"), "{e}");
        assert_eq!(disposition(e), Disposition::Mutated);
        let mut h = b.header().unseal();
        h.body_bytes += 1;
        let wrong_size = swarm_chain::CompactBlock {
            header: h.seal(),
            ids: b.msg_ids(),
        };
        assert_eq!(
            disposition(check(&wrong_size, &limits).unwrap_err()),
            Disposition::Mutated
        );
    }
}
