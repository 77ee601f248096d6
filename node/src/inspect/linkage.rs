//! `linkage`: the honest-but-curious attacker on pseudonyms, scored against the truth.
//!
//! Input: every node's observation log (`swarm-node --observe-log`, see `observe`) and
//! the chain (the updates' vectors and stats, from any node's store). The attacker is a
//! coalition of nodes pooling their logs; it knows its own updates and tries, for every
//! other update on the chain,
//! - **origin**: which node signed it. Two estimators on the coalition's earliest sighting
//!   (relays between members skipped), the better one counting: *first spy* guesses the
//!   peer it came from; *stem-aware* (the attacker who knows the stem) guesses that peer
//!   for a stem sighting, and for a gossip sighting any honest node but that peer (the
//!   first gossiper of a stemmed update is a relay, not its signer). Without a sighting
//!   both guess uniformly among the honest nodes. Chance is 1 / honest nodes.
//! - **linkage**: given an update `u` of an honest node, which update of the block that
//!   carries that node's next update is also that node's. Each feature scores every
//!   candidate; the best-scored one is the guess (ties share the credit). Features: the
//!   cosine of the update vectors (highest, and lowest: the coalition can learn the sign
//!   from its own consecutive updates), the closeness of their norms, of their self-reported
//!   stats (samples, episodes, mean return, success rate, each over its spread on the
//!   chain), the same guessed origin, and all of them by summed ranks. Chance is
//!   1 / candidates.
//!
//! A coalition of size k is every k-subset of the nodes (each node alone for k = 1), and
//! the figures are means over the subsets.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use serde::{Deserialize, Serialize};
use swarm_chain::{Block, Decode, Encode, MsgId, Unchecked};
use swarm_worker::linkage::{cosine, credit};

use super::source::Source;
use crate::NodeError;
use crate::observe::Observation;

/// One node's log, parsed.
#[derive(Debug, Clone, Default)]
struct NodeLog {
    peer: String,
    own: HashSet<MsgId>,
    /// Each update's first relay to this node, (time, relaying peer), by message id (stem
    /// sightings) or gossip id (gossip sightings).
    first: HashMap<[u8; 32], Sighting>,
}

/// When and from whom a node first had an update, and whether on a stem.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Sighting {
    t: u64,
    from: String,
    stem: bool,
}

/// An update on the chain whose signer is known.
#[derive(Debug, Clone)]
struct Carried {
    id: MsgId,
    /// sha256 of its encoding: the id gossip knows it by.
    gossip: [u8; 32],
    origin: usize,
    height: u64,
    update: Vec<f32>,
    norm: f64,
    stats: [f64; 4],
}

/// The feature names, in report order.
pub const FEATURES: [&str; 7] = [
    "cosine",
    "anti-cosine",
    "norm",
    "stats",
    "origin",
    "ranks",
    "chance",
];

/// What the attacker achieved with coalitions of one size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoalitionScore {
    /// Nodes in the coalition.
    pub size: usize,
    /// Coalitions evaluated (every subset of this size).
    pub coalitions: usize,
    /// Honest updates whose origin was guessed, summed over coalitions.
    pub origin_trials: usize,
    /// Mean origin accuracy of the better estimator.
    pub origin_accuracy: f64,
    /// Of the first-spy estimator.
    pub origin_first_spy: f64,
    /// Of the stem-aware estimator.
    pub origin_stem_aware: f64,
    /// Share of the guesses whose earliest sighting came on a stem (the rest on gossip).
    pub origin_stem_share: f64,
    /// First-spy accuracy on those (where the leak is: the first relay naming its
    /// predecessor) ...
    pub origin_stem_hit: f64,
    /// ... and on the gossip sightings (a signer publishing itself).
    pub origin_gossip_hit: f64,
    /// 1 / honest nodes.
    pub origin_chance: f64,
    /// Linkage trials (consecutive update pairs of honest nodes), summed over coalitions.
    pub link_trials: usize,
    /// Linkage accuracy per feature of [`FEATURES`] (the last is chance).
    pub link_accuracy: Vec<f64>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkageReport {
    /// Nodes (observation logs).
    pub nodes: usize,
    /// Updates on the chain with a known signer.
    pub updates: usize,
    /// Scores per coalition size.
    pub coalitions: Vec<CoalitionScore>,
}

enum Kind {
    Stem,
    Other,
}

