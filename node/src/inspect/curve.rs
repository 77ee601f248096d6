//! `curve`: the learning curve the chain records. One row per block after genesis, from
//! the stats its updates carry (the workers' own rounds: episodes finished, mean return,
//! success rate); written as CSV and drawn as an SVG (plotters' SVG backend: mean return
//! and success rate against height).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::export::write;
use super::source::Source;
use crate::NodeError;
use swarm_api::view::BlockSummary;

/// CSV header line (also the column order of [`csv`]).
pub const CSV_HEADER: &str = "height,time_s,timestamp_ms,updates,env_steps,total_env_steps,episodes,mean_return,success_rate";

/// One block of the curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// Height.
    pub height: u64,
    /// Seconds since genesis (block timestamps).
    pub time_s: f64,
    /// Block timestamp, ms since the Unix epoch.
    pub timestamp_ms: u64,
    /// Updates in the block.
    pub updates: u32,
    /// Environment steps of those updates.
    pub env_steps: u64,
    /// Environment steps of every block up to this one.
    pub total_env_steps: u64,
    /// Episodes those rounds finished.
    pub episodes: u64,
    /// Episode-weighted mean return (`None`: no episode finished).
    pub mean_return: Option<f64>,
    /// Episode-weighted success rate.
    pub success_rate: Option<f64>,
}

/// The curve of the source's whole best chain.
///
/// # Errors
/// The source failed.
pub fn rows(src: &dyn Source) -> Result<Vec<CurveRow>, NodeError> {
    let tip = src.status()?.chain.height;
    if tip == 0 {
        return Ok(Vec::new());
    }
    let genesis_ms = src.genesis().genesis.header().timestamp_ms;
    Ok(from_summaries(&src.summaries(1, tip)?, genesis_ms))
}

/// Curve rows from block summaries (in height order).
#[must_use]
pub fn from_summaries(summaries: &[BlockSummary], genesis_ms: u64) -> Vec<CurveRow> {
    let mut total = 0u64;
    summaries
        .iter()
        .map(|s| {
            total = total.saturating_add(s.env_steps);
            #[allow(
                clippy::cast_precision_loss,
                reason = "ms since genesis, far below 2^52"
            )]
            let time_s = s.timestamp_ms.saturating_sub(genesis_ms) as f64 / 1000.0;
            CurveRow {
                height: s.height,
                time_s,
                timestamp_ms: s.timestamp_ms,
                updates: s.updates,
                env_steps: s.env_steps,
                total_env_steps: total,
                episodes: s.episodes,
                mean_return: s.mean_return,
                success_rate: s.success_rate,
            }
        })
        .collect()
}

/// The curve as CSV ([`CSV_HEADER`], then one line per row; empty cells for blocks whose
/// rounds finished no episode).
#[must_use]
pub fn csv(rows: &[CurveRow]) -> String {
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in rows {
        let _ = writeln!(
            out,
            "{},{:.3},{},{},{},{},{},{},{}",
            r.height,
            r.time_s,
            r.timestamp_ms,
            r.updates,
            r.env_steps,
            r.total_env_steps,
            r.episodes,
            opt(r.mean_return),
            opt(r.success_rate)
        );
    }
    out
}

/// Writes the CSV and/or SVG files asked for.
///
/// # Errors
/// A file cannot be written, or the plot cannot be drawn.
pub fn write_files(
    rows: &[CurveRow],
    csv_path: Option<&Path>,
    svg_path: Option<&Path>,
) -> Result<(), NodeError> {
    if let Some(p) = csv_path {
        write(p, csv(rows).as_bytes())?;
    }
    if let Some(p) = svg_path {
        let svg = svg(rows).map_err(|reason| NodeError::Plot {
            file: p.to_owned(),
            reason,
        })?;
        write(p, svg.as_bytes())?;
    }
    Ok(())
}

/// The curve as an SVG document: mean return (top) and success rate (bottom) per height.
///
/// # Errors
/// What plotters reports (a message).
pub fn svg(rows: &[CurveRow]) -> Result<String, String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (top, bottom) = root.split_vertically(320);
        let points = |f: fn(&CurveRow) -> Option<f64>| -> Vec<(f64, f64)> {
            #[allow(clippy::cast_precision_loss, reason = "heights far below 2^52")]
            rows.iter()
                .filter_map(|r| f(r).map(|y| (r.height as f64, y)))
                .collect()
        };
        let returns = points(|r| r.mean_return);
        let (lo, hi) = y_range(&returns);
        panel(
            &top,
            "mean return per block",
            "mean return",
            &returns,
            lo..hi,
            &BLUE,
        )?;
        let success = points(|r| r.success_rate);
        panel(
            &bottom,
            "success rate per block",
            "success rate",
            &success,
            0.0..1.0,
            &RED,
        )?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// The y range of `points`, padded, never empty.
fn y_range(points: &[(f64, f64)]) -> (f64, f64) {
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// One line chart of `points` (x = height).
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    points: &[(f64, f64)],
    y: std::ops::Range<f64>,
    color: &RGBColor,
) -> Result<(), String> {
    let x_lo = points.first().map_or(0.0, |p| p.0);
    let x_hi = points.last().map_or(1.0, |p| p.0).max(x_lo + 1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d(x_lo..x_hi, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("height")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc(y_desc)
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(points.iter().copied(), color))
        .map_err(|e| e.to_string())?;
    Ok(())
}
