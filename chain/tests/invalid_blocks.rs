//! The invalid-block catalogue (after Bitcoin Core's feature_block.py): for each rule, the
//! smallest block that breaks only that rule, its specific error and its disposition. The
//! builder makes a valid block on the tiny genesis, then changes one thing and re-mines.
//! The last tests drive the same blocks through the store-backed `Chain`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::type_complexity)]

use swarm_chain::block::body_encoded_len;
use swarm_chain::blocktree::{Accepted, Chain};
use swarm_chain::encode::{Decode, Encode};
use swarm_chain::testkit::*;
use swarm_chain::validate::validate_block;
use swarm_chain::{
    Block, BlockHash, ChainError, ChainId, Disposition, Genesis, Header, SealedHeader, Unchecked,
    UpdateMsg,
};
use swarm_consensus::CompactTarget;

/// Genesis, a view holding it and block 1 (so rules about ancestors have one to use).
fn setup() -> (Genesis, MemView, SealedHeader) {
    let g = tiny();
    let mut view = MemView::new(&g);
    let b1 = block_on(&g, &view, g.header(), msgs(&g, g.chain_id().into(), 2));
    let h1 = accept(&g, &mut view, b1);
    (g, view, h1)
}

fn assert_disposition(e: &ChainError, d: Disposition) {
    assert_eq!(e.disposition(), d, "{e}");
}

#[test]
fn valid_blocks_chain_and_template_round_trip() {
    let (g, mut view, h1) = setup();
    let b2 = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 3));
    let bytes = b2.encode();
    let decoded = Block::<Unchecked>::decode(&bytes, &g.decode_limits()).unwrap();
    assert_eq!(decoded, b2);
    let h2 = accept(&g, &mut view, decoded);
    assert_eq!(h2.height, 2);
    // The state is parent state + the mean of the updates (sgd, lr 1).
    let s1 = view.state_of(&h1.hash());
    let s2 = view.state_of(&h2.hash());
    assert_ne!(s1.model_root(), s2.model_root());
    assert_eq!(s2.model_root(), h2.model_root);
}

#[test]
fn bad_proof_of_work() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let (h, body) = b.into_parts();
    let b = Block::new(unmine(h.unseal()), body);
    let e = reject(&g, &view, b);
    assert!(matches!(e, ChainError::BadProofOfWork { .. }), "{e}");
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn wrong_target() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let b = remine(b, |h| h.target = CompactTarget(0x2000_ffff));
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::WrongTarget { got: CompactTarget(0x2000_ffff), expected } if expected == h1.target),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // A target that is not a canonical compact encoding is refused before anything else.
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let (h, body) = b.into_parts();
    let mut h = h.unseal();
    h.target = CompactTarget(0x2100_7fff); // 33-byte size, same value range: non-canonical
    let e = reject(&g, &view, Block::new(h.seal(), body));
    assert!(matches!(e, ChainError::Consensus(_)), "{e}");
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn timestamp_too_old() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    // Median of {genesis, h1} (upper middle) is h1's time: equal is too old.
    let b = remine(b, |h| h.timestamp_ms = h1.timestamp_ms);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::TimestampTooOld { got, median } if got == median),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn timestamp_too_far_ahead_is_transient_and_accepted_later() {
    let (g, view, h1) = setup();
    let drift = g.config().difficulty.max_future_drift_ms;
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let ts = b.header().timestamp_ms;
    let now = ts - drift - 1;
    let e = match validate_block(&g, &view, b.clone(), now) {
        Err(r) => r.error,
        Ok(_) => panic!("accepted"),
    };
    assert!(
        matches!(e, ChainError::TimestampTooFarAhead { got, max } if got == ts && max == ts - 1),
        "{e}"
    );
    assert_disposition(&e, Disposition::Transient);
    assert!(validate_block(&g, &view, b, now + 1).is_ok());
}

#[test]
fn wrong_height() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let b = remine(b, |h| h.height = 3);
    let e = reject(&g, &view, b);
    assert!(
        matches!(
            e,
            ChainError::WrongHeight {
                got: 3,
                expected: 2
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn unknown_parent_is_transient() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let stranger = BlockHash::from_bytes([7; 32]);
    let b = remine(b, |h| h.parent = stranger);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::UnknownParent { parent } if parent == stranger),
        "{e}"
    );
    assert_disposition(&e, Disposition::Transient);
}

#[test]
fn bad_msgs_root_is_mutated() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 2));
    let b = remine(b, |h| {
        h.msgs_root = swarm_chain::MsgsRoot::from_bytes([1; 32]);
    });
    let e = reject(&g, &view, b);
    assert!(matches!(e, ChainError::MsgsRootMismatch { .. }), "{e}");
    assert_disposition(&e, Disposition::Mutated);
    // Reordering the body (same ids, same count, same size) changes the root too.
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 2));
    let (h, mut body) = b.into_parts();
    body.swap(0, 1);
    let e = reject(&g, &view, Block::new(h, body));
    assert!(matches!(e, ChainError::MsgsRootMismatch { .. }), "{e}");
}

