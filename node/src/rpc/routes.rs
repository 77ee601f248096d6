//! The route table and handlers (see the table in the module above).

use axum::Json;
use axum::Router;
use axum::extract::{Path, Query, State};
use axum::http::header::CONTENT_TYPE;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Deserialize;
use serde_json::Value;
use swarm_chain::block::Block;
use swarm_chain::{BlockHash, Checked, MsgId, UpdateMsg};

use super::{ApiError, RpcCtx};
use crate::metrics::LiveGauges;
use crate::wire::MAX_HEADERS;
use swarm_api::view::{
    BlockId, BlockSummary, BlockView, ChainStatus, FoundMsg, HeaderView, LastRound, Live,
    MempoolIds, MempoolView, MsgView, ParamSummary, PeerView, RoundPoint, StatusView,
};

/// How many best-chain blocks `/msg/{id}` searches after the mempool.
const MSG_SEARCH_BLOCKS: u64 = 64;
/// Default `count` of `/headers`.
const DEFAULT_HEADERS: u64 = 100;
/// Default and largest `count` of `/summaries` (each summary reads a whole block).
const DEFAULT_SUMMARIES: u64 = 100;
const MAX_SUMMARIES: u64 = 500;

type ApiResult<T> = Result<T, ApiError>;

/// Every route, over `ctx`.
pub fn router(ctx: RpcCtx) -> Router {
    Router::new()
        .route("/", get(super::dashboard::page))
        .route("/status", get(status))
        .route("/rounds", get(rounds))
        .route("/blocks/{id}", get(block))
        .route("/blocks/{id}/raw", get(block_raw))
        .route("/summaries", get(summaries))
        .route("/genesis", get(genesis))
        .route("/headers", get(headers))
        .route("/msg/{id}", get(msg))
        .route("/model/{id}", get(model))
        .route("/model/{id}/summary", get(model_summary))
        .route("/model/{id}/state", get(model_state_raw))
        .route("/mempool", get(mempool))
        .route("/peers", get(peers))
        .route("/metrics", get(metrics))
        .with_state(ctx)
}

/// Parses a path segment naming a block (a height or a hash).
///
/// # Errors
/// 400 naming the segment when it is neither form.
fn block_id(s: &str) -> ApiResult<BlockId> {
    s.parse().map_err(ApiError::bad_request)
}

async fn find_block(ctx: &RpcCtx, r: BlockId) -> ApiResult<Block<Checked>> {
    let found = match r {
        BlockId::Height(h) => ctx.chain.block_at(h).await?,
        BlockId::Hash(h) => ctx.chain.block(h).await?,
    };
    found.ok_or_else(|| ApiError::not_found(r.to_string()))
}

async fn status(State(ctx): State<RpcCtx>) -> ApiResult<Json<StatusView>> {
    let tip = ctx.chain.tip();
    let genesis = ctx.chain.genesis();
    let pool = ctx.mempool.status();
    let peers = match &ctx.net {
        Some(net) => net.peers().await.map(|p| p.len()).unwrap_or(0),
        None => 0,
    };
    let m = &ctx.metrics;
    Ok(Json(StatusView {
        chain: ChainStatus::of(genesis, &tip, ctx.chain.anchor()),
        live: Live {
            peers: peers as u64,
            mempool: MempoolView {
                count: pool.count as u64,
                bytes: pool.bytes as u64,
                for_tip: pool.for_tip as u64,
            },
            rounds: m.rounds.get(),
            hash_rate: Some(m.hash_rate.get()),
            last_round: LastRound {
                mean_return: Some(m.mean_return.get()),
                success_rate: Some(m.success_rate.get()),
                train_seconds: Some(m.round_train_seconds.get()),
                wait_seconds: Some(m.round_wait_seconds.get()),
                mine_seconds: Some(m.round_mine_seconds.get()),
                validate_seconds: Some(m.round_validate_seconds.get()),
            },
            blocks_mined: m.blocks_mined.get(),
            own_updates_included: m.own_updates_included.get(),
            start_height: ctx.start_height,
            privacy: m.privacy(),
        },
    }))
}

/// The local worker's last rounds, oldest first (the dashboard's own curve).
async fn rounds(State(ctx): State<RpcCtx>) -> Json<Vec<RoundPoint>> {
    Json(ctx.metrics.recent_rounds.snapshot())
}

