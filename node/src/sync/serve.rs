//! Answers peers' sync requests from the chain service (headers, blocks) and the mempool
//! (updates), within the protocol's bounds.

use swarm_chain::{Block, Encode, MsgId, UpdateMsg};

use crate::chain_service::ChainHandle;
use crate::mempool::MempoolHandle;
use crate::wire::{self, ErrorCode, Request, Response};

/// How many best-chain blocks below the tip `GetUpdates` also searches: a peer rebuilding
/// a compact block we relayed asks for updates our mempool dropped when the block connected.
const RECENT_BLOCKS: u64 = 4;

/// The answer to a (decoded, bounded) request. `Status` is answered by the sync task
/// itself (it knows the local status); here it gets the chain's.
pub async fn answer(chain: &ChainHandle, mempool: &MempoolHandle, request: Request) -> Response {
    match request {
        Request::Status(_) => Response::Status(super::local_status(chain)),
        Request::GetHeaders { locator, max } => {
            let max = usize::try_from(max.min(wire::MAX_HEADERS)).unwrap_or(0);
            match chain.headers_after(locator, max).await {
                Ok(hs) => Response::Headers(hs),
                Err(_) => Response::Error(ErrorCode::Internal),
            }
        }
        Request::GetBlocks { hashes } => {
            let mut page: Vec<Block> = Vec::new();
            let mut size = 0usize;
            for h in hashes {
                let Ok(Some(b)) = chain.block(h).await else {
                    break; // unknown (or store error): answer the prefix we have
                };
                let len = b.encoded_len();
                if !page.is_empty() && size.saturating_add(len) > wire::BLOCK_PAGE_BYTES {
                    break;
                }
                size = size.saturating_add(len + 4);
                page.push(b.into_unchecked());
            }
            Response::Blocks(page)
        }
        Request::GetUpdates { ids } => Response::Updates(updates(chain, mempool, ids).await),
        // The router hands stem requests to the stem; one that reaches sync is not served.
        Request::Stem(_) => Response::Error(ErrorCode::Unavailable),
        Request::GetState { block } => {
            let height = chain.header(block).await.ok().flatten().map(|h| h.height);
            let best = match height {
                Some(h) => chain.header_at(h).await.ok().flatten().map(|h| h.hash()),
                None => None,
            };
            if best != Some(block) {
                return Response::Error(ErrorCode::Unavailable);
            }
            match chain.state_at(block).await {
                Ok(Some(s)) => Response::State(s),
                Ok(None) | Err(_) => Response::Error(ErrorCode::Unavailable),
            }
        }
    }
}

/// The held messages among `ids`, in the order asked (missing ones left out): the mempool
/// first, then the last few best-chain blocks.
async fn updates(chain: &ChainHandle, mempool: &MempoolHandle, ids: Vec<MsgId>) -> Vec<UpdateMsg> {
    let found = mempool.get_many(ids.clone()).await.unwrap_or_default();
    let mut out: Vec<Option<UpdateMsg>> = ids.iter().map(|_| None).collect();
    for (slot, m) in out.iter_mut().zip(found) {
        *slot = m;
    }
    if out.iter().any(Option::is_none) {
        let tip = chain.tip().height;
        let from = tip.saturating_sub(RECENT_BLOCKS - 1);
        let recent = chain
            .block_range(from, usize::try_from(RECENT_BLOCKS).unwrap_or(4))
            .await
            .unwrap_or_default();
        for b in &recent {
            for m in b.msgs() {
                let id = m.id();
                for (slot, want) in out.iter_mut().zip(&ids) {
                    if slot.is_none() && *want == id {
                        *slot = Some(m.clone());
                    }
                }
            }
        }
    }
    out.into_iter().flatten().collect()
}
