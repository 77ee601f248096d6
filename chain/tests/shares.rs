//! Proof-of-work shares as the aggregation weight (genesis `limits.shares`, rule 6d):
//! a valid share (on the update's base or the base's parent) weighs its update in the
//! state rule exactly as DESIGN.md §3 writes it, in a block on its parent or the
//! parent's child;
//! every broken share rule is rejected with its own error, changes nothing and never
//! enters a template; decoding refuses a share count above the cap before allocating;
//! and an attacker that splits its shares over many pseudonyms gets no more median weight
//! than its shares, where the unweighted median hands it the block.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use swarm_chain::aggregate::{AggregationRule, UpdateView, aggregate};
use swarm_chain::encode::{Decode, Encode};
use swarm_chain::share::{ShareRule, share_target};
use swarm_chain::testkit::*;
use swarm_chain::validate::validate_block;
use swarm_chain::{
    ChainError, Disposition, Genesis, Header, SealedHeader, UpdateMsg, build_template,
};
use swarm_consensus::{CompactTarget, DifficultyParams};

/// Most shares per update in these tests.
const CAP: u32 = 6;

/// The tiny genesis, weighing by shares: blocks at 1 in 4096 hashes (`0x1f0fffff` is
/// 2^244), shares 16 times easier, `rule` as the aggregation.
fn shares_genesis(rule: AggregationRule) -> Genesis {
    tiny_with(|c| {
        c.chain_name = "swarm-test-shares".to_owned();
        c.aggregation = rule;
        c.difficulty.initial_target = CompactTarget(0x1f0f_ffff);
        c.difficulty.asert =
            DifficultyParams::new(BLOCK_MS, 60_000, CompactTarget(0x1f0f_ffff)).unwrap();
        c.limits.shares = Some(ShareRule {
            ratio_log2: 4,
            max_per_update: CAP,
            step_weight: None,
        });
        let msg = swarm_chain::update::msg_encoded_len(
            &swarm_chain::codec::UpdateCodec::F32,
            DIM,
            CAP as usize,
        ) as u32;
        c.limits.max_msg_bytes = msg;
        c.limits.max_block_bytes = swarm_chain::HEADER_LEN as u32 + 4 + 4 * msg;
    })
}

/// Genesis, a view holding it and block 1 (whose updates carry shares on genesis).
fn setup() -> (Genesis, MemView, SealedHeader) {
    let g = shares_genesis(AggregationRule::Mean);
    let mut view = MemView::new(&g);
    let ms = vec![msg_with_shares(&g, g.header(), 1, 2)];
    let b1 = block_on(&g, &view, g.header(), ms);
    let h1 = accept(&g, &mut view, b1);
    (g, view, h1)
}

/// `seed`'s message on `base` with the given shares, signed.
fn signed(g: &Genesis, base: &SealedHeader, seed: u64, shares: Vec<SealedHeader>) -> UpdateMsg {
    let mut p = parts(g, base.hash(), seed, update_vec(seed));
    p.shares = shares;
    UpdateMsg::sign(p, &key(seed))
}

fn pseudonym(seed: u64) -> [u8; 32] {
    key(seed).verifying_key().to_bytes()
}

