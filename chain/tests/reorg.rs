//! Fork choice over real blocks: the heavier branch wins, the tip state equals a replay of
//! the winning branch from genesis, switching back works, an equal-work branch does not
//! cause a reorg, orphans connect when their parent arrives, and invalid marks follow the
//! error's disposition.

#![allow(clippy::unwrap_used)]

use swarm_chain::testkit as kit;

use std::collections::HashSet;

use kit::{BLOCK_MS, NOW, genesis, mine_on, replay, replay_best, seal_with_pow};
use swarm_chain::blocktree::{Accepted, Chain, ChainOptions};
use swarm_chain::{Block, BlockHash, ChainError, Disposition, Header, MsgId};

fn open(dir: &std::path::Path) -> Chain {
    let opts = ChainOptions {
        snapshot_interval: 2,
        ..ChainOptions::default()
    };
    Chain::open_with(dir, genesis(), opts).unwrap()
}

fn ids(blocks: &[&Block]) -> HashSet<MsgId> {
    blocks.iter().flat_map(|b| b.msg_ids()).collect()
}

#[track_caller]
fn assert_tip_is_replay(c: &Chain, branch: &[Block]) {
    let want = replay(c.genesis(), branch);
    assert_eq!(
        c.tip_state(),
        &want,
        "tip state differs from a replay of the branch"
    );
    assert_eq!(c.tip().model_root, want.model_root());
    assert_eq!(c.tip().hash, branch.last().unwrap().hash());
    for (i, b) in branch.iter().enumerate() {
        assert_eq!(
            c.best_hash(i as u64 + 1),
            Some(b.hash()),
            "best chain at {}",
            i + 1
        );
        let s = c.state_at(&b.hash()).unwrap().unwrap();
        assert_eq!(
            s,
            replay(c.genesis(), &branch[..=i]),
            "state_at height {}",
            i + 1
        );
    }
    assert_eq!(c.best_hash(branch.len() as u64 + 1), None);
}

#[test]
fn heavier_branch_wins_ties_do_not_reorg_and_switching_back_works() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = open(dir.path());
    let g0 = c.tip().hash;

    let a1 = mine_on(&c, g0, 1);
    let r = c.accept_block(a1.clone(), NOW).unwrap();
    assert!(
        matches!(&r, Accepted::NewTip { connected, reorg: None, .. } if *connected == vec![a1.hash()])
    );
    let a2 = mine_on(&c, a1.hash(), 2);
    c.accept_block(a2.clone(), NOW).unwrap();
    assert_tip_is_replay(&c, &[a1.clone(), a2.clone()]);

    // A competing branch from genesis: shorter, then equal work (first seen stays).
    let b1 = mine_on(&c, g0, 11);
    assert_eq!(
        c.accept_block(b1.clone(), NOW).unwrap(),
        Accepted::SideChain
    );
    let b2 = mine_on(&c, b1.hash(), 12);
    assert_eq!(
        c.accept_block(b2.clone(), NOW).unwrap(),
        Accepted::SideChain
    );
    assert_eq!(
        c.work_of(&b2.hash()),
        c.work_of(&a2.hash()),
        "the test needs equal work"
    );
    assert_eq!(c.tip().hash, a2.hash(), "equal work must not reorg");
    assert_eq!(
        c.accept_block(b2.clone(), NOW).unwrap(),
        Accepted::Duplicate
    );

    // One more block makes B heavier: reorg to it.
    let b3 = mine_on(&c, b2.hash(), 13);
    match c.accept_block(b3.clone(), NOW).unwrap() {
        Accepted::NewTip {
            tip,
            connected,
            reorg: Some(reorg),
        } => {
            assert_eq!(tip.hash, b3.hash());
            assert_eq!(connected, vec![b1.hash(), b2.hash(), b3.hash()]);
            assert_eq!(reorg.fork_point, g0);
            assert_eq!(reorg.disconnected, vec![a2.hash(), a1.hash()]);
            let returned: HashSet<MsgId> = reorg.returned_msgs.iter().map(|m| m.id()).collect();
            assert_eq!(returned, ids(&[&a1, &a2]));
        }
        other => panic!("expected a reorg, got {other:?}"),
    }
    assert_tip_is_replay(&c, &[b1.clone(), b2.clone(), b3.clone()]);
    assert!(c.tip().work > c.work_of(&a2.hash()).unwrap());

    // Back to A: a3 ties (no reorg), a4 wins.
    let a3 = mine_on(&c, a2.hash(), 3);
    assert_eq!(
        c.accept_block(a3.clone(), NOW).unwrap(),
        Accepted::SideChain
    );
    let a4 = mine_on(&c, a3.hash(), 4);
    match c.accept_block(a4.clone(), NOW).unwrap() {
        Accepted::NewTip {
            connected,
            reorg: Some(reorg),
            ..
        } => {
            assert_eq!(connected, vec![a1.hash(), a2.hash(), a3.hash(), a4.hash()]);
            assert_eq!(reorg.disconnected, vec![b3.hash(), b2.hash(), b1.hash()]);
        }
        other => panic!("expected a reorg back, got {other:?}"),
    }
    let a_branch = [a1, a2, a3, a4];
    assert_tip_is_replay(&c, &a_branch);

    // Sync queries on the best chain.
    let loc = c.locator();
    assert_eq!(loc.first(), Some(&a_branch[3].hash()));
    assert_eq!(loc.last(), Some(&g0));
    let after: Vec<BlockHash> = c
        .headers_after(&[b3.hash(), a_branch[1].hash()], 10)
        .iter()
        .map(|h| h.hash())
        .collect();
    assert_eq!(after, vec![a_branch[2].hash(), a_branch[3].hash()]);
    let range = c.block_range(1, 2).unwrap();
    assert_eq!(
        range.iter().map(Block::hash).collect::<Vec<_>>(),
        vec![a_branch[0].hash(), a_branch[1].hash()]
    );

    // Reopening resumes at the same tip and state.
    let tip = c.tip();
    let state = c.tip_state().clone();
    drop(c);
    let c = open(dir.path());
    assert_eq!(c.tip(), tip);
    assert_eq!(c.tip_state(), &state);
    assert_tip_is_replay(&c, &a_branch);
    assert!(c.contains(&b3.hash()), "side branch kept");
}

