//! Crash safety of the store: a write transaction dropped without commit leaves the previous
//! tip and state; a process killed with SIGKILL while writing blocks leaves a store that
//! opens at a consistent tip whose state is the replay of its best chain; a normal close
//! resumes at the tip; a store of another genesis is refused.

#![allow(clippy::unwrap_used)]

use swarm_chain::testkit as kit;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kit::{NOW, adam, genesis, genesis_with, grow, mine_on, replay_best};
use swarm_chain::ChainError;
use swarm_chain::aggregate::AggregationRule;
use swarm_chain::blocktree::{Accepted, Chain};
use swarm_chain::store::DB_FILE;

const CHILD_ENV: &str = "SWARM_CRASH_CHILD_DIR";

#[test]
fn dropped_write_transaction_leaves_the_previous_tip() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Chain::open(dir.path(), genesis()).unwrap();
    grow(&mut c, 2, 1);
    let tip = c.tip();
    let state = c.tip_state().clone();

    let next = mine_on(&c, tip.hash, 100);
    c.simulate_crash_before_next_commit();
    let err = c.accept_block(next.clone(), NOW).unwrap_err();
    assert!(matches!(err, ChainError::StoreIo(_)), "{err}");
    drop(c);

    let mut c = Chain::open(dir.path(), genesis()).unwrap();
    assert_eq!(c.tip(), tip);
    assert_eq!(c.tip_state(), &state);
    assert!(
        !c.contains(&next.hash()),
        "an uncommitted block must leave no trace"
    );
    assert_eq!(c.best_hash(tip.height + 1), None);
    // The block is simply accepted on retry.
    assert!(matches!(
        c.accept_block(next, NOW).unwrap(),
        Accepted::NewTip { .. }
    ));
    assert_eq!(c.tip_state(), &replay_best(&c));
}

#[test]
fn normal_close_resumes_at_the_tip() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = Chain::open(dir.path(), genesis()).unwrap();
    grow(&mut c, 5, 1);
    let (tip, state, locator) = (c.tip(), c.tip_state().clone(), c.locator());
    drop(c);
    let mut c = Chain::open(dir.path(), genesis()).unwrap();
    assert_eq!(c.tip(), tip);
    assert_eq!(c.tip_state(), &state);
    assert_eq!(c.locator(), locator);
    grow(&mut c, 1, 50);
    assert_eq!(c.tip().height, tip.height + 1);
    assert_eq!(c.tip_state(), &replay_best(&c));
}

#[test]
fn store_of_another_genesis_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let g1 = genesis();
    let g1_hash = g1.header().hash();
    drop(Chain::open(dir.path(), g1).unwrap());
    let g2 = genesis_with("other-chain", AggregationRule::Mean, adam());
    let g2_hash = g2.header().hash();
    match Chain::open(dir.path(), g2) {
        Err(ChainError::WrongGenesis { got, expected }) => {
            assert_eq!(got, g1_hash);
            assert_eq!(expected, g2_hash);
        }
        other => panic!("expected WrongGenesis, got {other:?}"),
    }
    // The refusal changed nothing: the right genesis still opens.
    assert_eq!(
        Chain::open(dir.path(), genesis()).unwrap().tip().hash,
        g1_hash
    );
}

/// Child side of `sigkill_while_writing_leaves_a_consistent_store`: grows the chain in the
/// directory named by the environment until killed. Does nothing when run directly.
#[test]
#[ignore = "run as a child process by sigkill_while_writing_leaves_a_consistent_store"]
fn crash_child_writer() {
    let Some(dir) = std::env::var_os(CHILD_ENV) else {
        return;
    };
    let mut c = Chain::open(Path::new(&dir), genesis()).unwrap();
    // Grow a bushy tree (parents among the last few blocks seen), so the kill also lands
    // in side-chain writes and reorgs, not only in simple extensions.
    let mut known = vec![c.tip().hash];
    let mut rng = c.tip().height.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    for i in 0.. {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let back = (rng % 3) as usize;
        let parent = known[known.len().saturating_sub(1 + back)];
        let b = mine_on(&c, parent, rng.wrapping_add(i));
        c.accept_block(b.clone(), NOW).unwrap();
        known.push(b.hash());
    }
}

#[test]
fn sigkill_while_writing_leaves_a_consistent_store() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut last_height = 0;
    for round in 0..3u64 {
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "crash_child_writer",
                "--ignored",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Let it open the store and write for a while, then kill -9 at an arbitrary point.
        let start = Instant::now();
        while !dir.path().join(DB_FILE).exists() && start.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(250 + 37 * round));
        child.kill().unwrap();
        child.wait().unwrap();

        // Chain::open itself checks the tip is indexed, the best-chain index is contiguous
        // up to it, and the kept tip state hashes to the tip header's model_root.
        let c = Chain::open(dir.path(), genesis()).unwrap();
        assert!(c.tip().height >= last_height, "the tip went backwards");
        assert_eq!(c.tip_state(), &replay_best(&c), "round {round}");
        last_height = c.tip().height;
        eprintln!("round {round}: reopened at height {last_height}");
    }
    assert!(last_height > 0, "the child never committed a block");
}