fn parse_log(path: &Path) -> Result<NodeLog, NodeError> {
    let text = std::fs::read_to_string(path).map_err(|source| NodeError::Io {
        context: format!("reading observation log {}", path.display()),
        source,
    })?;
    let mut log = NodeLog::default();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let o: Observation = serde_json::from_str(line).map_err(|e| NodeError::Arg {
            flag: "--observations",
            got: format!("{} line {}: {e}", path.display(), i + 1),
            expected: "observation lines as swarm-node --observe-log writes them",
        })?;
        let o_kind = if matches!(o, Observation::Stem { .. }) {
            Kind::Stem
        } else {
            Kind::Other
        };
        let id = |hex: &str| -> Result<MsgId, NodeError> {
            let bytes: [u8; 32] = hex::decode(hex)
                .ok()
                .and_then(|b| b.try_into().ok())
                .ok_or_else(|| NodeError::Arg {
                    flag: "--observations",
                    got: format!("{} line {}: id {hex:?}", path.display(), i + 1),
                    expected: "64 hex characters",
                })?;
            Ok(MsgId::from_bytes(bytes))
        };
        match o {
            Observation::Node { peer, .. } => log.peer = peer,
            Observation::Own { id: h, .. } => {
                log.own.insert(id(&h)?);
            }
            Observation::Gossip { id: h, from, t } | Observation::Stem { id: h, from, t } => {
                let seen = Sighting {
                    t,
                    from,
                    stem: matches!(o_kind, Kind::Stem),
                };
                let entry = log.first.entry(id(&h)?.to_bytes()).or_insert(seen.clone());
                if seen.t < entry.t {
                    *entry = seen;
                }
            }
        }
    }
    if log.peer.is_empty() {
        return Err(NodeError::Arg {
            flag: "--observations",
            got: path.display().to_string(),
            expected: "a log that starts with its node line",
        });
    }
    Ok(log)
}

fn carried(src: &dyn Source, logs: &[NodeLog]) -> Result<Vec<Carried>, NodeError> {
    let status = src.status()?.chain;
    let limits = src.genesis().genesis.decode_limits();
    let hashes = src.best_hashes(status.anchor, status.height)?;
    let mut out = Vec::new();
    for (height, hash) in (status.anchor..).zip(hashes) {
        let Ok(bytes) = src.raw_block(hash) else {
            continue; // pruned body
        };
        let block = Block::<Unchecked>::decode(&bytes, &limits).map_err(|e| {
            NodeError::Internal(format!("stored block {hash} does not decode: {e}"))
        })?;
        for m in block.msgs() {
            let id = m.id();
            let Some(origin) = logs.iter().position(|l| l.own.contains(&id)) else {
                continue;
            };
            let update = m.update().to_vec();
            let norm = update
                .iter()
                .map(|x| f64::from(*x) * f64::from(*x))
                .sum::<f64>()
                .sqrt();
            let s = m.stats();
            #[allow(clippy::cast_precision_loss)] // counts far below 2^52
            let stats = [
                m.samples() as f64,
                f64::from(s.episodes),
                f64::from(s.mean_return),
                f64::from(s.success_rate),
            ];
            out.push(Carried {
                id,
                gossip: crate::network::message_id(&m.encode()),
                origin,
                height,
                update,
                norm,
                stats,
            });
        }
    }
    Ok(out)
}

/// Ranks (0 = best) of `scores`, ties sharing the mean rank.
#[allow(clippy::cast_precision_loss)]
fn ranks(scores: &[f64]) -> Vec<f64> {
    scores
        .iter()
        .map(|s| {
            let better = scores.iter().filter(|o| *o > s).count() as f64;
            let equal = scores.iter().filter(|o| *o == s).count() as f64;
            better + (equal - 1.0) / 2.0
        })
        .collect()
}

/// Every `k`-subset of `0..n`, in lexicographic order.
fn subsets(n: usize, k: usize) -> Vec<Vec<usize>> {
    fn rec(start: usize, n: usize, k: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == k {
            out.push(cur.clone());
            return;
        }
        for i in start..n {
            cur.push(i);
            rec(i + 1, n, k, cur, out);
            cur.pop();
        }
    }
    let mut out = Vec::new();
    rec(0, n, k, &mut Vec::new(), &mut out);
    out
}

/// The coalition's earliest sighting of `u` (by message and gossip id) from a peer
/// outside it: that peer's node index, and whether it came on a stem.
fn guess_origin(
    u: (&MsgId, &[u8; 32]),
    coalition: &[usize],
    logs: &[NodeLog],
    index: &HashMap<&str, usize>,
) -> Option<(usize, bool)> {
    coalition
        .iter()
        .filter_map(|m| logs.get(*m))
        .flat_map(|l| [l.first.get(u.0.as_bytes()), l.first.get(u.1)])
        .flatten()
        .filter_map(|s| {
            let i = *index.get(s.from.as_str())?;
            (!coalition.contains(&i)).then_some((s.t, i, s.stem))
        })
        .min()
        .map(|(_, i, stem)| (i, stem))
}