#[test]
fn shares_weigh_updates_bit_for_bit_as_the_spec_writes() {
    let (g, mut view, h1) = setup();
    let weights = [1u64, 2, 5];
    let ms: Vec<UpdateMsg> = weights
        .iter()
        .zip(10u64..)
        .map(|(&w, seed)| msg_with_shares(&g, &h1, seed, w as usize))
        .collect();
    // §3.11 with weights: c_i = (n * w_i) / W in f32, sum c_i * g_i in block order (the
    // template sorts by MsgId), divide by n; sgd lr 1: w' = w - g_bar.
    let mut sorted = ms.clone();
    sorted.sort_by_key(UpdateMsg::id);
    let total: u64 = weights.iter().sum();
    let mut g_bar = vec![0.0f32; DIM];
    for m in &sorted {
        let c = (3 * m.shares().len() as u64) as f32 / total as f32;
        for (a, &x) in g_bar.iter_mut().zip(m.update()) {
            *a += c * x;
        }
    }
    for a in &mut g_bar {
        *a /= 3.0;
    }
    let before = view.state_of(&h1.hash());
    let expected: Vec<u32> = before
        .params()
        .iter()
        .zip(&g_bar)
        .map(|(&w, &d)| (w - 1.0 * d).to_bits())
        .collect();
    let b2 = block_on(&g, &view, &h1, ms);
    let h2 = accept(&g, &mut view, b2);
    let after = view.state_of(&h2.hash());
    let bits: Vec<u32> = after.params().iter().map(|x| x.to_bits()).collect();
    assert_eq!(bits, expected);
    // The unweighted mean would have given another model.
    let unweighted: Vec<f32> = sorted.iter().fold(vec![0.0f32; DIM], |mut acc, m| {
        for (a, &x) in acc.iter_mut().zip(m.update()) {
            *a += x;
        }
        acc
    });
    let differs = before
        .params()
        .iter()
        .zip(&unweighted)
        .zip(after.params())
        .any(|((&w, &s), &got)| (w - s / 3.0).to_bits() != got.to_bits());
    assert!(differs, "weights must change the aggregate");
}

/// The message, its block on `base` committed to the state it implies, and the error.
fn reject_in_block(g: &Genesis, view: &MemView, base: &SealedHeader, m: UpdateMsg) -> ChainError {
    let good = block_on(g, view, base, vec![msg_with_shares(g, base, 99, 1)]);
    let header = good.header().unseal();
    let block = commit_body_and_state(g, &view.state_of(&base.hash()), header, vec![m.clone()]);
    let e = reject(g, view, block);
    assert_eq!(e.disposition(), Disposition::Invalid, "{e}");
    // Never in a template either.
    let t = build_template(
        g,
        view,
        base,
        &view.state_of(&base.hash()),
        vec![m],
        next_ts(base),
    );
    assert!(
        matches!(t, Err(ChainError::TooFewUpdates { got: 0, .. })),
        "{t:?}"
    );
    e
}

#[test]
fn every_broken_share_rule_has_its_own_error() {
    let (g, view, h1) = setup();

    let e = reject_in_block(&g, &view, &h1, msg(&g, h1.hash(), 20));
    assert!(matches!(e, ChainError::NoShares { index: 0 }), "{e}");

    let too_many = mine_shares(&g, &h1, pseudonym(21), CAP as usize + 1, 0);
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 21, too_many));
    assert!(
        matches!(e, ChainError::TooManyShares { index: 0, got, max: CAP } if got == u64::from(CAP) + 1),
        "{e}"
    );

    // Shares on genesis, for an update based on block 2: two blocks back.
    let mut view = view;
    let b2 = block_on(&g, &view, &h1, vec![msg_with_shares(&g, &h1, 2, 1)]);
    let h2 = accept(&g, &mut view, b2);
    let elsewhere = mine_shares(&g, g.header(), pseudonym(22), 2, 0);
    let e = reject_in_block(&g, &view, &h2, signed(&g, &h2, 22, elsewhere));
    assert!(
        matches!(e, ChainError::ShareParent { index: 0, share: 0, got, expected }
            if got == g.header().hash() && expected == h2.hash()),
        "{e}"
    );

    // A share whose height is not its parent's + 1 (it would dodge the weight window).
    let rule = g.limits().shares.unwrap();
    let mut tall = share_header(&h1, pseudonym(27));
    tall.height += 5;
    while !share_target(&g, &rule, &h1).is_met_by(tall.hash().as_bytes()) {
        tall.nonce += 1;
    }
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 27, vec![tall.seal()]));
    assert!(
        matches!(
            e,
            ChainError::ShareHeight {
                index: 0,
                share: 0,
                got: 7,
                expected: 2
            }
        ),
        "{e}"
    );

    // A late update on block 1 whose only shares sit on genesis weighs nothing in a
    // block on block 2.
    let old = mine_shares(&g, g.header(), pseudonym(28), 2, 0);
    let e = reject_in_block(&g, &view, &h2, signed(&g, &h1, 28, old));
    assert!(
        matches!(
            e,
            ChainError::SharesTooOld {
                index: 0,
                height: 3
            }
        ),
        "{e}"
    );

    // Another key's shares (the work of someone else).
    let stolen = mine_shares(&g, &h1, pseudonym(1), 2, 0);
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 23, stolen));
    assert!(
        matches!(e, ChainError::ShareMiner { index: 0, share: 0 }),
        "{e}"
    );

    // A header that misses the share target, after a good share.
    let target = share_target(&g, &rule, &h1);
    let mut weak = share_header(&h1, pseudonym(24));
    while target.is_met_by(weak.hash().as_bytes()) {
        weak.nonce += 1;
    }
    let mut shares = mine_shares(&g, &h1, pseudonym(24), 1, 1 << 40);
    shares.push(weak.seal());
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 24, shares));
    assert!(
        matches!(
            e,
            ChainError::ShareAboveTarget {
                index: 0,
                share: 1,
                ..
            }
        ),
        "{e}"
    );

    // The same share twice, and two shares in descending order.
    let one = mine_shares(&g, &h1, pseudonym(25), 1, 0);
    let twice = vec![one[0], one[0]];
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 25, twice));
    assert!(
        matches!(e, ChainError::ShareOrder { index: 0, share: 1 }),
        "{e}"
    );
    let mut descending = mine_shares(&g, &h1, pseudonym(26), 2, 0);
    descending.reverse();
    let e = reject_in_block(&g, &view, &h1, signed(&g, &h1, 26, descending));
    assert!(
        matches!(e, ChainError::ShareOrder { index: 0, share: 1 }),
        "{e}"
    );
}

