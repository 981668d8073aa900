//! The open-loop error-vs-horizon chart (docs/model.md §6), as PNG and SVG: every curve's mean
//! latent error with ±1 s.d. error bars over its start states, its least-squares line (dashed,
//! the slope in the legend), axis labels with units and a boxed legend. Drawn with plotters in
//! the embedded font (crate::style).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::axis::{Axis, extent};
use crate::marks::{self, Look, Note};
use crate::openloop::Curve;
use crate::style::{self, Scale, colour};

const W: u32 = 1200;
const H: u32 = 750;

/// The chart on `root`.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: Scale,
    curves: &[Curve],
    title: &str,
) -> Result<(), String> {
    let t_max = extent(curves.iter().flat_map(|c| c.t.iter().map(|t| *t as f64))).map_or(50.0, |e| e.1.max(1.0));
    let y_max = extent(
        curves
            .iter()
            .flat_map(|c| c.mean.iter().zip(&c.std).map(|(m, sd)| m + sd.max(0.0))),
    )
    .map_or(1.0, |e| e.1.max(1e-9));
    let (x, y) = (Axis::linear(0.0, t_max, true), Axis::linear(0.0, y_max * 1.05, true));
    let mut chart = style::chart(
        root,
        s,
        title,
        &x,
        &y,
        "horizon t (env steps after the start state)",
        "latent MSE per dimension",
    )?;
    // Error bars of several curves sit a little apart so they do not hide each other.
    let dx = (x.hi - x.lo) * 0.004;
    for (i, c) in curves.iter().enumerate() {
        let col = colour(i);
        let shift = dx * (i as f64 - (curves.len() as f64 - 1.0) / 2.0);
        let bars: Vec<(f64, f64, f64, f64)> =
            c.t.iter()
                .zip(&c.mean)
                .zip(&c.std)
                .map(|((t, m), sd)| (*t as f64 + shift, (m - sd).max(0.0), *m, m + sd))
                .filter(|b| b.1.is_finite() && b.3.is_finite())
                .collect();
        marks::error_bars(&mut chart, s, &bars, col)?;
        let label = match c.fit {
            Some(f) => format!("{} (slope {:.2e} per step)", c.label, f.slope),
            None => c.label.clone(),
        };
        let pts: Vec<(f64, f64)> = bars.iter().map(|b| (b.0, b.2)).collect();
        marks::series(&mut chart, s, &pts, Look::marked(col), Some(&label))?;
        if let Some(line) = c.fit.and_then(|f| clip(f.intercept, f.slope, &x, &y)) {
            marks::dashed(&mut chart, s, &line, col, None)?;
        }
    }
    if curves.iter().any(|c| c.fit.is_some()) {
        marks::dashed(&mut chart, s, &[], BLACK, Some("least-squares line"))?;
    }
    if let Some(starts) = curves.iter().map(|c| c.starts).max() {
        marks::note(
            &mut chart,
            s,
            Note::ErrorBar,
            &format!("±1 s.d. over {starts} start states"),
        )?;
    }
    style::legend(&mut chart, s, SeriesLabelPosition::UpperLeft)
}

/// The part of the line `a + b t` inside the chart (plotters does not clip), or None.
fn clip(a: f64, b: f64, x: &Axis, y: &Axis) -> Option<[(f64, f64); 2]> {
    let (mut t0, mut t1) = (x.lo, x.hi);
    if b != 0.0 {
        let (ta, tb) = ((y.lo - a) / b, (y.hi - a) / b);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    } else if !(y.lo..=y.hi).contains(&a) {
        return None;
    }
    (t0 < t1).then_some([(t0, a + b * t0), (t1, a + b * t1)])
}

/// The chart as an SVG document.
pub fn svg(curves: &[Curve], title: &str) -> Result<String, String> {
    style::svg(W, H, |root, s| draw(root, s, curves, title))
}

/// The chart as RGB pixels `(width, height, [h, w, 3])`.
pub fn raster(curves: &[Curve], title: &str) -> Result<(usize, usize, Vec<u8>), String> {
    let px = style::raster(W, H, |root, s| draw(root, s, curves, title))?;
    Ok((W as usize, H as usize, px))
}

/// Writes `path.svg` and `path.png` (1200 x 750), each whole or not at all (fastlewm-files).
pub fn write_chart(path: &Path, curves: &[Curve], title: &str) -> Result<(), String> {
    let svg_path = path.with_extension("svg");
    let doc = svg(curves, title).map_err(|e| format!("{}: {e}", svg_path.display()))?;
    fastlewm_files::write_file(&svg_path, doc.as_bytes()).map_err(|e| format!("{}: {e}", svg_path.display()))?;
    style::write_figure_png(&path.with_extension("png"), W, H, |root, s| {
        draw(root, s, curves, title)
    })
}
