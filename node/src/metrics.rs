//! Node counters and gauges, and their exposition at `/metrics`.
//!
//! Where it sits: every task that does something worth counting (the chain submitters in
//! [`crate::compact`] and [`crate::sync`], the mempool's gossip path, the miner, the
//! worker) holds an `Arc<Metrics>` and bumps its counters: atomics shared with one
//! prometheus-client [`Registry`], so no locks and no allocation on the node's hot paths.
//! When the network starts it registers libp2p's bandwidth counters (bytes on the wire by
//! protocol and direction) in the same registry ([`Metrics::with_registry`]).
//!
//! A scrape is two jobs: [`Metrics::collect`] sets the gauges read live (height, peers,
//! mempool size) from what the RPC gathered, and [`Metrics::encode`] writes the registry in
//! the OpenMetrics text format ([`CONTENT_TYPE`]).

use std::sync::atomic::AtomicU64;
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

use prometheus_client::metrics::counter::Counter as PromCounter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge as PromGauge;
use prometheus_client::registry::{Registry, Unit};

use swarm_chain::{ChainError, Disposition};

/// The content type of [`Metrics::encode`]'s text.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The prefix of the node's own metric names.
const PREFIX: &str = "swarm";

/// One label of a metric family (`reason`, `phase`).
type Label = [(&'static str, &'static str); 1];

/// A monotonically increasing count.
#[derive(Debug, Clone, Default)]
pub struct Counter(PromCounter);

impl Counter {
    /// Adds one.
    pub fn inc(&self) {
        self.0.inc();
    }

    /// Adds `n`.
    pub fn add(&self, n: u64) {
        self.0.inc_by(n);
    }

    /// The current value.
    #[must_use]
    pub fn get(&self) -> u64 {
        self.0.get()
    }
}

/// A value that goes up and down (an f64).
#[derive(Debug, Clone, Default)]
pub struct Gauge(PromGauge<f64, AtomicU64>);

impl Gauge {
    /// Sets the value.
    pub fn set(&self, v: f64) {
        self.0.set(v);
    }

    /// The current value.
    #[must_use]
    pub fn get(&self) -> f64 {
        self.0.get()
    }
}

/// Accumulated seconds (a counter), so averages per round come from two scrapes instead
/// of racing a last-value gauge.
#[derive(Debug, Clone, Default)]
pub struct Seconds(PromCounter<f64, AtomicU64>);

impl Seconds {
    /// Adds a duration.
    pub fn add(&self, d: Duration) {
        self.0.inc_by(d.as_secs_f64());
    }

    /// The total so far.
    #[must_use]
    pub fn get(&self) -> f64 {
        self.0.get()
    }
}

