//! Text output of each command: key-value lines for one thing, aligned tables for many.
//! (`--json` prints the views themselves; this module is only the human form.)

use std::fmt::Write as _;
use std::path::Path;

use super::curve::CurveRow;
use super::eval::EvalView;
use super::export::{ModelLayout, layout_path};
use super::verify::VerifyReport;
use swarm_api::view::{BlockSummary, BlockView, FoundMsg, HeaderView, MsgView, Status};

/// Appends `key value` with the keys aligned.
fn kv(out: &mut String, key: &str, value: impl std::fmt::Display) {
    let _ = writeln!(out, "{key:<13} {value}");
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
}

/// The first 16 hex characters of a hash (tables).
fn short(hex: &str) -> &str {
    hex.get(..16).unwrap_or(hex)
}

/// `YYYY-MM-DD HH:MM:SS.mmm` UTC of a Unix time in ms (Hinnant's civil-from-days).
#[must_use]
pub fn utc(ms: u64) -> String {
    let days = ms / 86_400_000;
    let rem = ms % 86_400_000;
    let (h, m, s, milli) = (
        rem / 3_600_000,
        rem / 60_000 % 60,
        rem / 1000 % 60,
        rem % 1000,
    );
    let z = days.saturating_add(719_468);
    let era = z / 146_097;
    let doe = z % 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + u64::from(month <= 2);
    format!("{year:04}-{month:02}-{d:02} {h:02}:{m:02}:{s:02}.{milli:03}")
}

/// `status`.
#[must_use]
pub fn status(s: &Status) -> String {
    let mut o = String::new();
    kv(&mut o, "chain", &s.chain.chain_name);
    kv(&mut o, "chain id", s.chain.chain_id);
    kv(&mut o, "genesis", s.chain.genesis);
    kv(&mut o, "tip", s.chain.tip);
    kv(&mut o, "height", s.chain.height);
    kv(&mut o, "total work", &s.chain.total_work);
    kv(&mut o, "model root", s.chain.model_root);
    if let Some(l) = &s.live {
        kv(&mut o, "peers", l.peers);
        kv(
            &mut o,
            "mempool",
            format!(
                "{} msgs, {} bytes, {} for the tip",
                l.mempool.count, l.mempool.bytes, l.mempool.for_tip
            ),
        );
        kv(&mut o, "rounds", l.rounds);
        kv(&mut o, "hash rate", format!("{} H/s", opt(l.hash_rate, 0)));
        let r = &l.last_round;
        kv(
            &mut o,
            "last round",
            format!(
                "mean return {}, success rate {} (train {} s, wait {} s, mine {} s, validate {} s)",
                opt(r.mean_return, 3),
                opt(r.success_rate, 3),
                opt(r.train_seconds, 2),
                opt(r.wait_seconds, 2),
                opt(r.mine_seconds, 2),
                opt(r.validate_seconds, 2)
            ),
        );
        if let Some(dp) = &l.privacy {
            let budget = dp
                .epsilon_budget
                .map_or_else(|| "no budget".to_owned(), |b| format!("budget {b}"));
            let spent = if dp.budget_spent {
                ", spent: no more updates leave the node"
            } else {
                ""
            };
            kv(
                &mut o,
                "privacy",
                format!(
                    "epsilon {:.3} at delta {:e} over {} updates (clip {}, noise {}; {budget}{spent})",
                    dp.epsilon, dp.delta, dp.releases, dp.clip, dp.noise_multiplier
                ),
            );
        }
    }
    o
}

