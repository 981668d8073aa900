//! Success against time per plan, one series per planner (its budgets joined by a line), each
//! point with its 95% Wilson interval; time on a log axis. A PNG drawn with the embedded font.

use std::path::Path;

use crate::canvas::{COLOURS, Canvas, write_png};

const W: usize = 720;
const H: usize = 440;
const LEFT: f64 = 60.0;
const RIGHT: f64 = 170.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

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

/// The chart as RGB pixels `[H, W, 3]`.
pub fn raster(series: &[Series], title: &str) -> (usize, usize, Vec<u8>) {
    let secs = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.seconds))
        .filter(|s| *s > 0.0);
    let (lo, hi) = secs.fold((f64::INFINITY, 0f64), |(a, b), s| (a.min(s), b.max(s)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.1, 1.0) };
    // Whole decades around the data.
    let (d0, d1) = (lo.log10().floor(), hi.log10().ceil().max(lo.log10().floor() + 1.0));
    let px = |s: f64| LEFT + (s.max(1e-12).log10() - d0) / (d1 - d0) * (W as f64 - LEFT - RIGHT);
    let py = |v: f64| H as f64 - BOTTOM - v * (H as f64 - TOP - BOTTOM);
    let mut cv = Canvas::new(W, H);
    let black = [0, 0, 0];
    cv.text_mid(title, W as f64 / 2.0, 12.0, black);
    let (x0, x1, y0, y1) = (px(10f64.powf(d0)), px(10f64.powf(d1)), py(0.0), py(1.0));
    cv.line((x0, y1), (x0, y0), black, 1, None);
    cv.line((x0, y0), (x1, y0), black, 1, None);
    let mut d = d0;
    while d <= d1 + 1e-9 {
        let x = px(10f64.powf(d));
        cv.line((x, y0), (x, y0 + 4.0), black, 1, None);
        let label = if d >= 0.0 {
            format!("{:.0}", 10f64.powf(d))
        } else {
            format!("{}", 10f64.powf(d))
        };
        cv.text_mid(&label, x, y0 + 10.0, black);
        d += 1.0;
    }
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        cv.line((x0 - 4.0, py(v)), (x0, py(v)), black, 1, None);
        let label = format!("{:.0}%", 100.0 * v);
        cv.text(&label, x0 - 8.0 - 8.0 * label.len() as f64, py(v) - 4.0, black);
    }
    cv.text_mid("seconds per plan (log)", (x0 + x1) / 2.0, H as f64 - 18.0, black);
    cv.text("success", 4.0, TOP - 16.0, black);
    for (i, s) in series.iter().enumerate() {
        let col = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> = s.points.iter().map(|p| (px(p.seconds), py(p.success))).collect();
        for w in pts.windows(2) {
            cv.line(w[0], w[1], col, 2, None);
        }
        for (p, (x, y)) in s.points.iter().zip(&pts) {
            cv.line((*x, py(p.low)), (*x, py(p.high)), col, 1, None);
            cv.line((x - 4.0, *y), (x + 4.0, *y), col, 3, None);
        }
        let ly = TOP + 16.0 + 20.0 * i as f64;
        cv.legend_entry(&s.label, W as f64 - RIGHT, ly, col);
    }
    (W, H, cv.px)
}

/// Writes the chart to `path` (PNG, whole or not at all).
pub fn write_tradeoff(path: &Path, series: &[Series], title: &str) -> Result<(), String> {
    let (w, h, px) = raster(series, title);
    write_png(path, w, h, &px)
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let (w, h, px) = raster(&series, "two-room fast-lewm");
        assert_eq!(px.len(), w * h * 3);
        for c in &COLOURS[..2] {
            let n = px.chunks_exact(3).filter(|p| p == c).count();
            assert!(n > 50, "colour {c:?} drawn {n} times");
        }
        assert!(!px.chunks_exact(3).any(|p| p == COLOURS[2]), "a third series was drawn");
    }
}