#[allow(clippy::cast_precision_loss)]
fn score_coalition(
    coalition: &[usize],
    logs: &[NodeLog],
    updates: &[Carried],
    spreads: &[f64; 4],
    index: &HashMap<&str, usize>,
) -> (usize, [f64; 4], usize, Vec<f64>) {
    let honest = logs.len() - coalition.len();
    let visible: Vec<&Carried> = updates
        .iter()
        .filter(|u| !coalition.contains(&u.origin))
        .collect();
    let sightings: HashMap<MsgId, Option<(usize, bool)>> = visible
        .iter()
        .map(|u| {
            (
                u.id,
                guess_origin((&u.id, &u.gossip), coalition, logs, index),
            )
        })
        .collect();
    let guesses: HashMap<MsgId, Option<usize>> = sightings
        .iter()
        .map(|(id, s)| (*id, s.map(|(g, _)| g)))
        .collect();
    let (mut first_spy, mut stem_aware) = (0.0, 0.0);
    let (mut stem_seen, mut stem_hit) = (0.0, 0.0);
    for u in &visible {
        let (a, b) = match sightings.get(&u.id).copied().flatten() {
            Some((g, stem)) => {
                let hit = f64::from(u8::from(g == u.origin));
                if stem {
                    stem_seen += 1.0;
                    stem_hit += hit;
                }
                let others = if g == u.origin || honest < 2 {
                    0.0
                } else {
                    1.0 / (honest - 1) as f64
                };
                (hit, if stem { hit } else { others })
            }
            None => (1.0 / honest as f64, 1.0 / honest as f64),
        };
        first_spy += a;
        stem_aware += b;
    }
    let mut by_height: HashMap<u64, Vec<&Carried>> = HashMap::new();
    for u in &visible {
        by_height.entry(u.height).or_default().push(u);
    }
    let mut link = vec![0.0; FEATURES.len()];
    let mut trials = 0usize;
    for node in (0..logs.len()).filter(|n| !coalition.contains(n)) {
        let mine: Vec<&&Carried> = visible.iter().filter(|u| u.origin == node).collect();
        for pair in mine.windows(2) {
            let [u, v] = pair else { continue };
            if v.height == u.height {
                continue;
            }
            let Some(cands) = by_height.get(&v.height) else {
                continue;
            };
            if cands.len() < 2 {
                continue;
            }
            let Some(truth) = cands.iter().position(|c| c.id == v.id) else {
                continue;
            };
            let cos: Vec<f64> = cands.iter().map(|c| cosine(&u.update, &c.update)).collect();
            let norm: Vec<f64> = cands.iter().map(|c| -(c.norm - u.norm).abs()).collect();
            let stats: Vec<f64> = cands
                .iter()
                .map(|c| {
                    -c.stats
                        .iter()
                        .zip(&u.stats)
                        .zip(spreads)
                        .map(|((a, b), s)| if *s > 0.0 { ((a - b) / s).powi(2) } else { 0.0 })
                        .sum::<f64>()
                })
                .collect();
            let gu = guesses.get(&u.id).copied().flatten();
            let origin: Vec<f64> = cands
                .iter()
                .map(|c| {
                    let gc = guesses.get(&c.id).copied().flatten();
                    f64::from(u8::from(gu.is_some() && gc == gu))
                })
                .collect();
            let (rc, rn, rs, ro) = (ranks(&cos), ranks(&norm), ranks(&stats), ranks(&origin));
            let summed: Vec<f64> = (0..cands.len())
                .map(|i| {
                    -[&rc, &rn, &rs, &ro]
                        .iter()
                        .map(|r| r.get(i).copied().unwrap_or(0.0))
                        .sum::<f64>()
                })
                .collect();
            let anti: Vec<f64> = cos.iter().map(|c| -c).collect();
            let all = [&cos, &anti, &norm, &stats, &origin, &summed];
            for (acc, s) in link.iter_mut().zip(all) {
                *acc += credit(s, truth);
            }
            if let Some(c) = link.last_mut() {
                *c += 1.0 / cands.len() as f64;
            }
            trials += 1;
        }
    }
    (
        visible.len(),
        [first_spy, stem_aware, stem_seen, stem_hit],
        trials,
        link,
    )
}