/// An update may carry shares on its base and on its base's parent: the worker's shares
/// from the interval before its base arrived count.
#[test]
fn shares_on_the_base_and_its_parent_both_count() {
    let (g, mut view, h1) = setup();
    let key = key(50);
    let mut shares = mine_shares(&g, &h1, pseudonym(50), 2, 0);
    shares.extend(mine_shares(&g, g.header(), pseudonym(50), 3, 0));
    shares.sort_by_key(|s| s.hash().to_bytes());
    let mut p = parts(&g, h1.hash(), 50, update_vec(50));
    p.shares = shares;
    let m = UpdateMsg::sign(p, &key);
    assert_eq!(swarm_chain::share::weight(&g, &m, 2), 5);
    let b2 = block_on(&g, &view, &h1, vec![m]);
    let h2 = accept(&g, &mut view, b2);
    assert_eq!(h2.height, 2);
}

/// A block counts only the shares on its parent and grandparent: an update that arrives
/// a block late keeps the weight of its shares on its base and loses those on the base's
/// parent, so no block weighs more than two intervals of anyone's hashing. The state
/// rule uses those weights: the block committed to the weights its updates had one block
/// earlier is invalid.
#[test]
fn a_block_counts_only_the_shares_on_its_parent_and_grandparent() {
    let (g, mut view, h1) = setup();
    let b2 = block_on(&g, &view, &h1, vec![msg_with_shares(&g, &h1, 2, 1)]);
    let h2 = accept(&g, &mut view, b2);
    let mut shares = mine_shares(&g, &h1, pseudonym(60), 2, 0);
    shares.extend(mine_shares(&g, g.header(), pseudonym(60), 3, 0));
    shares.sort_by_key(|s| s.hash().to_bytes());
    let late = signed(&g, &h1, 60, shares);
    let fresh = msg_with_shares(&g, &h2, 61, 1);
    assert_eq!(swarm_chain::share::weight(&g, &late, 2), 5);
    assert_eq!(swarm_chain::share::weight(&g, &late, 3), 2);
    let b3 = block_on(&g, &view, &h2, vec![late, fresh]);
    let parent_state = view.state_of(&h2.hash());
    let counted_from_base =
        swarm_chain::apply_updates(&g, 2, &parent_state, b3.msgs(), |_| None).unwrap();
    assert_ne!(counted_from_base.model_root(), b3.header().model_root);
    let bad = remine(b3.clone(), |h| {
        h.model_root = counted_from_base.model_root();
    });
    let e = reject(&g, &view, bad);
    assert!(matches!(e, ChainError::ModelRootMismatch { .. }), "{e}");
    let h3 = accept(&g, &mut view, b3);
    assert_eq!(h3.height, 3);
}

