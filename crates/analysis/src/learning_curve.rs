//! Learning curves: planning success of each model's checkpoints against its training steps,
//! with 95% Wilson intervals as error bars and horizontal reference lines (e.g. the do-nothing
//! and random policies' success), and below it the checkpoints' validation loss. A 1200 x 900
//! PNG drawn with plotters in the embedded font.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::axis::{Axis, extent};
use crate::marks::{self, Look, Note};
use crate::style::{self, Scale, colour, err};

const W: u32 = 1200;
const H: u32 = 900;

/// One evaluated checkpoint of a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningPoint {
    /// Training (optimizer) steps of the checkpoint.
    pub step: u64,
    /// Success rate over the evaluation episodes, in [0, 1].
    pub success: f64,
    /// The 95% Wilson interval of the success rate, in [0, 1].
    pub low: f64,
    pub high: f64,
    /// The checkpoint's validation loss, where it was measured.
    pub val_loss: Option<f64>,
}

/// A model's checkpoints, drawn as one line.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningSeries {
    /// The model's name in the legend.
    pub label: String,
    /// Its checkpoints (drawn in step order).
    pub points: Vec<LearningPoint>,
}

/// A horizontal line at a success rate reached without a trained model.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// E.g. "do nothing" or "random actions"; the legend adds the rate.
    pub label: String,
    /// In [0, 1].
    pub success: f64,
}

fn check(series: &[LearningSeries], references: &[Reference]) -> Result<(), String> {
    if series.iter().all(|s| s.points.is_empty()) {
        return Err("no learning-curve points to draw".into());
    }
    let rate = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
    for s in series {
        for p in &s.points {
            if !(rate(p.success) && rate(p.low) && rate(p.high)) {
                return Err(format!(
                    "{} at step {}: success {} [{}, {}] is not a rate in [0, 1]",
                    s.label, p.step, p.success, p.low, p.high
                ));
            }
            if p.low > p.success + 1e-9 || p.success > p.high + 1e-9 {
                return Err(format!(
                    "{} at step {}: success {} lies outside its interval [{}, {}]",
                    s.label, p.step, p.success, p.low, p.high
                ));
            }
            if let Some(v) = p.val_loss.filter(|v| !v.is_finite()) {
                return Err(format!("{} at step {}: validation loss is {v}", s.label, p.step));
            }
        }
    }
    match references.iter().find(|r| !rate(r.success)) {
        Some(r) => Err(format!(
            "reference '{}': success {} is not a rate in [0, 1]",
            r.label, r.success
        )),
        None => Ok(()),
    }
}

/// Each series' points in step order.
fn sorted(series: &[LearningSeries]) -> Vec<Vec<LearningPoint>> {
    series
        .iter()
        .map(|s| {
            let mut p = s.points.clone();
            p.sort_by_key(|p| p.step);
            p
        })
        .collect()
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: Scale,
    title: &str,
    series: &[LearningSeries],
    references: &[Reference],
) -> Result<(), String> {
    let body = style::titled(root, s, title)?;
    let (top, bottom) = body.split_vertically(s.px(500.0));
    let points = sorted(series);
    let (lo, hi) = extent(points.iter().flatten().map(|p| p.step as f64)).unwrap_or((0.0, 1.0));
    let (x, x_desc) = if lo > 0.0 && hi / lo > 30.0 {
        (Axis::log(lo, hi), "training steps (log scale)")
    } else {
        (Axis::linear(0.0, hi, true), "training steps")
    };
    let y = Axis::linear(0.0, 100.0, true);
    let mut chart = style::chart(&top, s, "planning success", &x, &y, x_desc, "success rate (%)")?;
    let shades = [style::REFERENCE, RGBColor(0, 0, 0), RGBColor(170, 170, 170)];
    for (k, r) in references.iter().enumerate() {
        let label = format!("{} ({:.0}%)", r.label, 100.0 * r.success);
        let line = [x.range().start, x.range().end].map(|t| (t, 100.0 * r.success));
        marks::dashed(&mut chart, s, &line, shades[k % shades.len()], Some(&label))?;
    }
    let dx = (x.to(x.hi) - x.to(x.lo)) * 0.004;
    for (i, (se, pts)) in series.iter().zip(&points).enumerate() {
        let shift = dx * (i as f64 - (series.len() as f64 - 1.0) / 2.0);
        let bars: Vec<(f64, f64, f64, f64)> = pts
            .iter()
            .map(|p| {
                (
                    x.to(p.step as f64) + shift,
                    100.0 * p.low,
                    100.0 * p.success,
                    100.0 * p.high,
                )
            })
            .collect();
        marks::error_bars(&mut chart, s, &bars, colour(i))?;
        let line: Vec<(f64, f64)> = bars.iter().map(|b| (b.0, b.2)).collect();
        marks::series(&mut chart, s, &line, Look::marked(colour(i)), Some(&se.label))?;
    }
    marks::note(&mut chart, s, Note::ErrorBar, "95% Wilson interval")?;
    style::legend(&mut chart, s, SeriesLabelPosition::UpperLeft)?;

    let losses: Vec<Vec<(f64, f64)>> = points
        .iter()
        .map(|pts| {
            pts.iter()
                .filter_map(|p| p.val_loss.map(|v| (p.step as f64, v)))
                .collect()
        })
        .collect();
    let Some((lo, hi)) = extent(losses.iter().flatten().map(|p| p.1)) else {
        let note = s.text(style::AXIS_LABEL).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        let (w, h) = bottom.dim_in_pixel();
        return bottom
            .draw_text("no validation loss recorded", &note, (w as i32 / 2, h as i32 / 2))
            .map_err(err);
    };
    let y = Axis::for_loss(lo, hi);
    let desc = if y.log {
        "validation loss (log scale)"
    } else {
        "validation loss"
    };
    let mut chart = style::chart(&bottom, s, "validation loss", &x, &y, x_desc, desc)?;
    for (i, (se, pts)) in series.iter().zip(&losses).enumerate() {
        let on: Vec<(f64, f64)> = pts.iter().map(|&(t, v)| (x.to(t), y.to(v))).collect();
        if !on.is_empty() {
            marks::series(&mut chart, s, &on, Look::marked(colour(i)), Some(&se.label))?;
        }
    }
    style::legend(&mut chart, s, SeriesLabelPosition::UpperRight)
}

/// Writes the learning curves of `series` (with `references` as horizontal lines; may be empty)
/// to `path` as a 1200 x 900 PNG, whole or not at all. No points, a rate outside [0, 1] or
/// outside its interval, and a non-finite validation loss are errors naming the series and step.
pub fn write_learning_curve(
    path: &Path,
    title: &str,
    series: &[LearningSeries],
    references: &[Reference],
) -> Result<(), String> {
    check(series, references).map_err(|e| format!("{}: {e}", path.display()))?;
    style::write_figure_png(path, W, H, |root, s| draw(root, s, title, series, references))
}