#[test]
fn wrong_update_count_is_mutated() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 2));
    let b = remine(b, |h| h.update_count = 3);
    let e = reject(&g, &view, b);
    assert!(
        matches!(
            e,
            ChainError::UpdateCountMismatch {
                got: 2,
                expected: 3
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Mutated);
}

#[test]
fn wrong_body_bytes_is_mutated() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let real = b.header().body_bytes;
    let b = remine(b, |h| h.body_bytes = real - 1);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::BodyBytesMismatch { got, expected } if got == u64::from(real) && expected == real - 1),
        "{e}"
    );
    assert_disposition(&e, Disposition::Mutated);
}

#[test]
fn too_few_updates() {
    let g = tiny_with(|c| c.limits.min_updates = 2);
    let view = MemView::new(&g);
    let parent = *g.header();
    let state = g.state().clone();
    let one = msgs(&g, parent.hash(), 1);
    let t =
        swarm_chain::build_template(&g, &view, &parent, &state, msgs(&g, parent.hash(), 2), NOW)
            .unwrap();
    let b = commit_body_and_state(&g, &state, t.header, one);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::TooFewUpdates { got: 1, min: 2 }),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // The template refuses to build it as well.
    let e =
        swarm_chain::build_template(&g, &view, &parent, &state, msgs(&g, parent.hash(), 1), NOW)
            .unwrap_err();
    assert!(
        matches!(e, ChainError::TooFewUpdates { got: 1, min: 2 }),
        "{e}"
    );
}