/// Why blocks were rejected, by the chain's [`Disposition`] (a bounded label set): the
/// `reason` label of `swarm_blocks_rejected_total`.
#[derive(Debug)]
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
#[derive(Debug)]
pub struct Metrics {
    /// Blocks that extended or switched the best chain or were stored on a side chain.
    pub blocks_accepted: Counter,
    /// Blocks rejected, by reason.
    pub blocks_rejected: RejectReasons,
    /// Blocks held as orphans (parent unknown).
    pub blocks_orphaned: Counter,
    /// Blocks mined by this node.
    pub blocks_mined: Counter,
    /// Proof-of-work shares the hash thread found for this node's updates (genesis
    /// `limits.shares`): its work, as the chain weighs it.
    pub shares_found: Counter,
    /// Compact blocks whose body was rebuilt entirely from the mempool.
    pub compact_full_hits: Counter,
    /// Updates fetched by id to rebuild compact blocks.
    pub compact_fetched_updates: Counter,
    /// Compact blocks not fetched because their relayer had its fetches outstanding.
    pub compact_fetches_refused: Counter,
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
    /// Last round's seconds spent training (PPO): `round_seconds{phase="train"}`.
    pub round_train_seconds: Gauge,
    /// Last round's seconds spent waiting for a new tip.
    pub round_wait_seconds: Gauge,
    /// Last round's seconds spent signing, admitting and publishing its update,
    /// rebasing on a new tip and building the foreseen block (the chain's part of the
    /// worker's own time).
    pub round_publish_seconds: Gauge,
    /// Last round's seconds spent mining.
    pub round_mine_seconds: Gauge,
    /// Last round's seconds spent validating blocks.
    pub round_validate_seconds: Gauge,
    /// Rounds completed by the local worker.
    pub rounds: Counter,
    /// The local worker's updates found in best-chain blocks (its rounds the chain took).
    pub own_updates_included: Counter,
    /// Rounds the worker trained from the block its pool foresaw rather than from the tip
    /// plus its own update (`worker::foresee`).
    pub rounds_foreseen: Counter,
    /// Seconds the worker trained, over all rounds: `phase_seconds_total{phase="train"}`.
    pub train_seconds: Seconds,
    /// Seconds the worker waited for a new tip, over all rounds (only after training
    /// `MAX_ROUNDS_AHEAD` rounds past its last update, or after every update under
    /// `--unlinkable`: otherwise the worker does not wait for the block it fed).
    pub wait_seconds: Seconds,
    /// Seconds the worker spent signing, admitting and publishing updates, rebasing and
    /// building foreseen blocks, over all rounds.
    pub publish_seconds: Seconds,
    /// Seconds the hash thread searched, cancelled searches included.
    pub mine_seconds: Seconds,
    /// Seconds the chain service took to validate and store relayed or mined blocks.
    pub validate_seconds: Seconds,
    /// Mean episode return of the local worker's last round.
    pub mean_return: Gauge,
    /// Success rate of the local worker's last round.
    pub success_rate: Gauge,
    /// The local worker's last rounds (`/rounds`, the dashboard's own curve).
    pub recent_rounds: crate::round_log::RoundLog,
    /// Epsilon (at the node's `--dp-delta`) its published updates have spent; 0 without
    /// differential privacy.
    pub dp_epsilon: Gauge,
    /// Where the privacy budget stands (`None` without `--dp-clip`).
    privacy: Mutex<Option<swarm_api::view::PrivacyView>>,
    /// The gauges [`Self::collect`] sets at scrape time.
    live: Live,
    /// Every metric above under `swarm_`, and libp2p's once the network registers them.
    registry: Mutex<Registry>,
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

/// The registered gauges of [`LiveGauges`] (integers).
#[derive(Debug, Default)]
struct Live {
    height: PromGauge,
    peers: PromGauge,
    mempool_updates: PromGauge,
    mempool_bytes: PromGauge,
}

/// The labelled families, each value of which is also a field of [`Metrics`].
#[derive(Debug, Default)]
struct Families {
    rejected: Family<Label, PromCounter>,
    round: Family<Label, PromGauge<f64, AtomicU64>>,
    phase: Family<Label, PromCounter<f64, AtomicU64>>,
}

impl Families {
    fn reason(&self, reason: &'static str) -> Counter {
        Counter(self.rejected.get_or_create(&[("reason", reason)]).clone())
    }

    fn last_round(&self, phase: &'static str) -> Gauge {
        Gauge(self.round.get_or_create(&[("phase", phase)]).clone())
    }