#[test]
fn a_chain_without_a_share_rule_takes_no_shares() {
    let with = shares_genesis(AggregationRule::Mean);
    // Room for a message with one share, so the size rule is not what refuses it.
    let g = tiny_with(|c| {
        c.limits.max_msg_bytes =
            swarm_chain::update::msg_encoded_len(&swarm_chain::codec::UpdateCodec::F32, DIM, 1)
                as u32;
        c.limits.max_block_bytes = swarm_chain::HEADER_LEN as u32 + 4 + 4 * c.limits.max_msg_bytes;
    });
    let view = MemView::new(&g);
    let share = mine_shares(&with, with.header(), pseudonym(30), 1, 0);
    // A header on this chain's genesis, whatever its hash: shares are not allowed at all.
    let mut p = parts(&g, g.header().hash(), 30, update_vec(30));
    p.shares = vec![
        Header {
            parent: g.header().hash(),
            ..share[0].unseal()
        }
        .seal(),
    ];
    let m = UpdateMsg::sign(p, &key(30));
    let good = block_on(&g, &view, g.header(), vec![msg(&g, g.header().hash(), 31)]);
    let block = commit_body_and_state(&g, g.state(), good.header().unseal(), vec![m.clone()]);
    let e = match validate_block(&g, &view, block, NOW) {
        Ok(_) => panic!("a share on a chain without shares was accepted"),
        Err(r) => r.error,
    };
    assert!(
        matches!(
            e,
            ChainError::TooManyShares {
                index: 0,
                got: 1,
                max: 0
            }
        ),
        "{e}"
    );
    // Its encoding does not even decode under this chain's limits.
    let e = UpdateMsg::decode(&m.encode(), &g.decode_limits()).unwrap_err();
    assert!(
        matches!(e, ChainError::EncodedTooManyShares { got: 1, max: 0 }),
        "{e}"
    );
    assert_eq!(e.disposition(), Disposition::Mutated);
}

#[test]
fn shares_round_trip_and_a_count_above_the_cap_is_refused_before_allocating() {
    let (g, _view, h1) = setup();
    let m = msg_with_shares(&g, &h1, 40, CAP as usize);
    let bytes = m.encode();
    assert_eq!(
        bytes.len(),
        swarm_chain::update::msg_encoded_len(
            &swarm_chain::codec::UpdateCodec::F32,
            DIM,
            CAP as usize
        )
    );
    let back = UpdateMsg::decode(&bytes, &g.decode_limits()).unwrap();
    assert_eq!(back, m);
    assert_eq!(back.id(), m.id());
    // Dropping a share changes the id (the signature covers the share list).
    let mut p = m.parts().clone();
    p.shares.pop();
    assert_ne!(UpdateMsg::from_parts(p, *m.signature()).id(), m.id());
    // The count prefix set to u32::MAX: refused from the prefix alone.
    let count_at = 32 * 3 + 4 + DIM * 4 + 8 + 12;
    let mut big = bytes;
    big[count_at..count_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = UpdateMsg::decode(&big, &g.decode_limits()).unwrap_err();
    assert!(
        matches!(
            e,
            ChainError::EncodedTooManyShares {
                got: u32::MAX,
                max: CAP
            }
        ),
        "{e}"
    );
}

fn views<'a>(values: &'a [Vec<f32>], weights: &[u64]) -> Vec<UpdateView<'a>> {
    values
        .iter()
        .zip(weights)
        .map(|(v, &weight)| UpdateView {
            values: v,
            samples: 1,
            weight,
        })
        .collect()
}