/// `head`, and the header part of `block`.
#[must_use]
pub fn header(h: &HeaderView) -> String {
    let mut o = String::new();
    kv(&mut o, "hash", h.hash);
    kv(&mut o, "height", h.height);
    kv(&mut o, "parent", h.parent);
    kv(
        &mut o,
        "time",
        format!("{} ({} ms)", utc(h.timestamp_ms), h.timestamp_ms),
    );
    kv(&mut o, "version", h.version);
    kv(&mut o, "target", &h.target);
    kv(&mut o, "nonce", h.nonce);
    kv(&mut o, "msgs root", &h.msgs_root);
    kv(&mut o, "model root", h.model_root);
    kv(&mut o, "updates", h.update_count);
    kv(&mut o, "body bytes", h.body_bytes);
    o
}

/// `block`: the header, then one line per update.
#[must_use]
pub fn block(b: &BlockView) -> String {
    let mut o = header(&b.header);
    kv(
        &mut o,
        "best chain",
        if b.best_chain { "yes" } else { "no" },
    );
    if let Some(w) = b.weight {
        kv(&mut o, "share weight", w);
    }
    if b.msgs.is_empty() {
        return o;
    }
    let _ = writeln!(
        o,
        "\n{:>3}  {:<64}  {:<16}  {:>9}  {:>8}  {:>11}  {:>7}  {:>9}  {:>6}",
        "#",
        "msg id",
        "pseudonym",
        "env_steps",
        "episodes",
        "mean_return",
        "success",
        "norm",
        "shares"
    );
    for (i, m) in b.msgs.iter().enumerate() {
        let _ = writeln!(
            o,
            "{:>3}  {:<64}  {:<16}  {:>9}  {:>8}  {:>11.3}  {:>7.3}  {:>9.4}  {:>6}",
            i,
            m.id,
            short(&m.pseudonym),
            m.samples,
            m.episodes,
            m.mean_return,
            m.success_rate,
            m.update_norm,
            m.shares
        );
    }
    o
}

/// `blocks`: one line per block.
#[must_use]
pub fn summaries(rows: &[BlockSummary]) -> String {
    let mut o = format!(
        "{:>7}  {:<16}  {:<23}  {:>7}  {:>9}  {:>8}  {:>11}  {:>7}\n",
        "height",
        "hash",
        "time (UTC)",
        "updates",
        "env_steps",
        "episodes",
        "mean_return",
        "success"
    );
    for r in rows {
        let _ = writeln!(
            o,
            "{:>7}  {:<16}  {:<23}  {:>7}  {:>9}  {:>8}  {:>11}  {:>7}",
            r.height,
            short(&r.hash.to_hex()),
            utc(r.timestamp_ms),
            r.updates,
            r.env_steps,
            r.episodes,
            opt(r.mean_return, 3),
            opt(r.success_rate, 3)
        );
    }
    o
}

fn msg_fields(o: &mut String, m: &MsgView) {
    kv(o, "id", m.id);
    kv(o, "chain id", m.chain_id);
    kv(o, "base", m.base);
    kv(o, "pseudonym", &m.pseudonym);
    kv(o, "params", m.params);
    kv(o, "payload hash", &m.payload_hash);
    kv(o, "env steps", m.samples);
    kv(o, "episodes", m.episodes);
    kv(o, "mean return", format!("{:.4}", m.mean_return));
    kv(o, "success rate", format!("{:.4}", m.success_rate));
    kv(o, "update norm", format!("{:.6}", m.update_norm));
    kv(o, "shares", m.shares);
}

/// `msg`.
#[must_use]
pub fn msg(f: &FoundMsg) -> String {
    let mut o = String::new();
    msg_fields(&mut o, &f.msg);
    match f.block {
        Some(b) => kv(&mut o, "block", b),
        None => kv(&mut o, "block", "(mempool)"),
    }
    o
}

/// `model`.
#[must_use]
pub fn layout(l: &ModelLayout, out: &Path) -> String {
    let mut o = String::new();
    kv(
        &mut o,
        "wrote",
        format!(
            "{} ({} bytes: {} f32 little-endian)",
            out.display(),
            l.bytes,
            l.param_count
        ),
    );
    kv(&mut o, "layout", layout_path(out).display());
    kv(
        &mut o,
        "block",
        format!("{} at height {}", l.block, l.height),
    );
    kv(&mut o, "model root", l.model_root);
    kv(
        &mut o,
        "params",
        format!("actor {} + critic {}", l.actor_params, l.critic_params),
    );
    o
}