async fn block(State(ctx): State<RpcCtx>, Path(id): Path<String>) -> ApiResult<Json<BlockView>> {
    let b = find_block(&ctx, block_id(&id)?).await?;
    let hash = b.hash();
    let best = ctx
        .chain
        .header_at(b.header().height)
        .await?
        .map(|h| h.hash())
        == Some(hash);
    Ok(Json(BlockView::from_block(&b, best)))
}

/// The hash a block reference names (a height on the best chain, or the hash itself).
async fn resolve(ctx: &RpcCtx, r: BlockId) -> ApiResult<BlockHash> {
    match r {
        BlockId::Hash(h) => Ok(h),
        BlockId::Height(h) => ctx
            .chain
            .header_at(h)
            .await?
            .map(|hd| hd.hash())
            .ok_or_else(|| ApiError::not_found(r.to_string())),
    }
}

/// The block's canonical encoding, as stored (what `swarm-cli verify` replays).
async fn block_raw(State(ctx): State<RpcCtx>, Path(id): Path<String>) -> ApiResult<Response> {
    let r = block_id(&id)?;
    let hash = resolve(&ctx, r).await?;
    let bytes = ctx
        .chain
        .block_bytes(hash)
        .await?
        .ok_or_else(|| ApiError::not_found(r.to_string()))?;
    Ok(([(CONTENT_TYPE, "application/octet-stream")], bytes).into_response())
}

/// Per-block learning-curve summaries of best-chain heights `from..from+count` (see
/// `swarm_api::view::BlockSummary`).
async fn summaries(
    State(ctx): State<RpcCtx>,
    Query(q): Query<HeadersQuery>,
) -> ApiResult<Json<Vec<BlockSummary>>> {
    let heights = best_heights(&ctx, &q, DEFAULT_SUMMARIES, MAX_SUMMARIES)?;
    let mut out = Vec::new();
    // One block per request to the chain service, so other requests interleave.
    for h in heights {
        match ctx.chain.summary_at(h).await? {
            Some((header, s)) => out.push(BlockSummary::from_parts(&header, &s)),
            None => break, // the best chain moved under us
        }
    }
    Ok(Json(out))
}

/// The genesis config (genesis.json's content), so a client can rebuild the task.
async fn genesis(State(ctx): State<RpcCtx>) -> ApiResult<Json<Value>> {
    let config = serde_json::to_value(ctx.chain.genesis().config()).map_err(|e| {
        ApiError::from(crate::NodeError::Genesis {
            field: "(config)".to_owned(),
            problem: format!("does not serialise: {e}"),
        })
    })?;
    Ok(Json(config))
}

#[derive(Debug, Deserialize)]
struct HeadersQuery {
    from: Option<u64>,
    count: Option<u64>,
}

/// The best-chain heights a `?from=H&count=N` query asks for, clipped to the tip: a count
/// over `max` is a bad request, a start above the tip is not found.
fn best_heights(
    ctx: &RpcCtx,
    q: &HeadersQuery,
    default: u64,
    max: u64,
) -> ApiResult<std::ops::Range<u64>> {
    let from = q.from.unwrap_or(0);
    let count = q.count.unwrap_or(default);
    if count > max {
        return Err(ApiError::bad_request(format!(
            "count {count} is more than {max}"
        )));
    }
    let tip = ctx.chain.tip().height;
    if from > tip {
        return Err(ApiError::not_found(format!(
            "height {from} (the tip is at {tip})"
        )));
    }
    Ok(from..from.saturating_add(count).min(tip.saturating_add(1)))
}

async fn headers(
    State(ctx): State<RpcCtx>,
    Query(q): Query<HeadersQuery>,
) -> ApiResult<Json<Vec<HeaderView>>> {
    let heights = best_heights(&ctx, &q, DEFAULT_HEADERS, u64::from(MAX_HEADERS))?;
    let mut out = Vec::new();
    for h in heights {
        match ctx.chain.header_at(h).await? {
            Some(hd) => out.push(HeaderView::from_header(&hd)),
            None => break, // the best chain moved under us
        }
    }
    Ok(Json(out))
}

