//! The RPC against an in-process chain service on a small stored chain, read through
//! swarm-api's client: status, blocks by height and hash, headers, messages, the model
//! download and summary, metrics, and errors that name what was not found (404) or
//! malformed (400).

#![allow(clippy::unwrap_used)]

mod support;
use swarm_chain::testkit as kit;

use std::sync::Arc;

use swarm_api::view::BlockView;
use swarm_api::{BlockId, RpcError};
use swarm_chain::blocktree::Chain;
use swarm_node::metrics::Metrics;
use swarm_node::rpc::{self, RpcCtx};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rpc_serves_a_stored_chain() {
    let dir = tempfile::tempdir().unwrap();
    let mut chain = Chain::open(dir.path(), kit::genesis()).unwrap();
    kit::grow(&mut chain, 5, 11);
    let tip = chain.tip();
    let b3 = chain.block_at(3).unwrap().unwrap();
    let tip_params = chain.tip_state().params().to_vec();
    let svc = support::services(chain);
    let metrics = Arc::new(Metrics::default());
    metrics.blocks_accepted.add(5);
    let ctx = RpcCtx {
        chain: svc.chain.clone(),
        mempool: svc.mempool.clone(),
        net: None,
        metrics,
        start_height: 0,
    };
    let (addr, server) = rpc::serve("127.0.0.1:0".parse().unwrap(), ctx)
        .await
        .unwrap();

    let c = support::client(addr);

    let s = support::rpc(&c, |c| c.status()).await.unwrap();
    assert_eq!(s.chain.height, 5);
    assert_eq!(s.chain.tip, tip.hash);
    assert_eq!(s.chain.total_work, tip.work.to_string());
    assert_eq!(s.chain.chain_id, svc.chain.genesis().chain_id());
    assert_eq!(s.live.mempool.count, 0);

    // Block by height and by hash: the same block.
    let by_height = support::rpc(&c, |c| c.block(BlockId::Height(3)))
        .await
        .unwrap();
    let h3 = b3.hash();
    let by_hash = support::rpc(&c, move |c| c.block(BlockId::Hash(h3)))
        .await
        .unwrap();
    assert_eq!(by_height, by_hash);
    assert_eq!(by_height.header.hash, b3.hash());
    assert_eq!(by_height.header.height, 3);
    assert!(by_height.best_chain);
    assert_eq!(by_height.msgs.len(), b3.msgs().len());

    // Not found names the missing thing; malformed ids are 400.
    let e = support::rpc(&c, |c| c.block(BlockId::Height(99)))
        .await
        .unwrap_err();
    assert!(
        matches!(&e, RpcError::NotFound(m) if m.contains("height 99")),
        "{e}"
    );
    let unknown = "ab".repeat(32);
    let id = BlockId::Hash(unknown.parse().unwrap());
    let e = support::rpc(&c, move |c| c.block(id)).await.unwrap_err();
    assert!(
        matches!(&e, RpcError::NotFound(m) if m.contains(&unknown)),
        "{e}"
    );
    let e = support::rpc(&c, |c| c.get_json::<BlockView>("/blocks/not-a-block"))
        .await
        .unwrap_err();
    assert!(
        matches!(&e, RpcError::Status { status: 400, message, .. } if message.contains("not-a-block")),
        "{e}"
    );

    // Headers range.
    let hs = support::rpc(&c, |c| c.headers(2, 3)).await.unwrap();
    let heights: Vec<u64> = hs.iter().map(|h| h.height).collect();
    assert_eq!(heights, vec![2, 3, 4]);
    let e = support::rpc(&c, |c| c.headers(0, 5000)).await.unwrap_err();
    assert!(matches!(e, RpcError::Status { status: 400, .. }), "{e}");

    // A message by id (mined, so found in the chain) and an unknown one.
    let m = b3.msgs()[0].clone();
    let id = m.id();
    let v = support::rpc(&c, move |c| c.msg(id)).await.unwrap();
    assert_eq!(v.block, Some(b3.hash()));
    assert_eq!(v.msg.pseudonym, hex::encode(m.pseudonym()));
    let none = "00".repeat(32).parse().unwrap();
    let e = support::rpc(&c, move |c| c.msg(none)).await.unwrap_err();
    assert!(
        matches!(&e, RpcError::NotFound(m) if m.contains("message")),
        "{e}"
    );

    // The model after the tip: raw f32 LE and the summary.
    let n = tip_params.len() as u64;
    let params = support::rpc(&c, move |c| c.model(BlockId::Height(5), n))
        .await
        .unwrap();
    assert_eq!(params, tip_params);
    let sum = support::rpc(&c, move |c| c.model_summary(BlockId::Hash(tip.hash)))
        .await
        .unwrap();
    assert_eq!(sum.param_count, tip_params.len());
    assert_eq!(sum.model_root, tip.model_root);
    let e = support::rpc(&c, |c| c.model_summary(BlockId::Height(77)))
        .await
        .unwrap_err();
    assert!(matches!(e, RpcError::NotFound(_)), "{e}");

    // Metrics text.
    let text = support::rpc(&c, |c| c.metrics()).await.unwrap();
    assert!(text.contains("swarm_height 5\n"), "{text}");
    assert!(text.contains("swarm_blocks_accepted_total 5\n"));

    let pool = support::rpc(&c, |c| c.mempool()).await.unwrap();
    assert_eq!(pool.tip, tip.hash);
    let peers = support::rpc(&c, |c| c.peers()).await.unwrap();
    assert!(peers.is_empty());

    server.abort();
    svc.service.shutdown().await;
}
