//! The experiment's SVG (plotters, SVG backend only): left, episodes per worker to the
//! threshold against N (every seed as a point, the median as a line); right, the learning
//! curve (deterministic success vs episodes per worker) of one seed per N.

use std::path::Path;

use plotters::prelude::*;

use crate::error::SimError;
use crate::experiment::{Summary, median};
use crate::run::RunResult;

fn plot_err(e: impl std::fmt::Display) -> SimError {
    SimError::Plot(e.to_string())
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The `i`-th colour of the plots' palette (cycling).
pub fn palette(i: usize) -> RGBColor {
    PALETTE.get(i % PALETTE.len()).copied().unwrap_or(BLACK)
}

/// Writes the two-panel plot of `results` to `path`.
///
/// # Errors
/// `Plot` if drawing or writing fails.
pub fn experiment_svg(
    path: &Path,
    results: &[RunResult],
    summaries: &[Summary],
) -> Result<(), SimError> {
    let root = SVGBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let (left, right) = root.split_horizontally(560);

    let max_n = summaries.iter().map(|s| s.workers).max().unwrap_or(1);
    let max_eps = results
        .iter()
        .map(|r| r.episodes_per_worker)
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&left)
        .caption("Episodes per worker to 90 % success", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5f64..(max_n as f64 + 0.5), 0.0f64..max_eps)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("workers N")
        .y_desc("episodes per worker")
        .draw()
        .map_err(plot_err)?;
    chart
        .draw_series(results.iter().map(|r| {
            let style = if r.reached {
                PALETTE[0].filled()
            } else {
                PALETTE[3].filled()
            };
            Circle::new((r.workers as f64, r.episodes_per_worker), 4, style)
        }))
        .map_err(plot_err)?
        .label("one seed (red: budget hit)")
        .legend(|(x, y)| Circle::new((x, y), 4, PALETTE[0].filled()));
    chart
        .draw_series(LineSeries::new(
            summaries.iter().map(|s| (s.workers as f64, s.episodes.0)),
            PALETTE[1].stroke_width(2),
        ))
        .map_err(plot_err)?
        .label("median")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], PALETTE[1].stroke_width(2)));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(plot_err)?;

    // One seed per N: the run whose episodes-to-threshold is the median's nearest.
    let mut curves = Vec::new();
    for s in summaries {
        let runs: Vec<&RunResult> = results.iter().filter(|r| r.workers == s.workers).collect();
        let m = median(
            &runs
                .iter()
                .map(|r| r.episodes_per_worker)
                .collect::<Vec<_>>(),
        );
        if let Some(r) = runs.into_iter().min_by(|a, b| {
            (a.episodes_per_worker - m)
                .abs()
                .total_cmp(&(b.episodes_per_worker - m).abs())
        }) {
            curves.push(r);
        }
    }
    let x_max = curves
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.episodes_per_worker))
        .fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&right)
        .caption("Learning curves (median seed per N)", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0f64..x_max, 0.0f64..1.0f64)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("training episodes per worker")
        .y_desc("deterministic success rate")
        .draw()
        .map_err(plot_err)?;
    for (i, r) in curves.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                r.curve
                    .iter()
                    .map(|p| (p.episodes_per_worker, f64::from(p.success_rate))),
                color.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(format!("N = {} (seed {})", r.workers, r.seed))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)
}
