//! Staleness weights (genesis `limits.lag_weights`): in a block holding an update on the
//! parent and one on the grandparent, each weighs its lag's entry in the state rule
//! exactly as DESIGN.md §3.11 writes it, through the template and validation alike; a
//! block whose root ignores the weights is rejected and changes nothing; a block whose
//! updates all share one lag computes what the unweighted rule does, bit for bit; a base
//! outside the table is refused with its own error; and genesis refuses every malformed
//! table with its own field error.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use swarm_chain::aggregate::AggregationRule;
use swarm_chain::share::ShareRule;
use swarm_chain::testkit::*;
use swarm_chain::{
    BlockHash, ChainError, Disposition, Genesis, GenesisConfig, SealedHeader, UpdateMsg,
    apply_updates,
};

/// The tiny genesis (mean, sgd lr 1, staleness 1) with `weights` as its lag table.
fn lag_genesis(weights: &[u32]) -> Genesis {
    tiny_with(|c| {
        c.chain_name = "swarm-test-lag".to_owned();
        c.limits.lag_weights = Some(weights.to_vec());
    })
}

/// Genesis, a view holding block 1, and block 1's header.
fn setup(g: &Genesis) -> (MemView, SealedHeader) {
    let mut view = MemView::new(g);
    let b1 = block_on(g, &view, g.header(), vec![msg(g, g.header().hash(), 1)]);
    let h1 = accept(g, &mut view, b1);
    (view, h1)
}

/// A known block's height in `view`.
fn height_in(view: &MemView) -> impl Fn(&BlockHash) -> Option<u64> + '_ {
    |h| view.blocks.get(h).map(|(h, _)| h.height)
}

/// `mean` under weights, as §3.11 writes it: `c_i = ((n * w_i) as f32) / (W as f32)`,
/// `s = ((+0.0 + c_1*g_1) + c_2*g_2) + ...`, then `s / (n as f32)`; sgd lr 1 subtracts it.
fn expected_params(parent: &[f32], msgs: &[UpdateMsg], weights: &[u64]) -> Vec<f32> {
    let n = msgs.len() as u64;
    let total: u64 = weights.iter().sum();
    let mut s = vec![0.0f32; parent.len()];
    for (m, &w) in msgs.iter().zip(weights) {
        let c = (n * w) as f32 / total as f32;
        for (a, &x) in s.iter_mut().zip(m.update()) {
            *a += c * x;
        }
    }
    parent
        .iter()
        .zip(&s)
        .map(|(&p, &x)| p - 1.0f32 * (x / n as f32))
        .collect()
}

#[test]
fn a_late_update_weighs_its_lag_entry_in_template_and_validation() {
    let g = lag_genesis(&[3, 1]);
    let (mut view, h1) = setup(&g);
    let fresh = msg(&g, h1.hash(), 2);
    let late = msg(&g, g.header().hash(), 3);
    let b2 = block_on(&g, &view, &h1, vec![fresh.clone(), late]);
    let order: Vec<u64> = b2
        .msgs()
        .iter()
        .map(|m| if m.id() == fresh.id() { 3 } else { 1 })
        .collect();
    let want = expected_params(view.state_of(&h1.hash()).params(), b2.msgs(), &order);
    let h2 = accept(&g, &mut view, b2.clone());
    assert_eq!(view.state_of(&h2.hash()).params(), want.as_slice());

    // The same two updates weighed alike (no table) move the model elsewhere: the weights
    // are what the root commits to.
    let even = expected_params(view.state_of(&h1.hash()).params(), b2.msgs(), &[1, 1]);
    assert_ne!(even, want, "the weights must change the state");
}

#[test]
fn a_block_whose_root_ignores_the_lag_weights_is_rejected_and_changes_nothing() {
    let g = lag_genesis(&[3, 1]);
    let (view, h1) = setup(&g);
    let msgs = vec![msg(&g, h1.hash(), 2), msg(&g, g.header().hash(), 3)];
    let good = block_on(&g, &view, &h1, msgs);
    // The root of plain `mean` over the same body, as a miner ignoring the table has it.
    let plain = tiny();
    let wrong = apply_updates(
        &plain,
        2,
        &view.state_of(&h1.hash()),
        good.msgs(),
        height_in(&view),
    )
    .unwrap()
    .model_root();
    assert_ne!(wrong, good.header().model_root);
    let bad = remine(good, |h| h.model_root = wrong);
    let known = view.blocks.len();
    let err = reject(&g, &view, bad);
    assert!(
        matches!(err, ChainError::ModelRootMismatch { .. }),
        "got {err}"
    );
    assert_eq!(err.disposition(), Disposition::Invalid);
    assert_eq!(view.blocks.len(), known);
}

