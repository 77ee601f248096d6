//! JSON views of chain values (hashes as lowercase hex, work as a decimal string, vectors
//! left out: a 35 k-parameter update is not JSON material).

use serde_json::{Value, json};
use swarm_chain::{SealedHeader, UpdateMsg};

/// A header with its hash.
#[must_use]
pub fn header(h: &SealedHeader) -> Value {
    json!({
        "hash": h.hash().to_hex(),
        "version": h.version,
        "height": h.height,
        "parent": h.parent.to_hex(),
        "timestamp_ms": h.timestamp_ms,
        "target": format!("{:08x}", h.target.0),
        "msgs_root": h.msgs_root.to_hex(),
        "model_root": h.model_root.to_hex(),
        "update_count": h.update_count,
        "body_bytes": h.body_bytes,
        "nonce": h.nonce,
    })
}

/// An update message without its vector.
#[must_use]
pub fn msg(m: &UpdateMsg) -> Value {
    let s = m.stats();
    json!({
        "id": m.id().to_hex(),
        "chain_id": m.chain_id().to_hex(),
        "base": m.base().to_hex(),
        "pseudonym": hex::encode(m.pseudonym()),
        "params": m.update().len(),
        "payload_hash": m.payload_hash().to_hex(),
        "samples": m.samples(),
        "episodes": s.episodes,
        "mean_return": s.mean_return,
        "success_rate": s.success_rate,
        "update_norm": swarm_chain::validate::l2_norm(m.update()),
    })
}

/// Summary statistics of a parameter vector (in f64, so the summary itself is exact
/// enough to compare models by eye).
#[must_use]
pub fn param_summary(params: &[f32]) -> Value {
    let n = params.len();
    let (mut sum, mut sq) = (0.0f64, 0.0f64);
    let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
    for &p in params {
        let p = f64::from(p);
        sum += p;
        sq += p * p;
        min = min.min(p);
        max = max.max(p);
    }
    #[allow(clippy::cast_precision_loss)]
    let mean = if n == 0 { 0.0 } else { sum / n as f64 };
    json!({
        "param_count": n,
        "l2_norm": sq.sqrt(),
        "mean": mean,
        "min": if n == 0 { 0.0 } else { min },
        "max": if n == 0 { 0.0 } else { max },
    })
}