/// An attacker with 12 shares against three honest workers with 10 each: split over six
/// pseudonyms it is most of the block's updates, and the unweighted median is its value;
/// by weight it holds 12 of 42, and the weighted median stays among the honest values,
/// split or not.
#[test]
fn splitting_shares_over_pseudonyms_buys_no_median_weight() {
    let honest = [vec![1.0f32, -0.5], vec![1.2, -0.4], vec![0.9, -0.6]];
    let evil = vec![-50.0f32, 50.0];
    let mut split: Vec<Vec<f32>> = honest.to_vec();
    split.extend(std::iter::repeat_n(evil.clone(), 6));
    let mut w_split = vec![10u64; 3];
    w_split.extend([2u64; 6]);
    let unweighted = aggregate(AggregationRule::Median, &views(&split, &[1; 9])).unwrap();
    assert_eq!(unweighted, evil, "the unweighted median is the attacker's");
    let within_honest = |agg: &[f32]| {
        agg.iter().enumerate().all(|(c, &x)| {
            let lo = honest.iter().map(|h| h[c]).fold(f32::INFINITY, f32::min);
            let hi = honest
                .iter()
                .map(|h| h[c])
                .fold(f32::NEG_INFINITY, f32::max);
            (lo..=hi).contains(&x)
        })
    };
    let weighted = aggregate(AggregationRule::Median, &views(&split, &w_split)).unwrap();
    assert!(within_honest(&weighted), "{weighted:?}");
    let mut one: Vec<Vec<f32>> = honest.to_vec();
    one.push(evil);
    let weighted_one = aggregate(AggregationRule::Median, &views(&one, &[10, 10, 10, 12])).unwrap();
    assert!(within_honest(&weighted_one), "{weighted_one:?}");
    // Sorted by coordinate 0: -50 (12), 0.9, 1.0, 1.2 (10 each); positions 20 and 21 of 42
    // both fall on 0.9. Coordinate 1: -0.6, -0.5, -0.4 (10 each), 50 (12): on -0.4.
    assert_eq!(weighted, vec![0.9, -0.4]);
}

/// The weighted median is the unweighted median of the multiset in which each update
/// appears as many times as its weight, bit for bit; equal weights give the unweighted
/// rules bit for bit, the means included.
#[test]
fn weighted_rules_are_the_expanded_unweighted_rules() {
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for _ in 0..200 {
        let n = 1 + (next() % 6) as usize;
        let values: Vec<Vec<f32>> = (0..n)
            .map(|_| {
                (0..5)
                    .map(|_| ((next() % 2001) as f32 - 1000.0) / 64.0)
                    .collect()
            })
            .collect();
        let weights: Vec<u64> = (0..n).map(|_| 1 + next() % 4).collect();
        let mut expanded = Vec::new();
        for (v, &w) in values.iter().zip(&weights) {
            expanded.extend(std::iter::repeat_n(v.clone(), w as usize));
        }
        let ones = vec![1u64; expanded.len()];
        let bits = |v: Vec<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(aggregate(AggregationRule::Median, &views(&values, &weights)).unwrap()),
            bits(aggregate(AggregationRule::Median, &views(&expanded, &ones)).unwrap()),
        );
        let equal = vec![3u64; n];
        for rule in [
            AggregationRule::Mean,
            AggregationRule::SqrtScaledMean,
            AggregationRule::Median,
        ] {
            assert_eq!(
                bits(aggregate(rule, &views(&values, &equal)).unwrap()),
                bits(aggregate(rule, &views(&values, &vec![1; n])).unwrap()),
                "{rule}"
            );
        }
        // The weighted mean is the expanded mean up to f32 rounding.
        let w = aggregate(AggregationRule::Mean, &views(&values, &weights)).unwrap();
        let e = aggregate(AggregationRule::Mean, &views(&expanded, &ones)).unwrap();
        for (a, b) in w.iter().zip(&e) {
            assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} vs {b}");
        }
    }
    // Rules that trim or pick by count are not defined for weights.
    let v = vec![vec![1.0f32]; 5];
    let e = aggregate(
        AggregationRule::TrimmedMean { k: 1 },
        &views(&v, &[1, 2, 1, 1, 1]),
    )
    .unwrap_err();
    assert!(matches!(e, ChainError::UnweightedRule { .. }), "{e}");
    // Weights beyond exact f32 integers, or none at all, have no defined aggregate.
    let two = vec![vec![1.0f32]; 2];
    for weights in [[1 << 23, 1 << 23], [0, 0]] {
        let e = aggregate(AggregationRule::Mean, &views(&two, &weights)).unwrap_err();
        assert!(matches!(e, ChainError::BadWeightTotal), "{e}");
    }
}

