//! Pruning: a pruned node and an archival node fed the same blocks agree on every tip and
//! model root, through a reorg inside the kept window; the pruned one has deleted the old
//! bodies and states but kept headers and summaries, refuses a branch forking below its
//! floor without marking it invalid, and resumes after a restart.

#![allow(clippy::unwrap_used)]

use swarm_chain::blocktree::{Accepted, Chain, ChainOptions};
use swarm_chain::summary::BodySummary;
use swarm_chain::testkit::{self as kit, NOW, genesis, mine_on};
use swarm_chain::{Block, ChainError, Disposition};

const KEEP: u64 = 12;
const INTERVAL: u64 = 4;

fn pruned(dir: &std::path::Path) -> Chain {
    let opts = ChainOptions {
        snapshot_interval: INTERVAL,
        keep_blocks: Some(KEEP),
        ..ChainOptions::default()
    };
    Chain::open_with(dir, genesis(), opts).unwrap()
}

fn archival(dir: &std::path::Path) -> Chain {
    let opts = ChainOptions {
        snapshot_interval: INTERVAL,
        keep_blocks: None,
        ..ChainOptions::default()
    };
    Chain::open_with(dir, genesis(), opts).unwrap()
}

/// Mines `n` blocks on `parent` of the archival chain, feeding each to both chains.
fn extend(
    archive: &mut Chain,
    pruned: &mut Chain,
    parent: swarm_chain::BlockHash,
    n: u64,
    seed: u64,
) -> Vec<Block> {
    let mut at = parent;
    let mut out = Vec::new();
    for i in 0..n {
        let b = mine_on(archive, at, seed + i);
        at = b.hash();
        archive.accept_block(b.clone(), NOW).unwrap();
        pruned.accept_block(b.clone(), NOW).unwrap();
        assert_eq!(archive.tip(), pruned.tip(), "tips after block {i}");
        out.push(b);
    }
    out
}

fn anchor_for(tip: u64) -> u64 {
    (tip - KEEP) / INTERVAL * INTERVAL
}

/// Bodies below the anchor that the replay rule reads for the anchor's child.
fn window(c: &Chain) -> u64 {
    u64::from(c.genesis().limits().staleness_blocks) + 2
}

#[test]
fn pruned_and_archival_nodes_agree_through_a_reorg_and_old_bodies_go() {
    let (da, dp) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (mut a, mut p) = (archival(da.path()), pruned(dp.path()));
    let g0 = a.tip().hash;
    let blocks = extend(&mut a, &mut p, g0, 40, 100);
    assert_eq!(blocks.len(), 40);
    // From the archive's bodies, which it never deletes.
    let summaries: Vec<BodySummary> = (1..=40)
        .map(|h| BodySummary::of(&a.block_at(h).unwrap().unwrap()))
        .collect();

    let floor = anchor_for(40);
    assert_eq!(p.anchor(), floor);
    assert_eq!(a.anchor(), 0);
    let w = window(&p);
    for h in 1..=40u64 {
        let hash = p.best_hash(h).unwrap();
        assert_eq!(
            p.block_at(h).unwrap().is_some(),
            h > floor - w,
            "body at {h}"
        );
        assert!(a.block_at(h).unwrap().is_some());
        // Headers and what the bodies reported stay.
        assert_eq!(p.header_at(h), a.header_at(h));
        let want = summaries[usize::try_from(h - 1).unwrap()];
        assert_eq!(p.summary(&hash).unwrap(), Some(want), "summary at {h}");
        assert_eq!(a.summary(&hash).unwrap(), Some(want));
    }
    // The floor block keeps its state; below it states are gone.
    let at_floor = p.best_hash(floor).unwrap();
    assert_eq!(
        p.state_at(&at_floor).unwrap(),
        a.state_at(&at_floor).unwrap()
    );
    let below = p.best_hash(floor - 1).unwrap();
    let err = p.state_at(&below).unwrap_err();
    assert!(matches!(err, ChainError::Pruned { anchor, .. } if anchor == floor));
    assert_eq!(err.disposition(), Disposition::Internal);

    // A reorg inside the window: both switch, to the same tip and model root.
    let fork = a.best_hash(35).unwrap();
    let branch = extend(&mut a, &mut p, fork, 7, 500);
    assert_eq!(p.tip().hash, branch.last().unwrap().hash());
    assert_eq!(p.tip().height, 42);
    assert_eq!(p.tip_state(), a.tip_state());
    assert_eq!(p.tip_state(), &kit::replay_best(&a));
    // Replayed from what the pruned node kept: its anchor's state and the bodies above.
    assert_eq!(p.tip_state(), &kit::replay_best(&p));

    // A heavier branch forking below the floor: the archive reorgs to it, the pruned node
    // refuses it (it cannot rebuild the fork's state) and marks nothing invalid.
    let floor = p.anchor();
    let deep = a.best_hash(floor - 2).unwrap();
    let before = p.tip();
    let mut at = deep;
    let mut first = None;
    for i in 0..(42 - (floor - 2) + 2) {
        let b = mine_on(&a, at, 900 + i);
        at = b.hash();
        a.accept_block(b.clone(), NOW).unwrap();
        let got = p.accept_block(b.clone(), NOW);
        if first.is_none() {
            let err = got.unwrap_err();
            assert!(matches!(err, ChainError::Pruned { .. }), "{err}");
            first = Some(b.hash());
        } else {
            assert!(matches!(got, Ok(Accepted::Orphan { .. })), "{got:?}");
        }
    }
    assert_eq!(a.tip().hash, at, "the archive took the deep branch");
    assert_eq!(p.tip(), before);
    assert_eq!(p.invalid_reason(&first.unwrap()).unwrap(), None);
}