#[test]
fn too_many_updates() {
    // Room for 5 messages by size, but max_updates 4.
    let g = tiny_with(|c| c.limits.max_block_bytes = 168 + 4 + 5 * 444);
    let view = MemView::new(&g);
    let parent = *g.header();
    let t = swarm_chain::build_template(
        &g,
        &view,
        &parent,
        g.state(),
        msgs(&g, parent.hash(), 5),
        NOW,
    )
    .unwrap();
    assert_eq!(t.msgs.len(), 4, "the template stops at max_updates");
    let b = commit_body_and_state(&g, g.state(), t.header, msgs(&g, parent.hash(), 5));
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::TooManyUpdates { got: 5, max: 4 }),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn duplicate_message() {
    let (g, view, h1) = setup();
    let m = msg(&g, h1.hash(), 1);
    let b = block_on(&g, &view, &h1, vec![m.clone()]);
    let b = commit_body_and_state(
        &g,
        &view.state_of(&h1.hash()),
        b.header().unseal(),
        vec![m.clone(), m],
    );
    let e = reject(&g, &view, b);
    assert!(matches!(e, ChainError::DuplicateMsg { .. }), "{e}");
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn duplicate_pseudonym() {
    let (g, view, h1) = setup();
    let a = msg(&g, h1.hash(), 1);
    let b2 = UpdateMsg::sign(parts(&g, h1.hash(), 2, update_vec(2)), &key(1));
    assert_eq!(a.pseudonym(), b2.pseudonym());
    assert_ne!(a.id(), b2.id());
    let t = block_on(&g, &view, &h1, vec![a.clone()]);
    let b = commit_body_and_state(
        &g,
        &view.state_of(&h1.hash()),
        t.header().unseal(),
        vec![a, b2],
    );
    let e = reject(&g, &view, b);
    assert!(matches!(e, ChainError::DuplicatePseudonym { .. }), "{e}");
    assert_disposition(&e, Disposition::Invalid);
}

/// A block on `h1` carrying `bad` (one message that breaks a per-message rule) and one
/// valid message, whose header commits to its body and to the state it implies (when it
/// has one), so only the message rule is broken.
fn block_with(g: &Genesis, view: &MemView, h1: &SealedHeader, bad: UpdateMsg) -> Block<Unchecked> {
    let good = msg(g, h1.hash(), 50);
    let t = block_on(g, view, h1, vec![good.clone()]);
    commit_body_and_state(
        g,
        &view.state_of(&h1.hash()),
        t.header().unseal(),
        vec![good, bad],
    )
}

#[test]
fn wrong_chain_id() {
    let (g, view, h1) = setup();
    let mut p = parts(&g, h1.hash(), 1, update_vec(1));
    p.chain_id = ChainId::from_bytes([9; 32]);
    let bad = UpdateMsg::sign(p, &key(1));
    let e = reject(&g, &view, block_with(&g, &view, &h1, bad));
    assert!(
        matches!(e, ChainError::WrongChainId { index: 1, .. }),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn stale_and_foreign_base() {
    let (g, mut view, h1) = setup();
    let b2 = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let h2 = accept(&g, &mut view, b2);
    // staleness_blocks = 1: a base of h1 (the parent's parent) is fine on h2 ...
    let ok = block_on(&g, &view, &h2, vec![msg(&g, h1.hash(), 1)]);
    assert!(validate_block(&g, &view, ok, NOW).is_ok());
    // ... genesis (two back) is stale ...
    let stale = msg(&g, g.header().hash(), 2);
    let good = msg(&g, h2.hash(), 3);
    let t = block_on(&g, &view, &h2, vec![good.clone()]);
    let b = commit_body_and_state(
        &g,
        &view.state_of(&h2.hash()),
        t.header().unseal(),
        vec![good, stale],
    );
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::StaleBase { index: 1, got, parent, staleness: 1 } if got == g.header().hash() && parent == h2.hash()),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // ... and so is a hash from nowhere.
    let foreign = msg(&g, BlockHash::from_bytes([3; 32]), 4);
    let e = reject(&g, &view, block_with(&g, &view, &h1, foreign));
    assert!(matches!(e, ChainError::StaleBase { index: 1, .. }), "{e}");
}

#[test]
fn bad_signature() {
    let (g, view, h1) = setup();
    let (p, mut sig) = msg(&g, h1.hash(), 1).into_parts();
    sig[5] ^= 1;
    let bad = UpdateMsg::from_parts(p.clone(), sig);
    let e = reject(&g, &view, block_with(&g, &view, &h1, bad.clone()));
    assert!(
        matches!(e, ChainError::BadSignature { id } if id == bad.id()),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // A valid signature by another key than the pseudonym's.
    let mut p2 = p;
    p2.samples += 1;
    let other = UpdateMsg::sign(p2.clone(), &key(77));
    let forged = UpdateMsg::from_parts(
        swarm_chain::UpdateParts {
            pseudonym: key(1).verifying_key().to_bytes(),
            ..p2
        },
        *other.signature(),
    );
    let e = reject(&g, &view, block_with(&g, &view, &h1, forged));
    assert!(matches!(e, ChainError::BadSignature { .. }), "{e}");
}

#[test]
fn wrong_vector_length() {
    let (g, view, h1) = setup();
    let bad = UpdateMsg::sign(parts(&g, h1.hash(), 1, vec![0.01; DIM - 1]), &key(1));
    // Built in memory the block has a consistent header; validation names the length.
    let good = msg(&g, h1.hash(), 50);
    let t = block_on(&g, &view, &h1, vec![good.clone()]);
    let b = commit_body(t.header().unseal(), vec![good, bad]);
    let e = reject(&g, &view, b.clone());
    assert!(
        matches!(
            e,
            ChainError::UpdateLength {
                index: 1,
                got: 63,
                expected: 64
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // From the wire it never gets that far: the length prefix is refused before allocating.
    let e = Block::<Unchecked>::decode(&b.encode(), &g.decode_limits()).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::EncodedUpdateLength {
                got: 63,
                expected: 64
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Mutated);
}

#[test]
fn nan_and_infinite_values() {
    let (g, view, h1) = setup();
    for (pos, v) in [
        (0usize, f32::NAN),
        (17, f32::INFINITY),
        (63, f32::NEG_INFINITY),
    ] {
        let mut u = update_vec(1);
        u[pos] = v;
        let bad = UpdateMsg::sign(parts(&g, h1.hash(), 1, u), &key(1));
        let e = reject(&g, &view, block_with(&g, &view, &h1, bad));
        assert!(
            matches!(e, ChainError::NonFiniteUpdate { index: 1, position, .. } if position == pos),
            "{e}"
        );
        assert_disposition(&e, Disposition::Invalid);
    }
}

#[test]
fn norm_over_bound() {
    let (g, view, h1) = setup();
    // Norm exactly 10 (the bound) is allowed; just above is not.
    let mut u = vec![0.0f32; DIM];
    u[0] = 6.0;
    u[1] = 8.0;
    let at = UpdateMsg::sign(parts(&g, h1.hash(), 1, u.clone()), &key(1));
    assert!(validate_block(&g, &view, block_on(&g, &view, &h1, vec![at]), NOW).is_ok());
    u[2] = 0.01;
    let over = UpdateMsg::sign(parts(&g, h1.hash(), 1, u), &key(1));
    let e = reject(&g, &view, block_with(&g, &view, &h1, over));
    assert!(
        matches!(e, ChainError::NormTooLarge { index: 1, got, max } if got > 10.0 && max == 10.0),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

/// Rule 6c (genesis `max_norm_to_median`): genesis, a view and block 1 with the rule at 2.
fn setup_relative_norm() -> (Genesis, MemView, SealedHeader) {
    let g = tiny_with(|c| c.limits.max_norm_to_median = Some(2.0));
    let mut view = MemView::new(&g);
    let b1 = block_on(&g, &view, g.header(), msgs(&g, g.chain_id().into(), 2));
    let h1 = accept(&g, &mut view, b1);
    (g, view, h1)
}

/// `update_vec(seed)` scaled by `s` (its direction, `s` times its norm).
fn scaled(seed: u64, s: f32) -> Vec<f32> {
    update_vec(seed).into_iter().map(|x| x * s).collect()
}

#[test]
fn norm_outlier_beside_the_median() {
    let (g, mut view, h1) = setup_relative_norm();
    let m = |seed: u64, s: f32| {
        UpdateMsg::sign(parts(&g, h1.hash(), seed, scaled(seed, s)), &key(seed))
    };
    // Norms n1, n2, 2.5 x n3 (update_vec norms are within a few % of each other): the
    // third is over twice the median (n2) and under the absolute bound.
    let msgs3 = vec![m(1, 1.0), m(2, 1.0), m(3, 2.5)];
    let norms: Vec<f64> = msgs3
        .iter()
        .map(|x| swarm_chain::validate::l2_norm(x.update()))
        .collect();
    assert!(norms[2] < g.limits().max_update_norm, "{norms:?}");
    let t = block_on(&g, &view, &h1, vec![m(1, 1.0)]);
    let bad = commit_body_and_state(
        &g,
        &view.state_of(&h1.hash()),
        t.header().unseal(),
        msgs3.clone(),
    );
    let e = reject(&g, &view, bad);
    assert!(
        matches!(e, ChainError::NormOutlier { index: 2, got, max } if got > max && got == norms[2]),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // The same update at 1.5x passes: the rule is relative, not a tighter absolute bound.
    let ok = block_on(&g, &view, &h1, vec![m(1, 1.0), m(2, 1.0), m(4, 1.5)]);
    accept(&g, &mut view, ok);
    // The template drops the outlier and keeps the rest.
    let t = swarm_chain::build_template(
        &g,
        &view,
        &h1,
        &view.state_of(&h1.hash()),
        msgs3.clone(),
        next_ts(&h1),
    )
    .unwrap();
    let ids: Vec<_> = t.msgs.iter().map(UpdateMsg::id).collect();
    assert_eq!(ids.len(), 2, "{ids:?}");
    assert!(!ids.contains(&msgs3[2].id()));
    // Without the rule the same body is valid.
    let plain = tiny();
    let mut pview = MemView::new(&plain);
    let p1 = block_on(
        &plain,
        &pview,
        plain.header(),
        msgs(&plain, plain.chain_id().into(), 2),
    );
    let ph1 = accept(&plain, &mut pview, p1);
    let pm = |seed: u64, s: f32| {
        UpdateMsg::sign(parts(&plain, ph1.hash(), seed, scaled(seed, s)), &key(seed))
    };
    let fine = block_on(
        &plain,
        &pview,
        &ph1,
        vec![pm(1, 1.0), pm(2, 1.0), pm(3, 2.5)],
    );
    assert!(validate_block(&plain, &pview, fine, NOW).is_ok());
}

#[test]
fn relative_norm_bound_is_the_median_times_the_ratio() {
    use swarm_chain::validate::relative_norm_bound;
    assert_eq!(relative_norm_bound(&[], 2.0), 0.0);
    assert_eq!(relative_norm_bound(&[3.0], 2.0), 6.0);
    assert_eq!(relative_norm_bound(&[5.0, 1.0, 100.0], 2.0), 10.0);
    // Even count: the mean of the two middle values, whatever the input order.
    assert_eq!(relative_norm_bound(&[100.0, 2.0, 1.0, 4.0], 2.0), 6.0);
    assert_eq!(relative_norm_bound(&[4.0, 1.0, 2.0, 100.0], 3.0), 9.0);
}

#[test]
fn bad_stats() {
    let (g, view, h1) = setup();
    let mut p = parts(&g, h1.hash(), 1, update_vec(1));
    p.stats.success_rate = 1.5;
    let e = reject(
        &g,
        &view,
        block_with(&g, &view, &h1, UpdateMsg::sign(p, &key(1))),
    );
    assert!(
        matches!(
            e,
            ChainError::BadStats {
                field: "success_rate",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn wrong_model_root() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 2));
    let right = b.header().model_root;
    let wrong = swarm_chain::ModelRoot::from_bytes([4; 32]);
    let b = remine(b, |h| h.model_root = wrong);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::ModelRootMismatch { got, expected } if got == right && expected == wrong),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
}

#[test]
fn oversize_block_and_exactly_max_size() {
    // max_block_bytes = 1948 = 168 + 4 + 4 * 444: a block of 4 messages is exactly max.
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 4));
    assert_eq!(b.encode().len(), g.limits().max_block_bytes as usize);
    assert!(validate_block(&g, &view, b.clone(), NOW).is_ok());
    Block::<Unchecked>::decode(&b.encode(), &g.decode_limits()).unwrap();
    // One byte less allowed: the header's size claim is refused, and so are the raw bytes.
    let g = tiny_with(|c| c.limits.max_block_bytes = 1947);
    let e = reject(&g, &MemView::new(&g), b.clone());
    assert!(
        matches!(
            e,
            ChainError::BlockTooLarge {
                got: 1948,
                max: 1947
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    let e = Block::<Unchecked>::decode(&b.encode(), &g.decode_limits()).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::EncodedBlockTooLarge {
                got: 1948,
                max: 1947
            }
        ),
        "{e}"
    );
    assert_disposition(&e, Disposition::Mutated);
}

#[test]
fn trailing_bytes() {
    let (g, view, h1) = setup();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let mut bytes = b.encode();
    bytes.push(0);
    let e = Block::<Unchecked>::decode(&bytes, &g.decode_limits()).unwrap_err();
    assert!(matches!(e, ChainError::TrailingBytes { got: 1 }), "{e}");
    let mut m = b.msgs()[0].encode();
    m.push(0);
    let e = UpdateMsg::decode(&m, &g.decode_limits()).unwrap_err();
    assert!(
        matches!(e, ChainError::MsgTooLarge { got: 445, max: 444 }),
        "{e}"
    );
    let roomy = swarm_chain::DecodeLimits {
        max_msg_bytes: 445,
        ..g.decode_limits()
    };
    let e = UpdateMsg::decode(&m, &roomy).unwrap_err();
    assert!(matches!(e, ChainError::TrailingBytes { got: 1 }), "{e}");
}

#[test]
fn non_canonical_encodings() {
    let (g, view, h1) = setup();
    let lim = g.decode_limits();
    let b = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let bytes = b.encode();
    // A body count prefix beyond max_updates, refused before allocating.
    let mut big = bytes.clone();
    big[168..172].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = Block::<Unchecked>::decode(&big, &lim).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::EncodedTooManyUpdates {
                got: u32::MAX,
                max: 4
            }
        ),
        "{e}"
    );
    // A pseudonym written as y + p instead of y (the same curve point, a second spelling):
    // find a small y that is a valid point, then spell it non-canonically.
    let y = (2u8..19)
        .find(|&y| {
            let mut b = [0u8; 32];
            b[0] = y;
            ed25519_dalek::VerifyingKey::from_bytes(&b).is_ok()
        })
        .expect("some small y is on the curve");
    let mut spelled = [0xffu8; 32];
    spelled[0] = 0xed + y;
    spelled[31] = 0x7f;
    let msg_off = 172;
    let mut nc = bytes.clone();
    nc[msg_off + 64..msg_off + 96].copy_from_slice(&spelled);
    let e = Block::<Unchecked>::decode(&nc, &lim).unwrap_err();
    assert!(matches!(e, ChainError::NonCanonicalPseudonym { .. }), "{e}");
    // A header of the wrong version.
    let mut v2 = bytes.clone();
    v2[0] = 2;
    let e = Block::<Unchecked>::decode(&v2, &lim).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::HeaderVersion {
                got: 2,
                expected: 1
            }
        ),
        "{e}"
    );
    // Truncation anywhere is an error, never a panic.
    for cut in [0, 1, 167, 168, 171, 172, bytes.len() - 1] {
        assert!(
            Block::<Unchecked>::decode(&bytes[..cut], &lim).is_err(),
            "cut {cut}"
        );
    }
    // Every accepted encoding re-encodes to itself.
    let decoded = Block::<Unchecked>::decode(&bytes, &lim).unwrap();
    assert_eq!(decoded.encode(), bytes);
    assert_eq!(body_encoded_len(decoded.msgs()) + 168, bytes.len());
}

// ---- through the store-backed chain (`Chain`)

fn open_chain(g: &Genesis) -> (tempfile::TempDir, Chain) {
    let dir = tempfile::tempdir().unwrap();
    let chain = Chain::open(dir.path(), g.clone()).unwrap();
    (dir, chain)
}

#[test]
fn chain_rejections_leave_tip_and_store_unchanged() {
    let (g, view, h1) = setup();
    let (_dir, mut chain) = open_chain(&g);
    let b1 = block_on(
        &g,
        &MemView::new(&g),
        g.header(),
        msgs(&g, g.chain_id().into(), 2),
    );
    assert_eq!(b1.hash(), h1.hash());
    assert!(matches!(
        chain.accept_block(b1, NOW).unwrap(),
        Accepted::NewTip { .. }
    ));
    let tip = chain.tip();
    // An Invalid block: rejected, marked, tip unchanged, not stored.
    let bad = remine(block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1)), |h| {
        h.model_root = swarm_chain::ModelRoot::from_bytes([4; 32]);
    });
    let bad_hash = bad.hash();
    let e = chain.accept_block(bad, NOW).unwrap_err();
    assert!(matches!(e, ChainError::ModelRootMismatch { .. }), "{e}");
    assert_eq!(chain.tip(), tip);
    assert!(!chain.contains(&bad_hash));
    assert!(chain.block(&bad_hash).unwrap().is_none());
    assert!(chain.invalid_reason(&bad_hash).unwrap().is_some());
    // A future block: rejected, not marked; accepted once the clock catches up.
    let fut = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 1));
    let ts = fut.header().timestamp_ms;
    let early = ts - g.config().difficulty.max_future_drift_ms - 1;
    let e = chain.accept_block(fut.clone(), early).unwrap_err();
    assert_disposition(&e, Disposition::Transient);
    assert_eq!(chain.tip(), tip);
    assert!(chain.invalid_reason(&fut.hash()).unwrap().is_none());
    assert!(matches!(
        chain.accept_block(fut.clone(), early + 1).unwrap(),
        Accepted::NewTip { .. }
    ));
    assert_eq!(chain.tip().hash, fut.hash());
}

