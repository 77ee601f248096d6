//! Starting from a snapshot: a chain opened from an archive's headers, one block's state
//! and the window's bodies follows the archive block for block to the same tip and model
//! root; a snapshot with a state that is not the anchor's, a header without its proof of
//! work, a gap in the headers, the wrong bodies, or a store that already holds a chain is
//! refused with its own error and writes nothing.

#![allow(clippy::unwrap_used)]

use swarm_chain::ChainError;
use swarm_chain::blocktree::{Chain, ChainOptions};
use swarm_chain::snapshot::Snapshot;
use swarm_chain::testkit::{self as kit, NOW, genesis};

const INTERVAL: u64 = 4;

fn opts() -> ChainOptions {
    ChainOptions {
        snapshot_interval: INTERVAL,
        keep_blocks: Some(12),
        ..ChainOptions::default()
    }
}

fn archive(dir: &std::path::Path, blocks: u64) -> Chain {
    let opts = ChainOptions {
        snapshot_interval: INTERVAL,
        keep_blocks: None,
        ..ChainOptions::default()
    };
    let mut c = Chain::open_with(dir, genesis(), opts).unwrap();
    kit::grow(&mut c, blocks, 40);
    c
}

fn window(c: &Chain) -> u64 {
    u64::from(c.genesis().limits().staleness_blocks) + 2
}

/// The snapshot of `c` anchored at best-chain height `anchor`.
fn snapshot_at(c: &Chain, anchor: u64) -> Snapshot {
    let headers = (1..=anchor).map(|h| c.header_at(h).unwrap()).collect();
    let state = c.state_at(&c.best_hash(anchor).unwrap()).unwrap().unwrap();
    let first = (anchor + 1).saturating_sub(window(c)).max(1);
    let bodies = (first..=anchor)
        .map(|h| c.block_at(h).unwrap().unwrap().into_unchecked())
        .collect();
    Snapshot {
        headers,
        state,
        bodies,
    }
}

#[test]
fn a_snapshot_synced_chain_follows_the_archive_to_the_same_tip() {
    let (da, ds) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = archive(da.path(), 40);
    let snap = snapshot_at(&a, 30);
    let mut s = Chain::open_from_snapshot(ds.path(), genesis(), opts(), snap, NOW).unwrap();
    assert_eq!(s.tip().hash, a.best_hash(30).unwrap());
    assert_eq!(s.anchor(), 30);
    assert_eq!(
        s.tip_state().model_root(),
        a.header_at(30).unwrap().model_root
    );
    // Every block above the anchor is validated in full and connects.
    for h in 31..=40 {
        let b = a.block_at(h).unwrap().unwrap().into_unchecked();
        s.accept_block(b, NOW).unwrap();
    }
    assert_eq!(s.tip(), a.tip());
    assert_eq!(s.tip_state(), a.tip_state());
    // Headers below the anchor are there; their bodies and states are not.
    assert_eq!(s.header_at(5), a.header_at(5));
    assert!(s.block_at(5).unwrap().is_none());
    let err = s.state_at(&a.best_hash(5).unwrap()).unwrap_err();
    assert!(
        matches!(err, ChainError::Pruned { anchor: 30, .. }),
        "{err}"
    );
    // It restarts as any pruned chain.
    let tip = s.tip();
    drop(s);
    let s = Chain::open_with(ds.path(), genesis(), opts()).unwrap();
    assert_eq!(s.tip(), tip);
}

#[track_caller]
fn refused(snap: Snapshot) -> ChainError {
    let dir = tempfile::tempdir().unwrap();
    let err = Chain::open_from_snapshot(dir.path(), genesis(), opts(), snap, NOW).unwrap_err();
    // Nothing was written: the store holds genesis alone.
    let c = Chain::open_with(dir.path(), genesis(), opts()).unwrap();
    assert_eq!(c.tip().height, 0);
    err
}

#[test]
fn every_kind_of_bad_snapshot_is_refused_with_its_own_error() {
    let da = tempfile::tempdir().unwrap();
    let a = archive(da.path(), 20);
    let good = || snapshot_at(&a, 16);

    let mut s = good();
    s.state = a.state_at(&a.best_hash(15).unwrap()).unwrap().unwrap();
    let err = refused(s);
    assert!(matches!(err, ChainError::ModelRootMismatch { .. }), "{err}");

    let mut s = good();
    s.headers[9] = kit::unmine(s.headers[9].unseal());
    let err = refused(s);
    assert!(matches!(err, ChainError::BadProofOfWork { .. }), "{err}");

    let mut s = good();
    s.headers.remove(7);
    let err = refused(s);
    assert!(matches!(err, ChainError::UnknownParent { .. }), "{err}");

    let mut s = good();
    s.bodies.remove(0);
    let err = refused(s);
    assert!(matches!(err, ChainError::Snapshot(_)), "{err}");

    let mut s = good();
    s.bodies[0] = a.block_at(3).unwrap().unwrap().into_unchecked();
    let err = refused(s);
    assert!(matches!(err, ChainError::Snapshot(_)), "{err}");

    let mut s = good();
    s.headers.clear();
    let err = refused(s);
    assert!(matches!(err, ChainError::Snapshot(_)), "{err}");

    // A store that already has a chain is not overwritten.
    let snap = good();
    let tip = a.tip();
    drop(a);
    let err = Chain::open_from_snapshot(da.path(), genesis(), opts(), snap, NOW).unwrap_err();
    assert!(matches!(err, ChainError::Snapshot(_)), "{err}");
    let c = Chain::open_with(da.path(), genesis(), opts()).unwrap();
    assert_eq!(c.tip(), tip);
}
