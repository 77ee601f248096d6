//! Node counters and gauges, and their Prometheus text exposition (`/metrics`).
//!
//! Where it sits: every task that does something worth counting (the chain submitters in
//! [`crate::compact`] and [`crate::sync`], the mempool's gossip path, the miner, the
//! worker) holds an `Arc<Metrics>` and bumps plain atomics; the RPC server renders them
//! on scrape, together with gauges it reads live (height, peers, mempool size), and
//! appends libp2p's bandwidth registry (bytes on the wire by protocol and direction). No
//! locks and no allocation on the node's hot paths.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use libp2p::metrics::Registry;

use swarm_chain::{ChainError, Disposition};

/// A monotonically increasing count.
#[derive(Debug, Default)]
pub struct Counter(AtomicU64);

impl Counter {
    /// Adds one.
    pub fn inc(&self) {
        self.add(1);
    }

    /// Adds `n`.
    pub fn add(&self, n: u64) {
        self.0.fetch_add(n, Ordering::Relaxed);
    }

    /// The current value.
    #[must_use]
    pub fn get(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// A value that goes up and down (an f64 stored as its bit pattern).
#[derive(Debug, Default)]
pub struct Gauge(AtomicU64);

impl Gauge {
    /// Sets the value.
    pub fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }

    /// The current value.
    #[must_use]
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// Accumulated seconds (an f64 bit pattern updated by compare-and-swap), so averages
/// per round come from two scrapes instead of racing a last-value gauge.
#[derive(Debug, Default)]
pub struct Seconds(AtomicU64);

impl Seconds {
    /// Adds a duration.
    pub fn add(&self, d: Duration) {
        let add = d.as_secs_f64();
        let _ = self
            .0
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |bits| {
                Some((f64::from_bits(bits) + add).to_bits())
            });
    }

    /// The total so far.
    #[must_use]
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// Why blocks were rejected, by the chain's [`Disposition`] (a bounded label set).
#[derive(Debug, Default)]
pub struct RejectReasons {
    /// Broke a consensus rule (hash marked invalid).
    pub invalid: Counter,
    /// This copy did not match its header (undecodable, wrong body).
    pub mutated: Counter,
    /// Not checkable yet (future timestamp).
    pub transient: Counter,
    /// Local failure (store).
    pub internal: Counter,
}

impl RejectReasons {
    /// Counts one rejection.
    pub fn count(&self, e: &ChainError) {
        match e.disposition() {
            Disposition::Invalid => self.invalid.inc(),
            Disposition::Mutated => self.mutated.inc(),
            Disposition::Transient => self.transient.inc(),
            Disposition::Internal => self.internal.inc(),
        }
    }
}

/// Every counter and gauge the node exports. Fields are public so any task can bump what
/// it owns; the names below are the Prometheus names without the `swarm_` prefix.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Blocks that extended or switched the best chain or were stored on a side chain.
    pub blocks_accepted: Counter,
    /// Blocks rejected, by reason.
    pub blocks_rejected: RejectReasons,
    /// Blocks held as orphans (parent unknown).
    pub blocks_orphaned: Counter,
    /// Blocks mined by this node.
    pub blocks_mined: Counter,
    /// Compact blocks whose body was rebuilt entirely from the mempool.
    pub compact_full_hits: Counter,
    /// Updates fetched by id to rebuild compact blocks.
    pub compact_fetched_updates: Counter,
    /// Updates admitted to the mempool.
    pub updates_accepted: Counter,
    /// Updates rejected as invalid.
    pub updates_rejected: Counter,
    /// Updates ignored (stale, duplicate, pool full).
    pub updates_ignored: Counter,
    /// Reorgs (best chain switched branch).
    pub reorgs: Counter,
    /// Headers received by sync.
    pub sync_headers: Counter,
    /// Blocks received by sync.
    pub sync_blocks: Counter,
    /// Sync requests that failed or timed out.
    pub sync_request_failures: Counter,
    /// Peers disconnected for another genesis.
    pub peers_wrong_genesis: Counter,
    /// Nonce search speed of the last mining attempt (hashes per second).
    pub hash_rate: Gauge,
    /// Last round's seconds spent training (PPO).
    pub round_train_seconds: Gauge,
    /// Last round's seconds spent waiting for a new tip.
    pub round_wait_seconds: Gauge,
    /// Last round's seconds spent signing, admitting and publishing its update and
    /// rebasing on a new tip (the chain's part of the worker's own time).
    pub round_publish_seconds: Gauge,
    /// Last round's seconds spent mining.
    pub round_mine_seconds: Gauge,
    /// Last round's seconds spent validating blocks.
    pub round_validate_seconds: Gauge,
    /// Rounds completed by the local worker.
    pub rounds: Counter,
    /// The local worker's updates found in best-chain blocks (its rounds the chain took).
    pub own_updates_included: Counter,
    /// Seconds the worker trained, over all rounds.
    pub train_seconds: Seconds,
    /// Seconds the worker waited for a new tip, over all rounds (only after training
    /// `MAX_ROUNDS_AHEAD` rounds past its last update: the worker does not wait for the
    /// block it fed).
    pub wait_seconds: Seconds,
    /// Seconds the worker spent signing, admitting and publishing updates and rebasing,
    /// over all rounds.
    pub publish_seconds: Seconds,
    /// Seconds the hash thread searched, cancelled searches included.
    pub mine_seconds: Seconds,
    /// Seconds the chain service took to validate and store relayed or mined blocks.
    pub validate_seconds: Seconds,
    /// Bytes on the wire by protocol and direction (libp2p's bandwidth transport), set
    /// once the network starts; absent in `--solo`.
    pub wire: OnceLock<Arc<Registry>>,
    /// Mean episode return of the local worker's last round.
    pub mean_return: Gauge,
    /// Success rate of the local worker's last round.
    pub success_rate: Gauge,
}

/// Values read live at scrape time (not kept as atomics).
#[derive(Debug, Clone, Copy, Default)]
pub struct LiveGauges {
    /// Best tip height.
    pub height: u64,
    /// Connected peers.
    pub peers: usize,
    /// Updates held by the mempool.
    pub mempool_count: usize,
    /// Bytes held by the mempool.
    pub mempool_bytes: usize,
}

impl Metrics {
    /// Renders the Prometheus text exposition format (version 0.0.4).
    #[must_use]
    pub fn render(&self, live: &LiveGauges) -> String {
        let mut out = String::with_capacity(4096);
        let g = |out: &mut String, name: &str, help: &str, v: f64| {
            let _ = writeln!(
                out,
                "# HELP swarm_{name} {help}\n# TYPE swarm_{name} gauge\nswarm_{name} {v}"
            );
        };
        let c = |out: &mut String, name: &str, help: &str, v: u64| {
            let _ = writeln!(
                out,
                "# HELP swarm_{name}_total {help}\n# TYPE swarm_{name}_total counter\nswarm_{name}_total {v}"
            );
        };
        #[allow(clippy::cast_precision_loss)]
        let f = |n: usize| n as f64;
        #[allow(clippy::cast_precision_loss)]
        let height = live.height as f64;
        g(&mut out, "height", "Best tip height.", height);
        g(&mut out, "peers", "Connected peers.", f(live.peers));
        g(
            &mut out,
            "mempool_updates",
            "Updates in the mempool.",
            f(live.mempool_count),
        );
        g(
            &mut out,
            "mempool_bytes",
            "Bytes in the mempool.",
            f(live.mempool_bytes),
        );
        c(
            &mut out,
            "blocks_accepted",
            "Blocks accepted (best or side chain).",
            self.blocks_accepted.get(),
        );
        let r = &self.blocks_rejected;
        let _ = writeln!(
            out,
            "# HELP swarm_blocks_rejected_total Blocks rejected, by reason.\n# TYPE swarm_blocks_rejected_total counter"
        );
        for (reason, n) in [
            ("invalid", r.invalid.get()),
            ("mutated", r.mutated.get()),
            ("transient", r.transient.get()),
            ("internal", r.internal.get()),
        ] {
            let _ = writeln!(
                out,
                "swarm_blocks_rejected_total{{reason=\"{reason}\"}} {n}"
            );
        }
        c(
            &mut out,
            "blocks_orphaned",
            "Blocks held as orphans.",
            self.blocks_orphaned.get(),
        );
        c(
            &mut out,
            "blocks_mined",
            "Blocks mined by this node.",
            self.blocks_mined.get(),
        );
        c(
            &mut out,
            "compact_full_hits",
            "Compact blocks rebuilt from the mempool alone.",
            self.compact_full_hits.get(),
        );
        c(
            &mut out,
            "compact_fetched_updates",
            "Updates fetched to rebuild compact blocks.",
            self.compact_fetched_updates.get(),
        );
        c(
            &mut out,
            "updates_accepted",
            "Updates admitted to the mempool.",
            self.updates_accepted.get(),
        );
        c(
            &mut out,
            "updates_rejected",
            "Updates rejected as invalid.",
            self.updates_rejected.get(),
        );
        c(
            &mut out,
            "updates_ignored",
            "Updates ignored (stale, duplicate, full).",
            self.updates_ignored.get(),
        );
        c(
            &mut out,
            "reorgs",
            "Best-chain branch switches.",
            self.reorgs.get(),
        );
        c(
            &mut out,
            "sync_headers",
            "Headers received by sync.",
            self.sync_headers.get(),
        );
        c(
            &mut out,
            "sync_blocks",
            "Blocks received by sync.",
            self.sync_blocks.get(),
        );
        c(
            &mut out,
            "sync_request_failures",
            "Sync requests failed or timed out.",
            self.sync_request_failures.get(),
        );
        c(
            &mut out,
            "peers_wrong_genesis",
            "Peers disconnected for another genesis.",
            self.peers_wrong_genesis.get(),
        );
        c(
            &mut out,
            "rounds",
            "Training rounds completed.",
            self.rounds.get(),
        );
        c(
            &mut out,
            "own_updates_included",
            "The local worker's updates found in best-chain blocks.",
            self.own_updates_included.get(),
        );
        g(
            &mut out,
            "hash_rate",
            "Nonce search hashes per second.",
            self.hash_rate.get(),
        );
        let _ = writeln!(
            out,
            "# HELP swarm_round_seconds Last round's time by phase.\n# TYPE swarm_round_seconds gauge"
        );
        for (phase, v) in [
            ("train", self.round_train_seconds.get()),
            ("wait", self.round_wait_seconds.get()),
            ("publish", self.round_publish_seconds.get()),
            ("mine", self.round_mine_seconds.get()),
            ("validate", self.round_validate_seconds.get()),
        ] {
            let _ = writeln!(out, "swarm_round_seconds{{phase=\"{phase}\"}} {v}");
        }
        let _ = writeln!(
            out,
            "# HELP swarm_phase_seconds_total Seconds spent by phase, over all rounds.\n# TYPE swarm_phase_seconds_total counter"
        );
        for (phase, v) in [
            ("train", self.train_seconds.get()),
            ("wait", self.wait_seconds.get()),
            ("publish", self.publish_seconds.get()),
            ("mine", self.mine_seconds.get()),
            ("validate", self.validate_seconds.get()),
        ] {
            let _ = writeln!(out, "swarm_phase_seconds_total{{phase=\"{phase}\"}} {v}");
        }
        g(
            &mut out,
            "mean_return",
            "Mean episode return of the last round.",
            self.mean_return.get(),
        );
        g(
            &mut out,
            "success_rate",
            "Success rate of the last round.",
            self.success_rate.get(),
        );
        if let Some(wire) = self.wire.get() {
            let _ = prometheus_client::encoding::text::encode_registry(&mut out, wire);
        }
        out
    }