#[test]
fn chain_mutated_copy_does_not_poison_the_valid_block() {
    let (g, view, h1) = setup();
    let (_dir, mut chain) = open_chain(&g);
    let b1 = block_on(
        &g,
        &MemView::new(&g),
        g.header(),
        msgs(&g, g.chain_id().into(), 2),
    );
    chain.accept_block(b1, NOW).unwrap();
    let good = block_on(&g, &view, &h1, msgs(&g, h1.hash(), 2));
    // Same header, body altered three ways: reordered, a message dropped, one replaced.
    let (h, body) = good.clone().into_parts();
    let mut swapped = body.clone();
    swapped.swap(0, 1);
    let copies = [
        Block::new(h, swapped),
        Block::new(h, body[..1].to_vec()),
        Block::new(h, vec![body[0].clone(), msg(&g, h1.hash(), 999)]),
    ];
    let tip = chain.tip();
    for copy in copies {
        assert_eq!(copy.hash(), good.hash());
        let e = chain.accept_block(copy, NOW).unwrap_err();
        assert_disposition(&e, Disposition::Mutated);
        assert_eq!(chain.tip(), tip);
        assert!(chain.invalid_reason(&good.hash()).unwrap().is_none());
    }
    assert!(matches!(
        chain.accept_block(good.clone(), NOW).unwrap(),
        Accepted::NewTip { .. }
    ));
    assert_eq!(chain.tip().hash, good.hash());
    assert_eq!(
        chain.block(&good.hash()).unwrap().unwrap().msgs(),
        good.msgs()
    );
}

