//! The `swarm-node` daemon. This step starts only the network (listen, bootstrap peers,
//! optional mDNS) and logs peers; the chain service, worker, miner and RPC are wired in
//! at the integration step (see the `TODO(integration)` notes).

use std::process::ExitCode;

use clap::Parser;
use sha2::{Digest, Sha256};
use swarm_node::{
    NodeError,
    cli::Cli,
    identity,
    network::{self, NetworkConfig, NetworkEvent, Validation},
};
use tracing::{info, warn};

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("swarm-node: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("swarm-node: {e}");
            ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> Result<(), NodeError> {
    if cli.solo {
        // TODO(integration): solo mode runs the worker with no network; it needs the rl
        // round API wired in.
        return Err(NodeError::Arg {
            flag: "--solo",
            got: "set".to_owned(),
            expected: "a build with the worker wired in (not yet)",
        });
    }
    let genesis = std::fs::read(&cli.genesis).map_err(|source| NodeError::Io {
        context: format!("reading genesis {}", cli.genesis.display()),
        source,
    })?;
    // TODO(integration): parse genesis with swarm-chain and use its block hash as the chain
    // id, its size limits for the gossip limits, and its bootstrap peers. Until then the
    // chain id is a provisional sha256 of the genesis file, so that nodes started from the
    // same file share topics.
    let chain_id = hex::encode(Sha256::digest(&genesis));
    warn!(%chain_id, "genesis is not parsed yet; using sha256(genesis file) as a provisional chain id");
    if cli.no_mine || cli.no_train || !cli.env.is_empty() || cli.seed.is_some() {
        // TODO(integration): these configure the miner, the worker and the local arm.
        info!(no_mine = cli.no_mine, no_train = cli.no_train, env = ?cli.env, seed = ?cli.seed,
            "worker and miner flags recorded; not wired yet");
    }
    // TODO(integration): check that the data dir belongs to this chain, and start the RPC
    // server on `cli.rpc`.
    let keypair = identity::load_or_create(&cli.data_dir)?;
    let mut config = NetworkConfig::new(keypair, chain_id);
    config.listen = vec![cli.listen.clone()];
    config.bootstrap.clone_from(&cli.peers);
    config.mdns = !cli.no_mdns;

    let (client, mut events, event_loop) = network::new(config)?;
    info!(peer_id = %client.local_peer_id(), "network started");
    let network = tokio::spawn(event_loop.run());
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            signal = &mut shutdown => {
                signal?;
                info!("shutting down");
                break;
            }
            event = events.recv() => match event {
                Some(event) => log_event(&client, event).await?,
                None => return Err(NodeError::NetworkStopped),
            },
        }
    }
    drop(client);
    drop(events);
    let _ = network.await;
    Ok(())
}

/// Logs what the network reports. Gossip is not validated yet, so it is ignored (never
/// forwarded) rather than accepted blindly.
async fn log_event(client: &network::NetworkClient, event: NetworkEvent) -> Result<(), NodeError> {
    match event {
        NetworkEvent::PeerConnected { peer, address, .. } => {
            let peers = client.peers().await?.len();
            info!(%peer, %address, peers, "peer up");
        }
        NetworkEvent::PeerDisconnected { peer } => {
            let peers = client.peers().await?.len();
            info!(%peer, peers, "peer down");
        }
        NetworkEvent::Gossip(message) => {
            // TODO(integration): hand to the mempool / chain service for validation.
            client
                .report_validation(message.id, message.source, Validation::Ignore)
                .await?;
        }
        NetworkEvent::InboundRequest { peer, .. } => {
            // TODO(integration): the sync service answers; dropping fails the request.
            info!(%peer, "sync request ignored (sync not wired yet)");
        }
        NetworkEvent::PeerBanned { peer, score } => warn!(%peer, score, "peer banned"),
        NetworkEvent::Listening { .. } => {}
    }
    Ok(())
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() -> Result<(), NodeError> {
    let io = |source| NodeError::Io {
        context: "installing signal handlers".to_owned(),
        source,
    };
    let mut term =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).map_err(io)?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.map_err(io),
        _ = term.recv() => Ok(()),
    }
}