async fn find_msg(ctx: &RpcCtx, id: MsgId) -> ApiResult<Option<(UpdateMsg, Option<BlockHash>)>> {
    if let Some(m) = ctx.mempool.get(id).await? {
        return Ok(Some((m, None)));
    }
    let tip = ctx.chain.tip().height;
    let from = tip.saturating_sub(MSG_SEARCH_BLOCKS - 1);
    let n = usize::try_from(MSG_SEARCH_BLOCKS).unwrap_or(64);
    for b in ctx.chain.block_range(from, n).await?.iter().rev() {
        if let Some(m) = b.msgs().iter().find(|m| m.id() == id) {
            return Ok(Some((m.clone(), Some(b.hash()))));
        }
    }
    Ok(None)
}

async fn msg(State(ctx): State<RpcCtx>, Path(id): Path<String>) -> ApiResult<Json<FoundMsg>> {
    let id: MsgId = id
        .parse()
        .map_err(|e| ApiError::bad_request(format!("message id {id:?}: {e}")))?;
    let (m, block) = find_msg(&ctx, id).await?.ok_or_else(|| {
        ApiError::not_found(format!(
            "message {id} (searched the mempool and the last {MSG_SEARCH_BLOCKS} blocks)"
        ))
    })?;
    Ok(Json(FoundMsg {
        msg: MsgView::from_msg(&m),
        block,
    }))
}

async fn model_state(
    ctx: &RpcCtx,
    id: &str,
) -> ApiResult<(BlockHash, swarm_chain::state::ModelState)> {
    let r = block_id(id)?;
    let hash = resolve(ctx, r).await?;
    let state = ctx
        .chain
        .state_at(hash)
        .await?
        .ok_or_else(|| ApiError::not_found(r.to_string()))?;
    Ok((hash, state))
}

async fn model(State(ctx): State<RpcCtx>, Path(id): Path<String>) -> ApiResult<Response> {
    let (_, state) = model_state(&ctx, &id).await?;
    let mut bytes = Vec::with_capacity(state.params().len() * 4);
    swarm_chain::encode::put_f32_slice(&mut bytes, state.params());
    Ok(([(CONTENT_TYPE, "application/octet-stream")], bytes).into_response())
}

/// The whole model state after a block (parameters and optimizer moments) in its
/// canonical encoding, the one `model_root` hashes: what a client starting from a
/// snapshot checks against the block's header.
async fn model_state_raw(State(ctx): State<RpcCtx>, Path(id): Path<String>) -> ApiResult<Response> {
    let (_, state) = model_state(&ctx, &id).await?;
    Ok(([(CONTENT_TYPE, "application/octet-stream")], state.encode()).into_response())
}

async fn model_summary(
    State(ctx): State<RpcCtx>,
    Path(id): Path<String>,
) -> ApiResult<Json<ParamSummary>> {
    let (hash, state) = model_state(&ctx, &id).await?;
    Ok(Json(ParamSummary::of(
        state.params(),
        hash,
        state.model_root(),
    )))
}

async fn mempool(State(ctx): State<RpcCtx>) -> ApiResult<Json<MempoolIds>> {
    let s = ctx.mempool.status();
    let ids = ctx.mempool.ids_for(s.tip).await?;
    Ok(Json(MempoolIds {
        tip: s.tip,
        count: s.count as u64,
        bytes: s.bytes as u64,
        for_tip: s.for_tip as u64,
        ids_on_tip: ids,
    }))
}

async fn peers(State(ctx): State<RpcCtx>) -> ApiResult<Json<Vec<PeerView>>> {
    let Some(net) = &ctx.net else {
        return Ok(Json(Vec::new()));
    };
    let list = net
        .peers()
        .await?
        .iter()
        .map(|p| PeerView {
            peer: p.peer.to_string(),
            addresses: p.addresses.iter().map(ToString::to_string).collect(),
            outbound: p.outbound,
            score: p.score,
        })
        .collect();
    Ok(Json(list))
}

async fn metrics(State(ctx): State<RpcCtx>) -> ApiResult<Response> {
    let pool = ctx.mempool.status();
    let peers = match &ctx.net {
        Some(net) => net.peers().await.map(|p| p.len()).unwrap_or(0),
        None => 0,
    };
    let live = LiveGauges {
        height: ctx.chain.tip().height,
        peers,
        mempool_count: pool.count,
        mempool_bytes: pool.bytes,
    };
    let text = ctx.metrics.render(&live);
    Ok(([(CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response())
}