#[test]
fn updates_that_share_one_lag_compute_the_unweighted_rule_bit_for_bit() {
    for rule in [
        AggregationRule::Mean,
        AggregationRule::SqrtScaledMean,
        AggregationRule::Median,
        AggregationRule::SqrtScaledMedian,
    ] {
        let weighted = tiny_with(|c| {
            c.aggregation = rule;
            c.limits.lag_weights = Some(vec![3, 1]);
        });
        let plain = tiny_with(|c| c.aggregation = rule);
        let (view, h1) = setup(&weighted);
        let parent = view.state_of(&h1.hash());
        let heights = height_in(&view);
        for base in [h1.hash(), weighted.header().hash()] {
            let msgs: Vec<UpdateMsg> = (10..13).map(|s| msg(&weighted, base, s)).collect();
            let a = apply_updates(&weighted, 2, &parent, &msgs, &heights).unwrap();
            let b = apply_updates(&plain, 2, &parent, &msgs, &heights).unwrap();
            assert_eq!(a.params(), b.params(), "{rule}");
        }
    }
}

#[test]
fn a_base_outside_the_table_is_refused_with_its_own_error() {
    let g = lag_genesis(&[3, 1]);
    let (view, h1) = setup(&g);
    let parent = view.state_of(&h1.hash());
    let msgs = vec![msg(&g, h1.hash(), 2)];
    // Unknown base.
    let err = apply_updates(&g, 2, &parent, &msgs, |_| None).unwrap_err();
    assert!(
        matches!(err, ChainError::LagOutsideWindow { index: 0, .. }),
        "got {err}"
    );
    assert_eq!(err.disposition(), Disposition::Invalid);
    // Two blocks behind the parent (block 4 on a base at 1), where the table (staleness 1)
    // has no entry.
    let err = apply_updates(&g, 4, &parent, &msgs, height_in(&view)).unwrap_err();
    assert!(
        matches!(err, ChainError::LagOutsideWindow { staleness: 1, .. }),
        "got {err}"
    );
    // A base at or above the block's height.
    let err = apply_updates(&g, 1, &parent, &msgs, height_in(&view)).unwrap_err();
    assert!(
        matches!(err, ChainError::LagOutsideWindow { .. }),
        "got {err}"
    );
}

/// The field a genesis with `edit` applied to the tiny one is refused on.
fn refused(edit: impl FnOnce(&mut GenesisConfig)) -> (String, String) {
    let mut c = tiny_config();
    edit(&mut c);
    let dim = c.model.param_count as usize;
    match Genesis::new(c, initial_params(dim)) {
        Err(ChainError::GenesisField {
            field, expected, ..
        }) => (field.to_string(), expected),
        other => panic!("expected a field error, got {other:?}"),
    }
}

#[test]
fn genesis_refuses_every_malformed_lag_table() {
    let table = "limits.lag_weights";
    for bad in [vec![3], vec![3, 2, 1], vec![]] {
        let (field, expected) = refused(|c| c.limits.lag_weights = Some(bad.clone()));
        assert_eq!(field, table, "{bad:?}");
        assert!(expected.contains("2 entries"), "{bad:?}: {expected}");
    }
    for bad in [vec![3, 0], vec![17, 1]] {
        let (field, expected) = refused(|c| c.limits.lag_weights = Some(bad.clone()));
        assert_eq!(field, table, "{bad:?}");
        assert!(expected.contains("1..=16"), "{bad:?}: {expected}");
    }
    let (field, _) = refused(|c| {
        c.aggregation = AggregationRule::TrimmedMean { k: 0 };
        c.limits.lag_weights = Some(vec![3, 1]);
    });
    assert_eq!(field, "aggregation");
    // 4096 updates x 1024 shares x 16 = 2^26: a block's weight total could leave f32's
    // exact integers.
    let (field, expected) = refused(|c| {
        c.limits.max_updates = 4096;
        c.limits.shares = Some(ShareRule {
            ratio_log2: 4,
            max_per_update: 1024,
            step_weight: None,
        });
        c.limits.lag_weights = Some(vec![16, 1]);
    });
    assert_eq!(field, table);
    assert!(expected.contains("2^24"), "{expected}");
    // The table is part of the chain's identity: the same genesis without it is another
    // chain.
    assert_ne!(
        lag_genesis(&[3, 1]).chain_id(),
        lag_genesis(&[3, 2]).chain_id()
    );
}
