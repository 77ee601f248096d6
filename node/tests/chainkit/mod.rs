//! Test kit of the sync, RPC and wire tests: the chain crate's builders (a tiny genesis, a
//! miner of real blocks) plus an in-process chain service and mempool.

#![allow(dead_code, clippy::unwrap_used)]

pub(crate) use swarm_chain::testkit::*;
use swarm_chain::tree::Chain;

/// Grows `chain` by `n` blocks on its tip.
pub(crate) fn grow(chain: &mut Chain, n: u64, seed: u64) {
    for i in 0..n {
        let b = mine_on(chain, chain.tip().hash, seed + i);
        chain.accept_block(b, NOW).unwrap();
    }
}

/// A chain service and mempool over an opened chain.
pub(crate) struct Services {
    pub(crate) chain: swarm_node::chain_service::ChainHandle,
    pub(crate) mempool: swarm_node::mempool::MempoolHandle,
    pub(crate) service: swarm_node::chain_service::ChainService,
    pub(crate) supervisor: swarm_node::supervisor::Supervisor,
    pub(crate) _exits: tokio::sync::mpsc::UnboundedReceiver<swarm_node::supervisor::Exit>,
}

/// Starts the chain service and the mempool over `chain` (inside a runtime).
pub(crate) fn services(chain: Chain) -> Services {
    use std::sync::Arc;
    use swarm_node::{chain_service::ChainService, mempool, supervisor::Supervisor};
    let (supervisor, exits) = Supervisor::new();
    let genesis = Arc::new(chain.genesis().clone());
    let (service, events) = ChainService::spawn(chain, supervisor.guard("chain")).unwrap();
    let handle = service.handle();
    let pool = mempool::spawn(
        Arc::clone(&genesis),
        mempool::MempoolConfig::for_genesis(&genesis),
        handle.watch_tip(),
        events,
        supervisor.guard("mempool"),
    );
    Services {
        chain: handle,
        mempool: pool,
        service,
        supervisor,
        _exits: exits,
    }
}