    /// Total bytes sent and received on all connections, from the bandwidth registry:
    /// `(outbound, inbound)`; zero without a network.
    #[must_use]
    pub fn wire_bytes(&self) -> (u64, u64) {
        let Some(wire) = self.wire.get() else {
            return (0, 0);
        };
        let mut text = String::new();
        if prometheus_client::encoding::text::encode_registry(&mut text, wire).is_err() {
            return (0, 0);
        }
        let (mut out, mut inb) = (0u64, 0u64);
        for line in text
            .lines()
            .filter(|l| l.starts_with("libp2p_bandwidth_bytes_total"))
        {
            let Some((labels, value)) = line.rsplit_once(' ') else {
                continue;
            };
            let Ok(v) = value.parse::<u64>() else {
                continue;
            };
            if labels.contains("direction=\"Outbound\"") {
                out = out.saturating_add(v);
            } else if labels.contains("direction=\"Inbound\"") {
                inb = inb.saturating_add(v);
            }
        }
        (out, inb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exposition_carries_counters_and_labels() {
        let m = Metrics::default();
        m.blocks_accepted.add(3);
        m.blocks_rejected.mutated.inc();
        m.hash_rate.set(1.5e6);
        m.train_seconds.add(Duration::from_millis(1500));
        m.train_seconds.add(Duration::from_millis(250));
        let text = m.render(&LiveGauges {
            height: 7,
            peers: 2,
            ..LiveGauges::default()
        });
        assert!(text.contains("swarm_height 7\n"));
        assert!(text.contains("swarm_peers 2\n"));
        assert!(text.contains("swarm_blocks_accepted_total 3\n"));
        assert!(text.contains("swarm_blocks_rejected_total{reason=\"mutated\"} 1\n"));
        assert!(text.contains("swarm_blocks_rejected_total{reason=\"invalid\"} 0\n"));
        assert!(text.contains("swarm_hash_rate 1500000\n"));
        assert!(text.contains("swarm_phase_seconds_total{phase=\"train\"} 1.75\n"));
        assert_eq!(m.wire_bytes(), (0, 0), "no network, no wire registry");
        // Every sample line is `name[{labels}] value`.
        for line in text.lines().filter(|l| !l.starts_with('#')) {
            let (name, value) = line.rsplit_once(' ').unwrap();
            assert!(name.starts_with("swarm_"), "{line}");
            value.parse::<f64>().unwrap();
        }
    }
}