/// Runs the attack for coalitions of each size in `sizes` (module docs).
///
/// # Errors
/// A log cannot be read or parsed, or the source fails.
#[allow(clippy::cast_precision_loss)]
pub fn linkage(
    src: &dyn Source,
    observations: &[std::path::PathBuf],
    sizes: &[usize],
) -> Result<LinkageReport, NodeError> {
    let logs = observations
        .iter()
        .map(|p| parse_log(p))
        .collect::<Result<Vec<_>, _>>()?;
    let index: HashMap<&str, usize> = logs
        .iter()
        .enumerate()
        .map(|(i, l)| (l.peer.as_str(), i))
        .collect();
    let updates = carried(src, &logs)?;
    let mut spreads = [0.0f64; 4];
    for (k, spread) in spreads.iter_mut().enumerate() {
        let xs: Vec<f64> = updates
            .iter()
            .filter_map(|u| u.stats.get(k).copied())
            .collect();
        let n = xs.len().max(1) as f64;
        let mean = xs.iter().sum::<f64>() / n;
        *spread = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    }
    let mut coalitions = Vec::new();
    for &k in sizes {
        if k == 0 || k >= logs.len() {
            return Err(NodeError::Arg {
                flag: "--coalition",
                got: k.to_string(),
                expected: "a size from 1 to one less than the number of logs",
            });
        }
        let sets = subsets(logs.len(), k);
        let (mut trials, mut hits, mut link_trials) = (0usize, [0.0f64; 4], 0usize);
        let mut link = vec![0.0; FEATURES.len()];
        for c in &sets {
            let (t, h, lt, l) = score_coalition(c, &logs, &updates, &spreads, &index);
            trials += t;
            for (a, b) in hits.iter_mut().zip(h) {
                *a += b;
            }
            link_trials += lt;
            for (a, b) in link.iter_mut().zip(l) {
                *a += b;
            }
        }
        coalitions.push(CoalitionScore {
            size: k,
            coalitions: sets.len(),
            origin_trials: trials,
            origin_accuracy: hits[0].max(hits[1]) / trials.max(1) as f64,
            origin_first_spy: hits[0] / trials.max(1) as f64,
            origin_stem_aware: hits[1] / trials.max(1) as f64,
            origin_stem_share: hits[2] / trials.max(1) as f64,
            origin_stem_hit: hits[3] / hits[2].max(1.0),
            // Guesses without any sighting scored chance in `first_spy`; close enough
            // for a breakdown (the logs see every on-chain update).
            origin_gossip_hit: (hits[0] - hits[3]) / (trials as f64 - hits[2]).max(1.0),
            origin_chance: 1.0 / (logs.len() - k) as f64,
            link_trials,
            link_accuracy: link
                .into_iter()
                .map(|a| a / link_trials.max(1) as f64)
                .collect(),
        });
    }
    Ok(LinkageReport {
        nodes: logs.len(),
        updates: updates.len(),
        coalitions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credit_shares_ties_and_ranks_share_places() {
        assert_eq!(credit(&[0.1, 0.9, 0.3], 1), 1.0);
        assert_eq!(credit(&[0.1, 0.9, 0.3], 0), 0.0);
        assert_eq!(credit(&[1.0, 1.0, 0.0, 1.0], 3), 1.0 / 3.0);
        assert_eq!(ranks(&[3.0, 1.0, 3.0]), vec![0.5, 2.0, 0.5]);
        assert_eq!(subsets(4, 2).len(), 6);
        assert_eq!(subsets(8, 3).len(), 56);
        assert!((cosine(&[1.0, 0.0], &[1.0, 1.0]) - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn first_spy_guesses_the_earliest_relayer_outside_the_coalition() {
        let id = MsgId::from_bytes([1; 32]);
        let log = |peer: &str, first: &[(u64, &str, bool)]| NodeLog {
            peer: peer.to_owned(),
            own: HashSet::new(),
            first: first
                .iter()
                .map(|(t, f, stem)| {
                    let s = Sighting {
                        t: *t,
                        from: (*f).to_owned(),
                        stem: *stem,
                    };
                    (id.to_bytes(), s)
                })
                .collect(),
        };
        // Node 0 saw it from node 1 at t = 5, node 2 from node 0 (a member) on its stem at
        // t = 3 and node 3 at t = 9.
        let logs = vec![
            log("a", &[(5, "b", false)]),
            log("b", &[]),
            log("c", &[(3, "a", true)]),
            log("d", &[(9, "c", false)]),
        ];
        let index: HashMap<&str, usize> = logs
            .iter()
            .enumerate()
            .map(|(i, l)| (l.peer.as_str(), i))
            .collect();
        let u = (&id, &[9; 32]);
        assert_eq!(guess_origin(u, &[0, 2], &logs, &index), Some((1, false)));
        assert_eq!(guess_origin(u, &[3], &logs, &index), Some((2, false)));
        assert_eq!(guess_origin(u, &[2], &logs, &index), Some((0, true)));
        assert_eq!(guess_origin(u, &[1], &logs, &index), None);
    }
}