#[test]
fn orphans_connect_when_the_parent_arrives() {
    let src_dir = tempfile::tempdir().unwrap();
    let mut src = open(src_dir.path());
    let g0 = src.tip().hash;
    let mut blocks = Vec::new();
    let mut parent = g0;
    for seed in 1..=3 {
        let b = mine_on(&src, parent, seed);
        src.accept_block(b.clone(), NOW).unwrap();
        parent = b.hash();
        blocks.push(b);
    }

    let dir = tempfile::tempdir().unwrap();
    let mut c = open(dir.path());
    let r = c.accept_block(blocks[2].clone(), NOW).unwrap();
    assert_eq!(
        r,
        Accepted::Orphan {
            missing_parent: blocks[1].hash()
        }
    );
    let r = c.accept_block(blocks[1].clone(), NOW).unwrap();
    assert_eq!(
        r,
        Accepted::Orphan {
            missing_parent: blocks[0].hash()
        }
    );
    assert_eq!(
        c.accept_block(blocks[1].clone(), NOW).unwrap(),
        Accepted::Duplicate
    );
    assert_eq!(c.orphan_count(), 2);
    match c.accept_block(blocks[0].clone(), NOW).unwrap() {
        Accepted::NewTip {
            tip,
            connected,
            reorg: None,
        } => {
            assert_eq!(tip.hash, blocks[2].hash());
            assert_eq!(
                connected,
                blocks.iter().map(Block::hash).collect::<Vec<_>>()
            );
        }
        other => panic!("expected the orphans to connect, got {other:?}"),
    }
    assert_eq!(c.orphan_count(), 0);
    assert_tip_is_replay(&c, &blocks);
}

