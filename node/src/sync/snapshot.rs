//! Snapshot sync: a fresh pruning node whose peer is far ahead (or has pruned, so that
//! no replay from genesis is possible) starts from a recent snapshot instead of replaying
//! every block, as Ethereum's snap sync and Bitcoin's assumeutxo do.
//!
//! From the one peer whose status triggered it: every header (`GetHeaders`, 2000 at a
//! time), the state after the highest multiple of the snapshot interval among them (at or
//! above the peer's anchor: a height whose state it keeps), and the bodies of the replay
//! window below that block (`GetBlocks`). The chain service checks the lot
//! (`swarm_chain::snapshot`: every header by the header rules, the state against its
//! header's `model_root`, the bodies against their headers) and reopens the chain from it;
//! headers-first sync then fetches the blocks above it as usual. Anything wrong (a peer
//! that lies, stalls or answers out of turn) fails the attempt, which changes nothing: the
//! node then syncs block by block as before.

use std::time::Duration;

use libp2p::PeerId;
use swarm_chain::blocktree::{DEFAULT_KEEP_BLOCKS, DEFAULT_SNAPSHOT_INTERVAL, TipInfo};
use swarm_chain::snapshot::{Snapshot, first_body_height};
use swarm_chain::{DecodeLimits, SealedHeader};

use crate::NodeError;
use crate::chain_service::ChainHandle;
use crate::network::NetworkClient;
use crate::wire::{MAX_GET_BLOCKS, MAX_HEADERS, Request, Response, Status};

/// Whether to start from `peer`'s snapshot: this node prunes (an archival one replays
/// from genesis), holds nothing but genesis, and the peer is on our chain with more work
/// and either has pruned or is more than a pruned node's window ahead.
#[must_use]
pub fn wanted(chain: &ChainHandle, local: &Status, peer: &Status) -> bool {
    chain.prunes()
        && local.height == 0
        && peer.genesis == local.genesis
        && peer.total_work > local.total_work
        && (peer.anchor > 0 || peer.height > DEFAULT_KEEP_BLOCKS)
}

/// Runs one snapshot sync from `peer` (module docs); returns the tip it starts from.
///
/// # Errors
/// A request that failed or timed out, an answer of the wrong kind or size, or the chain's
/// refusal of the snapshot.
pub async fn run(
    chain: &ChainHandle,
    net: &NetworkClient,
    limits: &DecodeLimits,
    peer: PeerId,
    status: Status,
    timeout: Duration,
) -> Result<TipInfo, NodeError> {
    let ask = |request: Request| async move {
        let bytes = tokio::time::timeout(timeout, net.request(peer, request.encode()))
            .await
            .map_err(|_| refused("a request timed out"))??;
        Response::decode(&bytes, limits)
    };

    let genesis = chain.genesis().header().hash();
    let mut headers: Vec<SealedHeader> = Vec::new();
    let most = status.height.saturating_add(u64::from(MAX_HEADERS));
    while (headers.len() as u64) < status.height {
        let last = headers.last().map_or(genesis, SealedHeader::hash);
        let locator = vec![last];
        match ask(Request::GetHeaders {
            locator,
            max: MAX_HEADERS,
        })
        .await?
        {
            Response::Headers(hs) if !hs.is_empty() => headers.extend(hs),
            _ => return Err(refused("no headers up to its tip")),
        }
        if headers.len() as u64 > most {
            return Err(refused("more headers than its height"));
        }
    }

    let interval = DEFAULT_SNAPSHOT_INTERVAL;
    let top = headers.len() as u64;
    let anchor = top
        .checked_div(interval)
        .and_then(|q| q.checked_mul(interval))
        .unwrap_or(0)
        .max(status.anchor);
    if anchor == 0 || anchor > top {
        return Err(refused("no snapshot height among its headers"));
    }
    headers.truncate(usize::try_from(anchor).unwrap_or(usize::MAX));
    let Some(at) = headers.last().copied() else {
        return Err(refused("no snapshot height among its headers"));
    };

    let Response::State(state) = ask(Request::GetState { block: at.hash() }).await? else {
        return Err(refused("no state for the snapshot block"));
    };

    let first = first_body_height(chain.genesis(), anchor);
    let want: Vec<_> = headers
        .iter()
        .filter(|h| h.height >= first)
        .map(SealedHeader::hash)
        .take(MAX_GET_BLOCKS)
        .collect();
    let mut bodies = Vec::with_capacity(want.len());
    while bodies.len() < want.len() {
        let rest = want.get(bodies.len()..).unwrap_or_default().to_vec();
        match ask(Request::GetBlocks { hashes: rest }).await? {
            Response::Blocks(bs) if !bs.is_empty() => bodies.extend(bs),
            _ => return Err(refused("not the bodies below the snapshot block")),
        }
    }
    bodies.truncate(want.len());
    chain
        .install_snapshot(Snapshot {
            headers,
            state,
            bodies,
        })
        .await
}

fn refused(reason: &str) -> NodeError {
    NodeError::Wire {
        what: "snapshot sync",
        reason: reason.to_owned(),
    }
}