/// `limits.shares.step_weight`: a block whose updates weigh `W` below it moves the model at
/// most `max_step_norm * W / step_weight` (the plain bound, scaled, in the shared state
/// rule); a block weighing at least `step_weight` takes the plain bound; a block committed
/// to the unscaled step is invalid.
#[test]
fn a_block_moves_the_model_only_as_far_as_its_work() {
    const STEP: f64 = 0.05;
    const FULL: u32 = 8;
    let with_bound = |bound: f64, step_weight: Option<u32>| {
        let mut c = shares_genesis(AggregationRule::Mean).config().clone();
        c.limits.max_step_norm = Some(bound);
        if let Some(rule) = c.limits.shares.as_mut() {
            rule.step_weight = step_weight;
        }
        Genesis::new(c, initial_params(DIM)).unwrap()
    };
    let g = with_bound(STEP, Some(FULL));
    let mut view = MemView::new(&g);
    let ms = vec![msg_with_shares(&g, g.header(), 1, 2)];
    let b1 = block_on(&g, &view, g.header(), ms);
    let h1 = accept(&g, &mut view, b1);
    let parent = view.state_of(&h1.hash());
    let light = vec![
        msg_with_shares(&g, &h1, 10, 1),
        msg_with_shares(&g, &h1, 11, 2),
    ];
    let moved = |s: &swarm_chain::state::ModelState| {
        let d: Vec<f32> = s
            .params()
            .iter()
            .zip(parent.params())
            .map(|(&n, &o)| n - o)
            .collect();
        swarm_chain::validate::l2_norm(&d)
    };
    // W = 3 of 8: the plain bound times 3/8, bit for bit.
    let scaled = swarm_chain::apply_updates(&g, 2, &parent, &light, |_| None).unwrap();
    let by_spec = swarm_chain::apply_updates(
        &with_bound(STEP * (3.0 / 8.0), None),
        2,
        &parent,
        &light,
        |_| None,
    )
    .unwrap();
    assert_eq!(scaled.model_root(), by_spec.model_root());
    let unscaled =
        swarm_chain::apply_updates(&with_bound(STEP, None), 2, &parent, &light, |_| None).unwrap();
    assert!(
        moved(&unscaled) > STEP * (1.0 - 1e-6),
        "the test must exercise the bound: {}",
        moved(&unscaled)
    );
    assert!(
        moved(&scaled) <= STEP * 0.375 * (1.0 + 1e-6),
        "{}",
        moved(&scaled)
    );
    // The same block committed to the unscaled step is rejected and changes nothing.
    let b2 = block_on(&g, &view, &h1, light);
    let bad = remine(b2.clone(), |h| h.model_root = unscaled.model_root());
    let e = reject(&g, &view, bad);
    assert!(matches!(e, ChainError::ModelRootMismatch { .. }), "{e}");
    assert_eq!(e.disposition(), Disposition::Invalid);
    let h2 = accept(&g, &mut view, b2);
    assert_eq!(view.state_of(&h2.hash()).model_root(), scaled.model_root());
    // W = 6 + 5 >= 8: the plain bound.
    let parent = view.state_of(&h2.hash());
    let heavy = vec![
        msg_with_shares(&g, &h2, 20, 6),
        msg_with_shares(&g, &h2, 21, 5),
    ];
    let full = swarm_chain::apply_updates(&g, 3, &parent, &heavy, |_| None).unwrap();
    let plain =
        swarm_chain::apply_updates(&with_bound(STEP, None), 3, &parent, &heavy, |_| None).unwrap();
    assert_eq!(full.model_root(), plain.model_root());
}