#[test]
fn template_picks_valid_candidates_in_canonical_order() {
    let (g, view, h1) = setup();
    let good: Vec<UpdateMsg> = (0..3).map(|i| msg(&g, h1.hash(), 10 + i)).collect();
    let (p, mut sig) = msg(&g, h1.hash(), 20).into_parts();
    sig[0] ^= 1;
    let bad_sig = UpdateMsg::from_parts(p, sig);
    let mut wrong_chain = parts(&g, h1.hash(), 21, update_vec(21));
    wrong_chain.chain_id = ChainId::from_bytes([1; 32]);
    let wrong_chain = UpdateMsg::sign(wrong_chain, &key(21));
    let stale = msg(&g, BlockHash::from_bytes([2; 32]), 22);
    let same_key = UpdateMsg::sign(parts(&g, h1.hash(), 23, update_vec(23)), &key(10));
    let mut nan = update_vec(24);
    nan[1] = f32::NAN;
    let nan = UpdateMsg::sign(parts(&g, h1.hash(), 24, nan), &key(24));
    let mut pool = vec![
        bad_sig,
        wrong_chain,
        stale,
        nan,
        good[2].clone(),
        good[0].clone(),
    ];
    pool.push(good[1].clone());
    pool.push(good[0].clone()); // the same message twice
    pool.push(same_key.clone());
    let t =
        swarm_chain::build_template(&g, &view, &h1, &view.state_of(&h1.hash()), pool, NOW).unwrap();
    let mut ids: Vec<_> = t.msgs.iter().map(UpdateMsg::id).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]), "ascending MsgId");
    // Of the two messages signed by key(10), exactly one (the lower id) is kept.
    let k10 = [good[0].id(), same_key.id()].into_iter().min().unwrap();
    ids.sort();
    let mut want = vec![k10, good[1].id(), good[2].id()];
    want.sort();
    assert_eq!(ids, want);
    let b = Block::new(seal_with_pow(t.header), t.msgs);
    let v = validate_block(&g, &view, b, NOW)
        .map_err(|r| r.error)
        .unwrap();
    assert_eq!(v.state.model_root(), t.state.model_root());
}

