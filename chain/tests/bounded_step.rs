//! `limits.max_step_norm` (the block-step bound of the state rule) and `limits.max_samples`
//! (the bound on an update's sample claim): the bound holds bit for bit as DESIGN.md §3.12
//! writes it, a block that ignores it is rejected and changes nothing, and a claim above
//! the sample bound is rejected with its own error and never enters a template.

use swarm_chain::state::OptimizerState;
use swarm_chain::testkit::*;
use swarm_chain::validate::{l2_norm, validate_block};
use swarm_chain::{ChainError, Disposition, UpdateMsg, build_template};

/// The step bound of the tests: a fraction of one `update_vec` (norm ~0.6).
const STEP: f64 = 0.1;

/// §3.12's step bound written out from the spec, independent of the crate: scale `v` by
/// `(bound / |v|) as f32` when it is longer than `bound`.
fn spec_scale(v: &mut [f32], bound: f64) {
    let norm = l2_norm(v);
    if norm > bound {
        let c = (bound / norm) as f32;
        for x in v.iter_mut() {
            *x *= c;
        }
    }
}

#[test]
fn a_block_moves_the_model_at_most_max_step_norm_bit_for_bit() {
    let g = tiny_with(|c| c.limits.max_step_norm = Some(STEP));
    let mut view = MemView::new(&g);
    let genesis_state = view.state_of(&g.header().hash());
    let ms = msgs(&g, g.chain_id().into(), 3);
    // The tiny genesis aggregates by `mean` with sgd lr 1.
    let mut g_bar = vec![0.0f32; DIM];
    for m in &ms {
        for (a, &x) in g_bar.iter_mut().zip(m.update()) {
            *a += x;
        }
    }
    for a in &mut g_bar {
        *a /= 3.0;
    }
    assert!(
        l2_norm(&g_bar) > STEP * 2.0,
        "the test must exercise the bound"
    );
    spec_scale(&mut g_bar, STEP);
    let old = genesis_state.params();
    let stepped: Vec<f32> = old.iter().zip(&g_bar).map(|(&w, &d)| w - 1.0 * d).collect();
    let mut d: Vec<f32> = stepped.iter().zip(old).map(|(&n, &o)| n - o).collect();
    spec_scale(&mut d, STEP);
    let expected: Vec<f32> = old.iter().zip(&d).map(|(&o, &d)| o + d).collect();

    let b1 = block_on(&g, &view, g.header(), ms.clone());
    let h1 = accept(&g, &mut view, b1);
    let after = view.state_of(&h1.hash());
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(after.params()), bits(&expected));
    let moved: Vec<f32> = after
        .params()
        .iter()
        .zip(old)
        .map(|(&n, &o)| n - o)
        .collect();
    assert!(
        l2_norm(&moved) <= STEP * (1.0 + 1e-6),
        "{}",
        l2_norm(&moved)
    );

    // The same body committed to the unbounded state is invalid, and leaves the view as
    // it was.
    let unbounded = tiny();
    let mut view2 = MemView::new(&g);
    let t = block_on(&g, &view2, g.header(), ms.clone());
    let free_state =
        swarm_chain::apply_updates(&unbounded, 1, &genesis_state, &ms, |_| None).unwrap();
    let bad = remine(t, |h| h.model_root = free_state.model_root());
    let e = reject(&g, &view2, bad);
    assert!(matches!(e, ChainError::ModelRootMismatch { .. }), "{e}");
    assert_eq!(e.disposition(), Disposition::Invalid);
    // A step under the bound is not touched: one update scaled far down.
    let small: Vec<f32> = update_vec(5).iter().map(|x| x * 0.01).collect();
    let m = UpdateMsg::sign(parts(&g, g.chain_id().into(), 5, small.clone()), &key(5));
    let b = block_on(&g, &view2, g.header(), vec![m]);
    let h = accept(&g, &mut view2, b);
    let plain: Vec<f32> = old.iter().zip(&small).map(|(&w, &x)| w - x).collect();
    assert_eq!(bits(view2.state_of(&h.hash()).params()), bits(&plain));
}