    fn total(&self, phase: &'static str) -> Seconds {
        Seconds(self.phase.get_or_create(&[("phase", phase)]).clone())
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// Where the privacy budget stands, if the node runs with differential privacy.
    #[must_use]
    pub fn privacy(&self) -> Option<swarm_api::view::PrivacyView> {
        self.privacy
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// Records the privacy budget's state (the gauge and the view).
    pub fn set_privacy(&self, view: swarm_api::view::PrivacyView) {
        self.dp_epsilon.set(view.epsilon);
        *self.privacy.lock().unwrap_or_else(PoisonError::into_inner) = Some(view);
    }

    /// Every metric at zero, registered.
    #[must_use]
    pub fn new() -> Self {
        let f = Families::default();
        let m = Self {
            blocks_accepted: Counter::default(),
            blocks_rejected: RejectReasons {
                invalid: f.reason("invalid"),
                mutated: f.reason("mutated"),
                transient: f.reason("transient"),
                internal: f.reason("internal"),
            },
            blocks_orphaned: Counter::default(),
            blocks_mined: Counter::default(),
            shares_found: Counter::default(),
            compact_full_hits: Counter::default(),
            compact_fetched_updates: Counter::default(),
            compact_fetches_refused: Counter::default(),
            updates_accepted: Counter::default(),
            updates_rejected: Counter::default(),
            updates_ignored: Counter::default(),
            reorgs: Counter::default(),
            sync_headers: Counter::default(),
            sync_blocks: Counter::default(),
            sync_request_failures: Counter::default(),
            peers_wrong_genesis: Counter::default(),
            hash_rate: Gauge::default(),
            round_train_seconds: f.last_round("train"),
            round_wait_seconds: f.last_round("wait"),
            round_publish_seconds: f.last_round("publish"),
            round_mine_seconds: f.last_round("mine"),
            round_validate_seconds: f.last_round("validate"),
            rounds: Counter::default(),
            own_updates_included: Counter::default(),
            rounds_foreseen: Counter::default(),
            train_seconds: f.total("train"),
            wait_seconds: f.total("wait"),
            publish_seconds: f.total("publish"),
            mine_seconds: f.total("mine"),
            validate_seconds: f.total("validate"),
            mean_return: Gauge::default(),
            success_rate: Gauge::default(),
            recent_rounds: crate::round_log::RoundLog::default(),
            dp_epsilon: Gauge::default(),
            privacy: Mutex::new(None),
            live: Live::default(),
            registry: Mutex::default(),
        };
        m.with_registry(|root| m.register(root.sub_registry_with_prefix(PREFIX), f));
        m
    }

    /// Registers every metric under its name (prefixed by `r`) with its help text
    /// (prometheus-client ends each with a period).
    fn register(&self, r: &mut Registry, f: Families) {
        let l = &self.live;
        r.register("height", "Best tip height", l.height.clone());
        r.register("peers", "Connected peers", l.peers.clone());
        r.register(
            "mempool_updates",
            "Updates in the mempool",
            l.mempool_updates.clone(),
        );
        let bytes = l.mempool_bytes.clone();
        r.register_with_unit("mempool", "Bytes in the mempool", Unit::Bytes, bytes);
        for (name, help, c) in [
            (
                "blocks_accepted",
                "Blocks accepted (best or side chain)",
                &self.blocks_accepted,
            ),
            (
                "blocks_orphaned",
                "Blocks held as orphans",
                &self.blocks_orphaned,
            ),
            (
                "blocks_mined",
                "Blocks mined by this node",
                &self.blocks_mined,
            ),
            (
                "shares_found",
                "Proof-of-work shares found for this node's updates",
                &self.shares_found,
            ),
            (
                "compact_full_hits",
                "Compact blocks rebuilt from the mempool alone",
                &self.compact_full_hits,
            ),
            (
                "compact_fetched_updates",
                "Updates fetched to rebuild compact blocks",
                &self.compact_fetched_updates,
            ),
            (
                "compact_fetches_refused",
                "Compact blocks not fetched: their relayer had its fetches outstanding",
                &self.compact_fetches_refused,
            ),
            (
                "updates_accepted",
                "Updates admitted to the mempool",
                &self.updates_accepted,
            ),
            (
                "updates_rejected",
                "Updates rejected as invalid",
                &self.updates_rejected,
            ),
            (
                "updates_ignored",
                "Updates ignored (stale, duplicate, full)",
                &self.updates_ignored,
            ),
            ("reorgs", "Best-chain branch switches", &self.reorgs),
            (
                "sync_headers",
                "Headers received by sync",
                &self.sync_headers,
            ),
            ("sync_blocks", "Blocks received by sync", &self.sync_blocks),
            (
                "sync_request_failures",
                "Sync requests failed or timed out",
                &self.sync_request_failures,
            ),
            (
                "peers_wrong_genesis",
                "Peers disconnected for another genesis",
                &self.peers_wrong_genesis,
            ),
            ("rounds", "Training rounds completed", &self.rounds),
            (
                "own_updates_included",
                "The local worker's updates found in best-chain blocks",
                &self.own_updates_included,
            ),
            (
                "rounds_foreseen",
                "Training rounds started from the block the pool foresaw",
                &self.rounds_foreseen,
            ),
        ] {
            r.register(name, help, c.0.clone());
        }
        r.register("blocks_rejected", "Blocks rejected, by reason", f.rejected);
        for (name, help, g) in [
            (
                "hash_rate",
                "Nonce search hashes per second",
                &self.hash_rate,
            ),
            (
                "mean_return",
                "Mean episode return of the last round",
                &self.mean_return,
            ),
            (
                "success_rate",
                "Success rate of the last round",
                &self.success_rate,
            ),
            (
                "dp_epsilon",
                "Differential-privacy epsilon the published updates have spent",
                &self.dp_epsilon,
            ),
        ] {
            r.register(name, help, g.0.clone());
        }
        let (secs, round, phase) = (Unit::Seconds, f.round, f.phase);
        r.register_with_unit("round", "Last round's time by phase", secs.clone(), round);
        let help = "Seconds spent by phase, over all rounds";
        r.register_with_unit("phase", help, secs, phase);
    }

    /// Runs `f` on the registry's root, where a subsystem registers metrics of its own
    /// (the network: libp2p's `libp2p_bandwidth_bytes_total`). Not for hot paths: it locks.
    pub fn with_registry<R>(&self, f: impl FnOnce(&mut Registry) -> R) -> R {
        f(&mut self.registry.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// Sets the gauges read live at scrape time.
    pub fn collect(&self, live: &LiveGauges) {
        let int = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        let size = |n: usize| int(u64::try_from(n).unwrap_or(u64::MAX));
        self.live.height.set(int(live.height));
        self.live.peers.set(size(live.peers));
        self.live.mempool_updates.set(size(live.mempool_count));
        self.live.mempool_bytes.set(size(live.mempool_bytes));
    }

    /// The registry in the OpenMetrics text format ([`CONTENT_TYPE`]), ending `# EOF`.
    #[must_use]
    pub fn encode(&self) -> String {
        let mut out = String::with_capacity(8192);
        // Writing to a String cannot fail, and no metric here fails to encode.
        let _ = self.with_registry(|r| prometheus_client::encoding::text::encode(&mut out, r));
        out
    }

    /// One scrape: [`Self::collect`] `live`, then [`Self::encode`].
    #[must_use]
    pub fn render(&self, live: &LiveGauges) -> String {
        self.collect(live);
        self.encode()
    }

    /// Total bytes sent and received on all connections, from the bandwidth counters:
    /// `(outbound, inbound)`; zero without a network.
    #[must_use]
    pub fn wire_bytes(&self) -> (u64, u64) {
        let (mut out, mut inb) = (0u64, 0u64);
        let text = self.encode();
        for line in text
            .lines()
            .filter(|l| l.starts_with("libp2p_bandwidth_bytes_total{"))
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
    use std::collections::HashMap;

    use openmetrics_parser::{MetricsExposition, OpenMetricsType, OpenMetricsValue};

    use super::*;

    type Exposition = MetricsExposition<OpenMetricsType, OpenMetricsValue>;

    /// The value of `family`'s sample whose labels include `labels`.
    fn value(e: &Exposition, family: &str, labels: &[(&str, &str)]) -> Option<f64> {
        e.families.get(family)?.iter_samples().find_map(|s| {
            let set: HashMap<_, _> = s
                .get_labelset()
                .ok()?
                .iter()
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            labels
                .iter()
                .all(|(k, v)| set.get(*k).map(String::as_str) == Some(*v))
                .then(|| match &s.value {
                    OpenMetricsValue::Counter(c) => Some(c.value.as_f64()),
                    OpenMetricsValue::Gauge(g) | OpenMetricsValue::Unknown(g) => Some(g.as_f64()),
                    _ => None,
                })
                .flatten()
        })
    }

    #[test]
    fn exposition_parses_with_every_family_and_its_values() {
        let m = Metrics::default();
        m.blocks_accepted.add(3);
        m.blocks_rejected.mutated.inc();
        m.hash_rate.set(1.5e6);
        m.train_seconds.add(Duration::from_millis(1500));
        m.train_seconds.add(Duration::from_millis(250));
        m.round_publish_seconds.set(0.002);
        let text = m.render(&LiveGauges {
            height: 7,
            peers: 2,
            mempool_count: 1,
            mempool_bytes: 4096,
        });
        let e = openmetrics_parser::openmetrics::parse_openmetrics(&text)
            .unwrap_or_else(|err| panic!("{err:?}\n{text}"));
        let swarm = |name: &str| format!("swarm_{name}");
        for (name, kind) in [
            ("height", OpenMetricsType::Gauge),
            ("peers", OpenMetricsType::Gauge),
            ("mempool_updates", OpenMetricsType::Gauge),
            ("mempool_bytes", OpenMetricsType::Gauge),
            ("blocks_accepted", OpenMetricsType::Counter),
            ("blocks_rejected", OpenMetricsType::Counter),
            ("blocks_orphaned", OpenMetricsType::Counter),
            ("blocks_mined", OpenMetricsType::Counter),
            ("shares_found", OpenMetricsType::Counter),
            ("compact_full_hits", OpenMetricsType::Counter),
            ("compact_fetched_updates", OpenMetricsType::Counter),
            ("compact_fetches_refused", OpenMetricsType::Counter),
            ("updates_accepted", OpenMetricsType::Counter),
            ("updates_rejected", OpenMetricsType::Counter),
            ("updates_ignored", OpenMetricsType::Counter),
            ("reorgs", OpenMetricsType::Counter),
            ("sync_headers", OpenMetricsType::Counter),
            ("sync_blocks", OpenMetricsType::Counter),
            ("sync_request_failures", OpenMetricsType::Counter),
            ("peers_wrong_genesis", OpenMetricsType::Counter),
            ("rounds", OpenMetricsType::Counter),
            ("own_updates_included", OpenMetricsType::Counter),
            ("rounds_foreseen", OpenMetricsType::Counter),
            ("hash_rate", OpenMetricsType::Gauge),
            ("round_seconds", OpenMetricsType::Gauge),
            ("phase_seconds", OpenMetricsType::Counter),
            ("mean_return", OpenMetricsType::Gauge),
            ("success_rate", OpenMetricsType::Gauge),
            ("dp_epsilon", OpenMetricsType::Gauge),
        ] {
            let f = e
                .families
                .get(&swarm(name))
                .unwrap_or_else(|| panic!("{name}"));
            assert_eq!(f.family_type, kind, "{name}");
        }
        assert_eq!(e.families.len(), 29, "no family besides these (no network)");
        assert_eq!(e.families[&swarm("phase_seconds")].unit, "seconds");
        assert_eq!(e.families[&swarm("mempool_bytes")].unit, "bytes");
        assert_eq!(value(&e, "swarm_height", &[]), Some(7.0));
        assert_eq!(value(&e, "swarm_peers", &[]), Some(2.0));
        assert_eq!(value(&e, "swarm_mempool_bytes", &[]), Some(4096.0));
        assert_eq!(value(&e, "swarm_blocks_accepted", &[]), Some(3.0));
        let rejected = |r| value(&e, "swarm_blocks_rejected", &[("reason", r)]);
        assert_eq!(rejected("mutated"), Some(1.0));
        for r in ["invalid", "transient", "internal"] {
            assert_eq!(rejected(r), Some(0.0), "{r} is exported before it happens");
        }
        assert_eq!(value(&e, "swarm_hash_rate", &[]), Some(1.5e6));
        let phase = |p| value(&e, "swarm_phase_seconds", &[("phase", p)]);
        assert_eq!(phase("train"), Some(1.75));
        for p in ["wait", "publish", "mine", "validate"] {
            assert_eq!(phase(p), Some(0.0), "{p}");
        }
        let round = |p| value(&e, "swarm_round_seconds", &[("phase", p)]);
        assert_eq!(round("publish"), Some(0.002));
        assert_eq!(m.wire_bytes(), (0, 0), "no network, no bandwidth counters");
        // The names the consumers read stay the same (tests/support/procs.rs, README).
        assert!(text.contains("\nswarm_blocks_mined_total 0\n"), "{text}");
        assert!(text.ends_with("# EOF\n"));
    }

    #[test]
    fn wire_bytes_sums_the_bandwidth_counters_registered_at_the_root() {
        type Labels = Vec<(String, String)>;
        let m = Metrics::default();
        let bandwidth = Family::<Labels, PromCounter>::default();
        m.with_registry(|r| {
            // As libp2p's bandwidth transport registers them.
            r.sub_registry_with_prefix("libp2p").register_with_unit(
                "bandwidth",
                "Bandwidth usage by direction and transport protocols",
                Unit::Bytes,
                bandwidth.clone(),
            );
        });
        for (protocols, direction, n) in [
            ("/ip4/tcp", "Outbound", 100),
            ("/ip6/tcp", "Outbound", 20),
            ("/ip4/tcp", "Inbound", 7),
        ] {
            let labels = vec![
                ("protocols".to_owned(), protocols.to_owned()),
                ("direction".to_owned(), direction.to_owned()),
            ];
            bandwidth.get_or_create(&labels).inc_by(n);
        }
        assert_eq!(m.wire_bytes(), (120, 7));
        let text = m.encode();
        let e = openmetrics_parser::openmetrics::parse_openmetrics(&text).unwrap();
        assert_eq!(
            e.families["libp2p_bandwidth_bytes"].family_type,
            OpenMetricsType::Counter
        );
    }
}
