//! The `sqrt_scaled_mean` rule through real blocks: a mined block of n updates moves the
//! model by exactly `sum / sqrt(n)` (sgd lr 1), validation accepts it, and a block whose
//! header commits to the plain mean's state instead is rejected (rule 7).

#![allow(clippy::unwrap_used, clippy::indexing_slicing)]

use swarm_chain::aggregate::AggregationRule;
use swarm_chain::blocktree::Chain;
use swarm_chain::state::ServerOptimizer;
use swarm_chain::testkit as kit;
use swarm_chain::{Block, ChainError, Header, apply_updates, build_template};

#[test]
fn a_block_moves_the_model_by_the_sum_over_root_n_and_validators_agree() {
    let g = kit::genesis_with(
        "sqrt-scaled",
        AggregationRule::SqrtScaledMean,
        ServerOptimizer::Sgd { lr: 1.0 },
    );
    let dir = tempfile::tempdir().unwrap();
    let mut chain = Chain::open(dir.path(), g.clone()).unwrap();
    let g0 = chain.tip().hash;

    let block = kit::mine_with(&chain, g0, 5, 4);
    let before = g.state().params().to_vec();
    let msgs = block.msgs();
    assert_eq!(msgs.len(), 4);
    let after = apply_updates(&g, 1, g.state(), msgs, |_| None).unwrap();
    for (j, (&b, &a)) in before.iter().zip(after.params()).enumerate() {
        // Block order from 0.0, then / sqrt(4) = 2 exactly, then w - 1 * g.
        let sum = msgs.iter().fold(0.0f32, |s, m| s + m.update()[j]);
        assert_eq!(a.to_bits(), (b - sum / 2.0).to_bits(), "param {j}");
    }
    chain.accept_block(block.clone(), kit::NOW).unwrap();
    assert_eq!(chain.tip().model_root, after.model_root());

    // The same body with the plain mean's model_root breaks rule 7.
    let mean_genesis = kit::genesis_with(
        "sqrt-scaled",
        AggregationRule::Mean,
        ServerOptimizer::Sgd { lr: 1.0 },
    );
    let parent = chain.header(&block.hash()).unwrap();
    let state = chain.state_at(&block.hash()).unwrap().unwrap();
    let next = kit::updates(&g, block.hash(), 6, 3);
    let t = build_template(
        &g,
        &chain,
        &parent,
        &state,
        next,
        parent.timestamp_ms + kit::BLOCK_MS,
    )
    .unwrap();
    let wrong = apply_updates(&mean_genesis, t.header.height, &state, &t.msgs, |_| None).unwrap();
    assert_ne!(wrong.model_root(), t.state.model_root());
    let forged = Header {
        model_root: wrong.model_root(),
        ..t.header
    };
    let bad = Block::new(kit::seal_with_pow(forged), t.msgs.clone());
    let err = chain.accept_block(bad, kit::NOW).unwrap_err();
    assert!(
        matches!(err, ChainError::ModelRootMismatch { .. }),
        "{err:?}"
    );
    let good = Block::new(kit::seal_with_pow(t.header), t.msgs);
    chain.accept_block(good, kit::NOW).unwrap();
    assert_eq!(chain.tip().model_root, t.state.model_root());
}