#[test]
fn adam_moments_see_the_bounded_aggregate() {
    let opt = adam();
    let base = genesis_with(
        "bounded-adam",
        swarm_chain::aggregate::AggregationRule::Mean,
        opt,
    );
    let g = tiny_with(|c| {
        *c = base.config().clone();
        c.limits.max_step_norm = Some(STEP);
    });
    let mut view = MemView::new(&g);
    // One update of ~2.4, 24x the step bound (the tiny norm bound is 10).
    let big: Vec<f32> = update_vec(9).iter().map(|x| x * 4.0).collect();
    assert!(l2_norm(&big) < 10.0);
    let m = UpdateMsg::sign(parts(&g, g.chain_id().into(), 9, big), &key(9));
    let b = block_on(&g, &view, g.header(), vec![m]);
    let h = accept(&g, &mut view, b);
    let OptimizerState::Adam(st) = view.state_of(&h.hash()).optimizer().clone() else {
        panic!("adam state expected");
    };
    // m = (1 - beta1) * g_bar with |g_bar| <= STEP.
    assert!(
        l2_norm(&st.m) <= 0.1 * STEP * (1.0 + 1e-5),
        "{}",
        l2_norm(&st.m)
    );
}

#[test]
fn momentum_buffer_holds_the_bounded_aggregate_not_the_cut_step() {
    let opt = swarm_chain::state::ServerOptimizer::Momentum { lr: 2.0, beta: 0.5 };
    let base = genesis_with(
        "bounded-momentum",
        swarm_chain::aggregate::AggregationRule::Mean,
        opt,
    );
    let g = tiny_with(|c| {
        *c = base.config().clone();
        c.limits.max_step_norm = Some(STEP);
    });
    let mut view = MemView::new(&g);
    let old = view.state_of(&g.header().hash()).params().to_vec();
    let big: Vec<f32> = update_vec(9).iter().map(|x| x * 4.0).collect();
    let m = UpdateMsg::sign(parts(&g, g.chain_id().into(), 9, big.clone()), &key(9));
    let b = block_on(&g, &view, g.header(), vec![m]);
    let h1 = accept(&g, &mut view, b);
    let s1 = view.state_of(&h1.hash());
    let OptimizerState::Momentum(u) = s1.optimizer().clone() else {
        panic!("momentum state expected");
    };
    // The buffer is the aggregate cut to the bound before the optimizer, bit for bit...
    let mut g_bar = big;
    spec_scale(&mut g_bar, STEP);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&u), bits(&g_bar));
    // ...while lr 2 doubles the step, which the second cut brings back to the bound.
    let moved: Vec<f32> = s1.params().iter().zip(&old).map(|(&n, &o)| n - o).collect();
    assert!(
        (l2_norm(&moved) - STEP).abs() < STEP * 1e-5,
        "{}",
        l2_norm(&moved)
    );
    assert!((l2_norm(&u) - STEP).abs() < STEP * 1e-5, "{}", l2_norm(&u));
    // The next block, with no new direction of its own, still moves along the buffer.
    let tiny_update: Vec<f32> = update_vec(3).iter().map(|x| x * 1e-6).collect();
    let m = UpdateMsg::sign(parts(&g, h1.hash(), 3, tiny_update), &key(3));
    let b = block_on(&g, &view, &h1, vec![m]);
    let h2 = accept(&g, &mut view, b);
    let s2 = view.state_of(&h2.hash());
    let moved: Vec<f32> = s2
        .params()
        .iter()
        .zip(s1.params())
        .map(|(&n, &o)| n - o)
        .collect();
    // lr * beta * |u| = 2 * 0.5 * STEP, just under the bound.
    assert!(l2_norm(&moved) > 0.9 * STEP, "{}", l2_norm(&moved));
}

#[test]
fn a_sample_claim_over_max_samples_is_rejected_and_never_templated() {
    let g = tiny_with(|c| c.limits.max_samples = Some(1000));
    let view = MemView::new(&g);
    let base = g.chain_id().into();
    let with_samples = |seed: u64, samples: u64| {
        let mut p = parts(&g, base, seed, update_vec(seed));
        p.samples = samples;
        UpdateMsg::sign(p, &key(seed))
    };
    let at = with_samples(1, 1000);
    let over = with_samples(2, 1001);
    assert!(
        validate_block(
            &g,
            &view,
            block_on(&g, &view, g.header(), vec![at.clone()]),
            NOW
        )
        .is_ok()
    );
    let t = block_on(&g, &view, g.header(), vec![at.clone()]);
    let bad = commit_body_and_state(
        &g,
        &view.state_of(&g.header().hash()),
        t.header().unseal(),
        vec![at.clone(), over.clone()],
    );
    let e = reject(&g, &view, bad);
    assert!(
        matches!(
            e,
            ChainError::TooManySamples {
                index: 1,
                got: 1001,
                max: 1000
            }
        ),
        "{e}"
    );
    assert_eq!(e.disposition(), Disposition::Invalid);
    let t = build_template(
        &g,
        &view,
        g.header(),
        &view.state_of(&g.header().hash()),
        vec![at.clone(), over],
        next_ts(g.header()),
    )
    .unwrap();
    assert_eq!(t.msgs, vec![at]);
}
