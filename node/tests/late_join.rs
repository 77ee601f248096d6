//! A late joiner: two nodes build a chain, a third starts from genesis, syncs the whole
//! chain from them, and then its own updates enter blocks.

mod support;

use std::time::Duration;

use swarm_node::node::Node;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn late_joiner_syncs_then_contributes_updates() {
    support::init_logs();
    let dir = tempfile::tempdir().unwrap();
    let genesis = support::write_genesis(dir.path(), &support::test_spec(0x1e10_0000));
    let (mut first, addrs) = support::setup(&genesis, dir.path(), 2).await;
    let (b, a) = (first.pop().unwrap(), first.pop().unwrap());
    let addr = addrs[0].clone();
    tokio::time::timeout(Duration::from_secs(120), async {
        while a.chain().tip().height < 12 {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("two nodes reach height 12");

    let c = Node::start(support::options(
        &genesis,
        &dir.path().join("late"),
        vec![addr],
        3,
    ))
    .await
    .unwrap();
    let joined_at = a.chain().tip();
    // Sync: C reaches (at least) the height A had when C started, on A's chain.
    tokio::time::timeout(Duration::from_secs(60), async {
        loop {
            let t = c.chain().tip();
            if t.height >= joined_at.height
                && a.chain()
                    .header_at(joined_at.height)
                    .await
                    .unwrap()
                    .map(|h| h.hash())
                    == c.chain()
                        .header_at(joined_at.height)
                        .await
                        .unwrap()
                        .map(|h| h.hash())
            {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .expect("late joiner syncs the chain it joined");

    // Contribution: C's own updates enter best-chain blocks, and all three agree.
    tokio::time::timeout(Duration::from_secs(90), async {
        loop {
            let tips = [a.chain().tip(), b.chain().tip(), c.chain().tip()];
            if c.metrics().own_updates_included.get() >= 3 && tips.iter().all(|t| *t == tips[0]) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
    .unwrap_or_else(|_| {
        panic!(
            "late joiner's updates did not enter the agreed chain: {} included",
            c.metrics().own_updates_included.get()
        )
    });
    for n in [a, b, c] {
        n.shutdown().await;
    }
}
