//! The template chooses by the caller's priority, not by MsgId: an id costs nothing to
//! grind, so an attacker with many candidates whose ids sort first must not take the
//! slots of the ones the miner puts first (its own worker's, then each relaying peer's).

use swarm_chain::testkit::*;
use swarm_chain::{UpdateMsg, build_template};

#[test]
fn ground_low_msg_ids_cannot_shut_out_the_callers_first_candidates() {
    let g = tiny(); // blocks of at most 4 updates
    let view = MemView::new(&g);
    let base = g.chain_id().into();
    let honest = msg(&g, base, 1);
    // The attacker's grinding: of 200 fresh pseudonyms, keep the ids below the honest one.
    let ground: Vec<UpdateMsg> = (1000..1200)
        .map(|seed| msg(&g, base, seed))
        .filter(|m| m.id() < honest.id())
        .take(8)
        .collect();
    assert!(ground.len() >= 4, "grinding found {}", ground.len());
    let mut candidates = vec![honest.clone()];
    candidates.extend(ground.iter().cloned());
    let t = build_template(
        &g,
        &view,
        g.header(),
        &view.state_of(&g.header().hash()),
        candidates,
        next_ts(g.header()),
    )
    .unwrap();
    assert_eq!(t.msgs.len(), 4);
    assert!(t.msgs.contains(&honest), "the first candidate was shut out");
    // The block itself is in MsgId order, whatever the selection order was.
    assert!(t.msgs.windows(2).all(|w| w[0].id() < w[1].id()));
    // The caller's later candidates fill the rest in its order.
    for m in &ground[..3] {
        assert!(t.msgs.contains(m));
    }
}
