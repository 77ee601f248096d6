//! The RPC against an in-process chain service on a small stored chain: status, blocks by
//! height and hash, headers, messages, the model download and summary, metrics, and errors
//! that name what was not found (404) or malformed (400).

#![allow(clippy::unwrap_used)]

mod chainkit;
use chainkit as support;

use std::sync::Arc;

use serde_json::Value;
use swarm_chain::tree::Chain;
use swarm_node::metrics::Metrics;
use swarm_node::rpc::{self, RpcCtx};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// A bare HTTP/1.1 GET: (status, body).
async fn get(addr: std::net::SocketAddr, path: &str) -> (u16, Vec<u8>) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let head = std::str::from_utf8(&buf[..split]).unwrap();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    assert!(
        !head
            .to_ascii_lowercase()
            .contains("transfer-encoding: chunked"),
        "test client expects a Content-Length body"
    );
    (status, buf[split + 4..].to_vec())
}

async fn get_json(addr: std::net::SocketAddr, path: &str) -> (u16, Value) {
    let (status, body) = get(addr, path).await;
    (status, serde_json::from_slice(&body).unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rpc_serves_a_stored_chain() {
    let dir = tempfile::tempdir().unwrap();
    let mut chain = Chain::open(dir.path(), support::genesis()).unwrap();
    support::grow(&mut chain, 5, 11);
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
    };
    let (addr, server) = rpc::serve("127.0.0.1:0".parse().unwrap(), ctx)
        .await
        .unwrap();

    let (code, s) = get_json(addr, "/status").await;
    assert_eq!(code, 200);
    assert_eq!(s["height"], 5);
    assert_eq!(s["tip"], tip.hash.to_hex());
    assert_eq!(s["total_work"], tip.work.to_string());
    assert_eq!(s["chain_id"], svc.chain.genesis().chain_id().to_hex());
    assert_eq!(s["mempool"]["count"], 0);

    // Block by height and by hash: the same block.
    let (code, by_height) = get_json(addr, "/blocks/3").await;
    assert_eq!(code, 200);
    let (_, by_hash) = get_json(addr, &format!("/blocks/{}", b3.hash())).await;
    assert_eq!(by_height, by_hash);
    assert_eq!(by_height["header"]["hash"], b3.hash().to_hex());
    assert_eq!(by_height["header"]["height"], 3);
    assert_eq!(by_height["best_chain"], true);
    assert_eq!(by_height["msgs"].as_array().unwrap().len(), b3.msgs().len());

    // Not found names the missing thing; malformed ids are 400.
    let (code, e) = get_json(addr, "/blocks/99").await;
    assert_eq!(code, 404);
    assert!(e["error"].as_str().unwrap().contains("height 99"), "{e}");
    let unknown = "ab".repeat(32);
    let (code, e) = get_json(addr, &format!("/blocks/{unknown}")).await;
    assert_eq!(code, 404);
    assert!(e["error"].as_str().unwrap().contains(&unknown), "{e}");
    let (code, e) = get_json(addr, "/blocks/not-a-block").await;
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("not-a-block"), "{e}");

    // Headers range.
    let (code, hs) = get_json(addr, "/headers?from=2&count=3").await;
    assert_eq!(code, 200);
    let heights: Vec<u64> = hs
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["height"].as_u64().unwrap())
        .collect();
    assert_eq!(heights, vec![2, 3, 4]);
    let (code, _) = get_json(addr, "/headers?from=0&count=5000").await;
    assert_eq!(code, 400);

    // A message by id (mined, so found in the chain) and an unknown one.
    let m = &b3.msgs()[0];
    let (code, v) = get_json(addr, &format!("/msg/{}", m.id())).await;
    assert_eq!(code, 200);
    assert_eq!(v["block"], b3.hash().to_hex());
    assert_eq!(v["pseudonym"], hex::encode(m.pseudonym()));
    let (code, e) = get_json(addr, &format!("/msg/{}", "00".repeat(32))).await;
    assert_eq!(code, 404);
    assert!(e["error"].as_str().unwrap().contains("message"), "{e}");

    // The model after the tip: raw f32 LE and the summary.
    let (code, bytes) = get(addr, "/model/5").await;
    assert_eq!(code, 200);
    let params: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(params, tip_params);
    let (code, sum) = get_json(addr, &format!("/model/{}/summary", tip.hash)).await;
    assert_eq!(code, 200);
    assert_eq!(sum["param_count"], tip_params.len());
    assert_eq!(sum["model_root"], tip.model_root.to_hex());
    let (code, _) = get_json(addr, "/model/77/summary").await;
    assert_eq!(code, 404);

    // Metrics text.
    let (code, text) = get(addr, "/metrics").await;
    assert_eq!(code, 200);
    let text = String::from_utf8(text).unwrap();
    assert!(text.contains("swarm_height 5\n"), "{text}");
    assert!(text.contains("swarm_blocks_accepted_total 5\n"));

    let (code, pool) = get_json(addr, "/mempool").await;
    assert_eq!(code, 200);
    assert_eq!(pool["tip"], tip.hash.to_hex());
    let (code, peers) = get_json(addr, "/peers").await;
    assert_eq!(code, 200);
    assert_eq!(peers, serde_json::json!([]));

    server.abort();
    svc.service.shutdown().await;
}