// ---- rule 6b: no replay of a message or a pseudonym after its base

/// Genesis, h1, and h2 on h1 carrying one message based on h1 signed by `key(1)` (also
/// returned). The tiny genesis has staleness_blocks = 1, so a child of h2 may still be
/// based on h1.
fn setup_replay() -> (Genesis, MemView, SealedHeader, SealedHeader, UpdateMsg) {
    let (g, mut view, h1) = setup();
    let in_h2 = msg(&g, h1.hash(), 1);
    let b2 = block_on(&g, &view, &h1, vec![in_h2.clone()]);
    let h2 = accept(&g, &mut view, b2);
    (g, view, h1, h2, in_h2)
}

/// A block on `parent` with `fresh` (valid) and then `extra`, committing to the state
/// they imply, so only the rule under test can fail.
fn block_plus(
    g: &Genesis,
    view: &MemView,
    parent: &SealedHeader,
    fresh: UpdateMsg,
    extra: UpdateMsg,
) -> Block<Unchecked> {
    let t = block_on(g, view, parent, vec![fresh.clone()]);
    commit_body_and_state(
        g,
        &view.state_of(&parent.hash()),
        t.header().unseal(),
        vec![fresh, extra],
    )
}

#[test]
fn message_already_in_the_parent_is_rejected() {
    let (g, view, h1, h2, replayed) = setup_replay();
    // Its base h1 is an allowed base of a child of h2: only the replay is wrong.
    assert_eq!(replayed.base(), h1.hash());
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 2), replayed.clone());
    let e = reject(&g, &view, b.clone());
    assert!(
        matches!(e, ChainError::MsgAlreadyInChain { index: 1, id, block } if id == replayed.id() && block == h2.hash()),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);

    // Through the store-backed chain (bodies read from the store): rejected, marked,
    // nothing changes. The builders are deterministic, so these are h1 and h2 again.
    let (_dir, mut chain) = open_chain(&g);
    let b1 = block_on(
        &g,
        &MemView::new(&g),
        g.header(),
        msgs(&g, g.chain_id().into(), 2),
    );
    let b2 = block_on(&g, &view, &h1, vec![replayed]);
    assert_eq!((b1.hash(), b2.hash()), (h1.hash(), h2.hash()));
    chain.accept_block(b1, NOW).unwrap();
    chain.accept_block(b2, NOW).unwrap();
    let tip = chain.tip();
    assert_eq!(tip.hash, h2.hash());
    let e = chain.accept_block(b.clone(), NOW).unwrap_err();
    assert!(matches!(e, ChainError::MsgAlreadyInChain { .. }), "{e}");
    assert_eq!(chain.tip(), tip);
    assert!(!chain.contains(&b.hash()));
    assert!(chain.block(&b.hash()).unwrap().is_none());
    assert!(chain.invalid_reason(&b.hash()).unwrap().is_some());
}