#[test]
fn invalid_blocks_are_marked_mutated_copies_are_not() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = open(dir.path());
    let g0 = c.tip().hash;
    let good = mine_on(&c, g0, 1);

    // Same header, another body: only this copy is bad; the real block is still accepted.
    let other = mine_on(&c, g0, 2);
    let mutated = Block::new(*good.header(), other.msgs().to_vec());
    let err = c.accept_block(mutated, NOW).unwrap_err();
    assert_eq!(err.disposition(), Disposition::Mutated, "{err}");
    assert_eq!(c.invalid_reason(&good.hash()).unwrap(), None);

    // A header committing to the wrong model root is invalid, and so are its children.
    let mut h: Header = good.header().unseal();
    h.model_root = other.header().model_root;
    let bad = Block::new(seal_with_pow(h), good.msgs().to_vec());
    let err = c.accept_block(bad.clone(), NOW).unwrap_err();
    assert!(matches!(err, ChainError::ModelRootMismatch { .. }), "{err}");
    assert!(c.invalid_reason(&bad.hash()).unwrap().is_some());
    let err = c.accept_block(bad.clone(), NOW).unwrap_err();
    assert!(matches!(err, ChainError::KnownInvalid { .. }), "{err}");
    let child = Header {
        height: 2,
        parent: bad.hash(),
        timestamp_ms: h.timestamp_ms + BLOCK_MS,
        ..h
    };
    let child = Block::new(seal_with_pow(child), good.msgs().to_vec());
    let err = c.accept_block(child.clone(), NOW).unwrap_err();
    assert!(matches!(err, ChainError::InvalidAncestor { .. }), "{err}");
    assert!(c.invalid_reason(&child.hash()).unwrap().is_some());

    // A future timestamp marks nothing, and the block is accepted once the clock catches up.
    let early = good.header().timestamp_ms - kit::BLOCK_MS * 7;
    let err = c.accept_block(good.clone(), early).unwrap_err();
    assert_eq!(err.disposition(), Disposition::Transient, "{err}");
    assert!(matches!(
        c.accept_block(good.clone(), NOW).unwrap(),
        Accepted::NewTip { .. }
    ));
    assert_eq!(c.tip().hash, good.hash());

    // An orphan waiting on a block that turns out invalid is marked with it.
    let mut h2: Header = mine_on(&c, good.hash(), 5).header().unseal();
    let real_root = h2.model_root;
    h2.model_root = other.header().model_root;
    let bad2 = Block::new(
        seal_with_pow(h2),
        mine_on(&c, good.hash(), 5).msgs().to_vec(),
    );
    assert_ne!(real_root, h2.model_root);
    let orphan = Header {
        height: 3,
        parent: bad2.hash(),
        timestamp_ms: h2.timestamp_ms + BLOCK_MS,
        ..h2
    };
    let orphan = Block::new(seal_with_pow(orphan), good.msgs().to_vec());
    assert_eq!(
        c.accept_block(orphan.clone(), NOW).unwrap(),
        Accepted::Orphan {
            missing_parent: bad2.hash()
        }
    );
    assert!(c.accept_block(bad2, NOW).is_err());
    assert!(c.invalid_reason(&orphan.hash()).unwrap().is_some());
    assert_eq!(c.orphan_count(), 0);

    // An orphan without valid proof of work is refused and takes no pool space.
    let mut no_pow = orphan.header().unseal();
    no_pow.parent = BlockHash::from_bytes([7; 32]);
    let target = swarm_consensus::Target::from_compact(no_pow.target).unwrap();
    while target.is_met_by(no_pow.hash().as_bytes()) {
        no_pow.nonce += 1;
    }
    let err = c
        .accept_block(Block::new(no_pow.seal(), vec![]), NOW)
        .unwrap_err();
    assert!(matches!(err, ChainError::BadProofOfWork { .. }), "{err}");
    assert_eq!(c.orphan_count(), 0);

    // Marks survive a restart.
    drop(c);
    let mut c = open(dir.path());
    let err = c.accept_block(bad, NOW).unwrap_err();
    assert!(matches!(err, ChainError::KnownInvalid { .. }), "{err}");
}

/// A small deterministic generator (the test needs no external randomness).
struct Lcg(u64);

impl Lcg {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

#[test]
fn random_trees_keep_fork_choice_and_state_invariants() {
    let mut reorgs = 0;
    for seed in 1..=3u64 {
        let mut rng = Lcg(seed);
        let src_dir = tempfile::tempdir().unwrap();
        let opts = ChainOptions {
            snapshot_interval: 3,
            ..ChainOptions::default()
        };
        let mut c = Chain::open_with(src_dir.path(), genesis(), opts).unwrap();
        let mut known = vec![c.tip().hash];
        let mut blocks = Vec::new();
        for i in 0..24u64 {
            // Prefer recent blocks as parents, so branches grow and overtake each other.
            let back = rng.below(known.len().min(4));
            let parent = known[known.len() - 1 - back];
            let b = mine_on(&c, parent, seed * 1000 + i);
            let r = c.accept_block(b.clone(), NOW).unwrap();
            if matches!(r, Accepted::NewTip { reorg: Some(_), .. }) {
                reorgs += 1;
            }
            known.push(b.hash());
            blocks.push(b);

            let best_work = known.iter().map(|h| c.work_of(h).unwrap()).max().unwrap();
            let first_best = *known
                .iter()
                .find(|h| c.work_of(h) == Some(best_work))
                .unwrap();
            assert_eq!(
                c.tip().hash,
                first_best,
                "seed {seed} block {i}: most work, first seen"
            );
            assert_eq!(c.tip_state(), &replay_best(&c), "seed {seed} block {i}");
            if rng.below(6) == 0 {
                let tip = c.tip();
                drop(c);
                c = Chain::open_with(src_dir.path(), genesis(), opts).unwrap();
                assert_eq!(c.tip(), tip);
            }
        }

        // The same blocks in a shuffled order (orphans, side chains, reorgs) end on a tip
        // with the same work and the state that tip implies.
        let mut order = blocks.clone();
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let dir = tempfile::tempdir().unwrap();
        let mut d = Chain::open_with(dir.path(), genesis(), opts).unwrap();
        for b in order {
            d.accept_block(b, NOW).unwrap();
        }
        assert_eq!(d.orphan_count(), 0);
        assert_eq!(d.tip().work, c.tip().work, "seed {seed}");
        assert_eq!(d.tip_state(), &replay_best(&d), "seed {seed}");
        for b in &blocks {
            assert!(d.contains(&b.hash()));
        }
    }
    eprintln!("{reorgs} reorgs");
    assert!(reorgs >= 3, "the trees must exercise reorgs, got {reorgs}");
}