#[test]
fn genesis_refuses_share_rules_it_cannot_apply() {
    let field_of = |edit: &dyn Fn(&mut swarm_chain::GenesisConfig)| {
        let mut c = tiny_config();
        c.limits.shares = Some(ShareRule {
            ratio_log2: 4,
            max_per_update: 2,
            step_weight: None,
        });
        c.limits.max_msg_bytes =
            swarm_chain::update::msg_encoded_len(&swarm_chain::codec::UpdateCodec::F32, DIM, 2)
                as u32;
        edit(&mut c);
        match c.check() {
            Err(ChainError::GenesisField { field, .. }) => field,
            other => panic!("expected a field error, got {other:?}"),
        }
    };
    assert_eq!(
        field_of(&|c| {
            c.aggregation = AggregationRule::TrimmedMean { k: 1 };
            c.limits.min_updates = 3;
        }),
        "aggregation"
    );
    assert_eq!(
        field_of(&|c| c.aggregation = AggregationRule::WeightedMean),
        "aggregation"
    );
    assert_eq!(
        field_of(&|c| c.limits.shares.as_mut().unwrap().ratio_log2 = 0),
        "limits.shares.ratio_log2"
    );
    assert_eq!(
        field_of(&|c| c.limits.shares.as_mut().unwrap().max_per_update = 0),
        "limits.shares.max_per_update"
    );
    assert_eq!(
        field_of(&|c| c.limits.shares.as_mut().unwrap().max_per_update = 3),
        "limits.max_msg_bytes"
    );
    assert_eq!(
        field_of(&|c| {
            c.limits.max_step_norm = Some(1.0);
            c.limits.shares.as_mut().unwrap().step_weight = Some(0);
        }),
        "limits.shares.step_weight"
    );
    assert_eq!(
        field_of(&|c| c.limits.shares.as_mut().unwrap().step_weight = Some(64)),
        "limits.shares.step_weight"
    );
    // The JSON form, and that the rule is part of the chain id.
    let rule: ShareRule =
        serde_json::from_str(r#"{"ratio_log2": 6, "max_per_update": 64}"#).unwrap();
    assert_eq!(rule.max_per_update, 64);
    assert!(serde_json::from_str::<ShareRule>(r#"{"ratio_log2": 6}"#).is_err());
    assert_eq!(rule.step_weight, None);
    assert_eq!(
        serde_json::to_string(&rule).unwrap(),
        r#"{"ratio_log2":6,"max_per_update":64}"#,
        "absent step_weight is left out, so earlier chain ids hold"
    );
    let weighted: ShareRule =
        serde_json::from_str(r#"{"ratio_log2": 6, "max_per_update": 64, "step_weight": 64}"#)
            .unwrap();
    assert_eq!(weighted.step_weight, Some(64));
    assert_ne!(
        shares_genesis(AggregationRule::Mean).chain_id(),
        tiny_with(|c| {
            c.chain_name = "swarm-test-shares".to_owned();
            c.difficulty.initial_target = CompactTarget(0x1f0f_ffff);
            c.difficulty.asert =
                DifficultyParams::new(BLOCK_MS, 60_000, CompactTarget(0x1f0f_ffff)).unwrap();
            c.limits.max_msg_bytes = swarm_chain::update::msg_encoded_len(
                &swarm_chain::codec::UpdateCodec::F32,
                DIM,
                CAP as usize,
            ) as u32;
            c.limits.max_block_bytes =
                swarm_chain::HEADER_LEN as u32 + 4 + 4 * c.limits.max_msg_bytes;
        })
        .chain_id()
    );
}
