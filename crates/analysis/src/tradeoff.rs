//! Success against time per plan, one series per planner (its budgets joined by a line), each
//! point with its 95% Wilson interval as an error bar; time on a logarithmic axis. A 1200 x 750
//! PNG drawn with plotters in the embedded font (crate::style).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::axis::{Axis, extent};
use crate::marks::{self, Look, Note};
use crate::style::{self, Scale, colour};

const W: u32 = 1200;
const H: u32 = 750;

/// One measured budget of a planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Seconds per plan.
    pub seconds: f64,
    /// Success rate and its interval, in [0, 1].
    pub success: f64,
    pub low: f64,
    pub high: f64,
}

/// A planner's points, in budget order.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<Point>,
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: Scale,
    series: &[Series],
    title: &str,
) -> Result<(), String> {
    let (lo, hi) = extent(
        series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.seconds))
            .filter(|v| *v > 0.0),
    )
    .unwrap_or((0.1, 1.0));
    let x = Axis::log(lo, hi);
    let y = Axis::linear(0.0, 100.0, true);
    let mut chart = style::chart(
        root,
        s,
        title,
        &x,
        &y,
        "planning time (seconds per plan, log scale)",
        "success rate (%)",
    )?;
    for (i, se) in series.iter().enumerate() {
        let col = colour(i);
        let bars: Vec<(f64, f64, f64, f64)> = se
            .points
            .iter()
            .filter(|p| p.seconds > 0.0 && p.success.is_finite())
            .map(|p| (x.to(p.seconds), 100.0 * p.low, 100.0 * p.success, 100.0 * p.high))
            .collect();
        marks::error_bars(&mut chart, s, &bars, col)?;
        let pts: Vec<(f64, f64)> = bars.iter().map(|b| (b.0, b.2)).collect();
        marks::series(&mut chart, s, &pts, Look::marked(col), Some(&se.label))?;
    }
    if !series.is_empty() {
        marks::note(&mut chart, s, Note::ErrorBar, "95% Wilson interval")?;
    }
    style::legend(&mut chart, s, SeriesLabelPosition::UpperLeft)
}

/// The chart as RGB pixels `(width, height, [h, w, 3])`.
pub fn raster(series: &[Series], title: &str) -> Result<(usize, usize, Vec<u8>), String> {
    let px = style::raster(W, H, |root, s| draw(root, s, series, title))?;
    Ok((W as usize, H as usize, px))
}

/// Writes the chart to `path` (PNG, 1200 x 750, whole or not at all).
pub fn write_tradeoff(path: &Path, series: &[Series], title: &str) -> Result<(), String> {
    style::write_figure_png(path, W, H, |root, s| draw(root, s, series, title))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::style::PALETTE;

    /// Pixels within a small distance of `c` (anti-aliasing blends edges only).
    fn near(px: &[u8], c: [u8; 3]) -> usize {
        px.chunks_exact(3)
            .filter(|p| p.iter().zip(c).all(|(a, b)| (*a as i32 - b as i32).abs() <= 6))
            .count()
    }

    #[test]
    fn draws_every_series_in_its_colour() {
        let s = |label: &str, pts: &[(f64, f64)]| Series {
            label: label.into(),
            points: pts
                .iter()
                .map(|&(seconds, success)| Point {
                    seconds,
                    success,
                    low: (success - 0.1).max(0.0),
                    high: (success + 0.1).min(1.0),
                })
                .collect(),
        };
        let series = [s("cem", &[(0.3, 0.2), (1.0, 0.6)]), s("icem", &[(0.1, 0.5)])];
        let (w, h, px) = raster(&series, "two-room fast-lewm").unwrap();
        assert_eq!((w, h, px.len()), (1200, 750, 1200 * 750 * 3));
        for c in &PALETTE[..2] {
            let n = near(&px, *c);
            assert!(n > 200, "colour {c:?} drawn {n} times");
        }
        assert!(near(&px, PALETTE[2]) < 20, "a third series was drawn");
    }
}