#[test]
fn a_pruned_node_restarts_where_it_stopped_and_keeps_pruning() {
    let (da, dp) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut a = archival(da.path());
    let mut p = pruned(dp.path());
    let g0 = a.tip().hash;
    extend(&mut a, &mut p, g0, 30, 1);
    let (tip, floor) = (p.tip(), p.anchor());
    assert_eq!(floor, anchor_for(30));
    drop(p);

    let mut p = pruned(dp.path());
    assert_eq!(p.tip(), tip);
    assert_eq!(p.anchor(), floor);
    assert_eq!(p.tip_state(), a.tip_state());
    let at = a.tip().hash;
    extend(&mut a, &mut p, at, 20, 200);
    assert_eq!(p.anchor(), anchor_for(50));
    let w = window(&p);
    assert!(p.block_at(anchor_for(50) - w).unwrap().is_none());
    assert!(p.block_at(anchor_for(50) - w + 1).unwrap().is_some());
    assert_eq!(p.tip_state().model_root(), a.tip().model_root);
}

#[test]
fn a_store_without_summaries_gets_them_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = archival(dir.path());
    kit::grow(&mut c, 5, 7);
    let want: Vec<_> = (1..=5)
        .map(|h| c.summary(&c.best_hash(h).unwrap()).unwrap().unwrap())
        .collect();
    drop(c);
    {
        // The previous layout: no summaries table, format 1.
        let db = redb::Database::create(dir.path().join(swarm_chain::store::DB_FILE)).unwrap();
        let tx = db.begin_write().unwrap();
        let summaries: redb::TableDefinition<'_, &[u8; 32], &[u8]> =
            redb::TableDefinition::new("summaries");
        tx.delete_table(summaries).unwrap();
        let meta: redb::TableDefinition<'_, &str, &[u8]> = redb::TableDefinition::new("meta");
        tx.open_table(meta)
            .unwrap()
            .insert("format", 1u32.to_le_bytes().as_slice())
            .unwrap();
        tx.commit().unwrap();
    }
    let c = archival(dir.path());
    for (i, w) in want.iter().enumerate() {
        let hash = c.best_hash(i as u64 + 1).unwrap();
        assert_eq!(c.summary(&hash).unwrap().as_ref(), Some(w));
    }
    assert!(want.iter().all(|s| s.updates == 3 && s.env_steps > 0));
}