/// `verify`.
#[must_use]
pub fn verify(r: &VerifyReport) -> String {
    match &r.bad {
        None if r.from_height == 0 => format!(
            "ok, {} blocks (tip {}, model root {})\n",
            r.blocks, r.tip, r.model_root
        ),
        None => format!(
            "ok, {} blocks (tip {}, model root {}) from the snapshot at height {}: headers \
             1..={} by the header rules, its state by its model_root, blocks {}..={} in full\n",
            r.blocks,
            r.tip,
            r.model_root,
            r.from_height,
            r.from_height,
            r.from_height.saturating_add(1),
            r.blocks
        ),
        Some(b) => format!(
            "bad block at height {} ({}): {}\n{} blocks before it verified\n",
            b.height, b.hash, b.reason, r.blocks
        ),
    }
}

/// `curve`: the rows as a table.
#[must_use]
pub fn curve(rows: &[CurveRow]) -> String {
    let mut o = format!(
        "{:>7}  {:>9}  {:>7}  {:>9}  {:>11}  {:>8}  {:>11}  {:>7}\n",
        "height",
        "time_s",
        "updates",
        "env_steps",
        "total_steps",
        "episodes",
        "mean_return",
        "success"
    );
    for r in rows {
        let _ = writeln!(
            o,
            "{:>7}  {:>9.3}  {:>7}  {:>9}  {:>11}  {:>8}  {:>11}  {:>7}",
            r.height,
            r.time_s,
            r.updates,
            r.env_steps,
            r.total_env_steps,
            r.episodes,
            opt(r.mean_return, 3),
            opt(r.success_rate, 3)
        );
    }
    o
}

/// `eval`.
#[must_use]
pub fn eval(e: &EvalView) -> String {
    let mut o = String::new();
    kv(
        &mut o,
        "block",
        format!("{} at height {}", e.block, e.height),
    );
    kv(
        &mut o,
        "episodes",
        format!("{} (seed {})", e.episodes, e.seed),
    );
    kv(&mut o, "success rate", format!("{:.3}", e.success_rate));
    kv(&mut o, "mean return", format!("{:.3}", e.mean_return));
    kv(&mut o, "mean length", format!("{:.1}", e.mean_length));
    kv(&mut o, "model", e.layers.clone());
    o
}

/// `linkage`: per coalition size, origin accuracy and linkage accuracy by feature, each
/// beside chance.
pub fn linkage(r: &super::linkage::LinkageReport) -> String {
    let mut o = format!(
        "{} nodes, {} updates with a known signer on the chain\n",
        r.nodes, r.updates
    );
    for c in &r.coalitions {
        o.push_str(&format!(
            "coalition of {} ({} subsets)\n  origin   {:.3} (chance {:.3}, {} guesses; first spy {:.3}, stem-aware {:.3})\n           first seen on a stem {:.3} (first spy right {:.3}), on gossip {:.3} (right {:.3})\n  linkage  {} trials:",
            c.size, c.coalitions, c.origin_accuracy, c.origin_chance, c.origin_trials,
            c.origin_first_spy, c.origin_stem_aware, c.origin_stem_share, c.origin_stem_hit,
            1.0 - c.origin_stem_share, c.origin_gossip_hit, c.link_trials
        ));
        for (name, acc) in super::linkage::FEATURES.iter().zip(&c.link_accuracy) {
            o.push_str(&format!(" {name} {acc:.3}"));
        }
        o.push('\n');
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00.000");
        assert_eq!(utc(951_782_400_000), "2000-02-29 00:00:00.000");
        assert_eq!(utc(1_700_000_000_123), "2023-11-14 22:13:20.123");
    }
}