#[test]
fn pseudonym_already_used_after_the_base_is_rejected() {
    let (g, view, h1, h2, first) = setup_replay();
    // A different message (another vector) under the same key, also based on h1.
    let again = UpdateMsg::sign(parts(&g, h1.hash(), 1, update_vec(5)), &key(1));
    assert_ne!(again.id(), first.id());
    assert_eq!(again.pseudonym(), first.pseudonym());
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 2), again);
    let e = reject(&g, &view, b);
    assert!(
        matches!(&e, ChainError::PseudonymAlreadyInChain { index: 1, pseudonym, block }
            if *pseudonym == hex::encode(first.pseudonym()) && *block == h2.hash()),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // The path starts after the base: the same key on a message based on h2 itself does
    // not overlap h2, so this rule does not reject it.
    let on_h2 = UpdateMsg::sign(parts(&g, h2.hash(), 1, update_vec(6)), &key(1));
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 2), on_h2);
    assert!(validate_block(&g, &view, b, NOW).is_ok());
}

#[test]
fn message_on_the_grandparent_not_yet_included_is_accepted() {
    let (g, view, h1, h2, _) = setup_replay();
    let late = msg(&g, h1.hash(), 3);
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 2), late);
    assert!(validate_block(&g, &view, b, NOW).is_ok());
}

#[test]
fn replay_check_walks_the_whole_staleness_window() {
    // staleness 2: a child of h2 may be based on genesis, so h1 and h2 are both checked.
    let g = tiny_with(|c| c.limits.staleness_blocks = 2);
    let mut view = MemView::new(&g);
    let in_h1 = msg(&g, g.header().hash(), 1);
    let b1 = block_on(&g, &view, g.header(), vec![in_h1.clone()]);
    let h1 = accept(&g, &mut view, b1);
    let b2 = block_on(&g, &view, &h1, vec![msg(&g, h1.hash(), 2)]);
    let h2 = accept(&g, &mut view, b2);
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 3), in_h1);
    let e = reject(&g, &view, b);
    assert!(
        matches!(e, ChainError::MsgAlreadyInChain { index: 1, block, .. } if block == h1.hash()),
        "{e}"
    );
    // h1's key on a message based on h1: h1 is not after that base, so it is allowed.
    let on_h1 = UpdateMsg::sign(parts(&g, h1.hash(), 1, update_vec(7)), &key(1));
    let b = block_plus(&g, &view, &h2, msg(&g, h2.hash(), 3), on_h1);
    assert!(validate_block(&g, &view, b, NOW).is_ok());
}

#[test]
fn template_skips_candidates_already_in_the_parent() {
    let (g, view, h1, h2, replayed) = setup_replay();
    let same_key = UpdateMsg::sign(parts(&g, h1.hash(), 1, update_vec(5)), &key(1));
    let late = msg(&g, h1.hash(), 3);
    let fresh = msg(&g, h2.hash(), 4);
    let pool = vec![replayed, same_key, late.clone(), fresh.clone()];
    let t =
        swarm_chain::build_template(&g, &view, &h2, &view.state_of(&h2.hash()), pool, NOW).unwrap();
    let mut ids: Vec<_> = t.msgs.iter().map(UpdateMsg::id).collect();
    ids.sort();
    let mut want = vec![late.id(), fresh.id()];
    want.sort();
    assert_eq!(ids, want);
    let b = Block::new(seal_with_pow(t.header), t.msgs);
    assert!(validate_block(&g, &view, b, NOW).is_ok());
}

#[test]
fn sample_total_overflow_under_weighted_mean() {
    let g = genesis_with(
        "weighted",
        swarm_chain::aggregate::AggregationRule::WeightedMean,
        swarm_chain::state::ServerOptimizer::Sgd { lr: 1.0 },
    );
    let mut view = MemView::new(&g);
    let parent = *g.header();
    let base = parent.hash();
    let claiming = |seed: u64, samples: u64| {
        let p = swarm_chain::update::UpdateParts {
            samples,
            ..parts(&g, base, seed, update_vec(seed))
        };
        UpdateMsg::sign(p, &key(seed))
    };
    // A block whose sample total overflows u64 is invalid with its own error.
    let (huge, one) = (claiming(1, u64::MAX), claiming(2, 1));
    let t =
        swarm_chain::build_template(&g, &view, &parent, g.state(), vec![one.clone()], NOW).unwrap();
    let bad = commit_body_and_state(&g, g.state(), t.header, vec![huge.clone(), one.clone()]);
    let e = reject(&g, &view, bad);
    assert!(
        matches!(e, ChainError::BadSampleTotal { got: u64::MAX }),
        "{e}"
    );
    assert_disposition(&e, Disposition::Invalid);
    // So is one whose updates carry no weight at all.
    let zero = claiming(3, 0);
    let bad = commit_body_and_state(&g, g.state(), t.header, vec![zero.clone()]);
    let e = reject(&g, &view, bad);
    assert!(matches!(e, ChainError::BadSampleTotal { got: 0 }), "{e}");
    // The template never builds either: whatever order the ids put them in, it leaves out
    // what would overflow the total or weighs nothing, and its block is valid.
    let pool = vec![huge, one, zero, claiming(4, 512), claiming(5, 512)];
    let t =
        swarm_chain::build_template(&g, &view, &parent, g.state(), pool, next_ts(&parent)).unwrap();
    assert!(!t.msgs.is_empty());
    let total = t
        .msgs
        .iter()
        .try_fold(0u64, |acc, m| acc.checked_add(m.samples()));
    assert!(total.is_some_and(|s| s > 0), "{total:?}");
    accept(&g, &mut view, Block::new(seal_with_pow(t.header), t.msgs));
}

#[test]
fn header_claims_are_checked_without_parent_or_body() {
    use swarm_chain::GenesisConfig;
    use swarm_chain::validate::check_header_claims;
    // A floor below the easiest target, so a header can claim an easier one.
    let floor = CompactTarget(0x2000_ffff);
    let json = TINY.replace("0x207fffff", "0x2000ffff");
    let config = GenesisConfig::from_json(&json).unwrap();
    let dim = config.model.param_count as usize;
    let g = Genesis::new(config, initial_params(dim)).unwrap();
    let header = Header {
        target: floor,
        ..g.header().unseal()
    };
    let header = Header {
        height: 1,
        parent: g.header().hash(),
        timestamp_ms: next_ts(g.header()),
        body_bytes: 4,
        ..header
    };
    check_header_claims(&g, &seal_with_pow(header)).unwrap();
    // Each claim a relayed header can get wrong, with its own error.
    let e = check_header_claims(&g, &unmine(header)).unwrap_err();
    assert!(matches!(e, ChainError::BadProofOfWork { .. }), "{e}");
    let easy = CompactTarget(0x207f_ffff);
    let e = check_header_claims(
        &g,
        &seal_with_pow(Header {
            target: easy,
            ..header
        }),
    )
    .unwrap_err();
    assert!(
        matches!(e, ChainError::WrongTarget { got, expected } if got == easy && expected == floor),
        "{e}"
    );
    let wrong_version = Header {
        version: header.version + 1,
        ..header
    };
    let e = check_header_claims(&g, &seal_with_pow(wrong_version)).unwrap_err();
    assert!(matches!(e, ChainError::HeaderVersion { .. }), "{e}");
    let too_large = Header {
        body_bytes: g.limits().max_block_bytes,
        ..header
    };
    let e = check_header_claims(&g, &seal_with_pow(too_large)).unwrap_err();
    assert!(matches!(e, ChainError::BlockTooLarge { .. }), "{e}");
}
