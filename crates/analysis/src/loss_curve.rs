//! A training run's loss curve from its `metrics.csv` (crates/train: one `train` row per log
//! step, one `val` row per validation): the total loss on top, the prediction loss and SIGReg
//! below it side by side. Training losses are drawn as a thin line with their running mean over
//! it, validation losses as markers joined by a line; an axis whose values span more than a
//! decade is logarithmic. A 1200 x 900 PNG drawn with plotters in the embedded font.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::axis::{Axis, extent};
use crate::marks::{self, Look};
use crate::style::{self, Scale, colour};

const W: u32 = 1200;
const H: u32 = 900;

/// The columns a loss curve reads, by header name.
const COLUMNS: [&str; 5] = ["step", "split", "loss", "pred_loss", "sigreg"];

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsRow {
    /// Optimizer steps done.
    pub step: u64,
    /// A validation row (else a training log row).
    pub val: bool,
    /// The total loss: prediction loss + λ SIGReg.
    pub loss: f64,
    /// The latent prediction loss (MSE).
    pub pred_loss: f64,
    /// The SIGReg statistic.
    pub sigreg: f64,
}

/// Parses `metrics.csv` text; an empty file, a header without the needed columns, a short row,
/// a field that is not a number and a NaN or infinite loss are errors naming the line.
pub fn parse_metrics(text: &str) -> Result<Vec<MetricsRow>, String> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or("metrics.csv is empty (no header)")?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut at = [0usize; 5];
    for (k, col) in COLUMNS.iter().enumerate() {
        at[k] = names
            .iter()
            .position(|n| n == col)
            .ok_or_else(|| format!("metrics.csv: the header has no column '{col}' (header: {header})"))?;
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() < names.len() {
            return Err(format!(
                "metrics.csv line {n}: {} fields, the header has {}",
                f.len(),
                names.len()
            ));
        }
        let step = f[at[0]]
            .parse::<u64>()
            .map_err(|_| format!("metrics.csv line {n}: step '{}' is not a whole number", f[at[0]]))?;
        let val = match f[at[1]] {
            "train" => false,
            "val" => true,
            other => {
                return Err(format!(
                    "metrics.csv line {n}: split '{other}' is neither train nor val"
                ));
            }
        };
        let mut v = [0f64; 3];
        for (k, slot) in v.iter_mut().enumerate() {
            let (col, text) = (COLUMNS[k + 2], f[at[k + 2]]);
            let x: f64 = text
                .parse()
                .map_err(|_| format!("metrics.csv line {n}: {col} '{text}' is not a number"))?;
            if !x.is_finite() {
                return Err(format!("metrics.csv line {n}: {col} is {x} (the run diverged?)"));
            }
            *slot = x;
        }
        rows.push(MetricsRow {
            step,
            val,
            loss: v[0],
            pred_loss: v[1],
            sigreg: v[2],
        });
    }
    if rows.is_empty() {
        return Err("metrics.csv has a header but no rows".into());
    }
    Ok(rows)
}

/// The trailing running mean of `pts`' y over `window` points.
fn running_mean(pts: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let mut sum = 0.0;
    pts.iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            sum += y;
            if i >= window {
                sum -= pts[i - window].1;
            }
            (x, sum / (i + 1).min(window) as f64)
        })
        .collect()
}

/// One panel: the training values (thin, and their running mean) and the validation values.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: Scale,
    title: &str,
    x: &Axis,
    y_desc: &str,
    train: &[(f64, f64)],
    val: &[(f64, f64)],
) -> Result<(), String> {
    let (lo, hi) = extent(train.iter().chain(val).map(|p| p.1)).unwrap_or((0.0, 1.0));
    let y = Axis::for_loss(lo, hi);
    let desc = if y.log {
        format!("{y_desc} (log scale)")
    } else {
        y_desc.to_string()
    };
    let mut chart = style::chart(area, s, title, x, &y, "training step", &desc)?;
    let on = |p: &[(f64, f64)]| p.iter().map(|&(a, b)| (a, y.to(b))).collect::<Vec<_>>();
    let window = (train.len() / 25).clamp(1, 50);
    let raw = Look {
        opacity: if window > 1 { 0.35 } else { 1.0 },
        markers: train.len() == 1,
        ..Look::line(colour(0), 1.2)
    };
    marks::series(&mut chart, s, &on(train), raw, Some("train"))?;
    if window > 1 {
        let mean = running_mean(train, window);
        marks::series(
            &mut chart,
            s,
            &on(&mean),
            Look::line(colour(0), 2.5),
            Some(&format!("train, running mean of {window} logs")),
        )?;
    }
    if !val.is_empty() {
        marks::series(&mut chart, s, &on(val), Look::marked(colour(1)), Some("validation"))?;
    }
    style::legend(&mut chart, s, SeriesLabelPosition::UpperRight)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: Scale,
    rows: &[MetricsRow],
    title: &str,
) -> Result<(), String> {
    let body = style::titled(root, s, title)?;
    let (top, bottom) = body.split_vertically(s.px(470.0));
    let halves = bottom.split_evenly((1, 2));
    let step_max = rows.iter().map(|r| r.step).max().unwrap_or(1) as f64;
    let x = Axis::linear(0.0, step_max, true);
    let pick = |val: bool, f: Column| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.val == val)
            .map(|r| (r.step as f64, f(r)))
            .collect()
    };
    let panels: [(&DrawingArea<DB, Shift>, &str, &str, Column); 3] = [
        (&top, "total loss", "loss", |r| r.loss),
        (&halves[0], "prediction loss", "latent MSE", |r| r.pred_loss),
        (&halves[1], "SIGReg", "SIGReg statistic", |r| r.sigreg),
    ];
    for (area, name, y_desc, f) in panels {
        panel(area, s, name, &x, y_desc, &pick(false, f), &pick(true, f))?;
    }
    Ok(())
}

/// Reads one loss column of a metrics row.
type Column = fn(&MetricsRow) -> f64;

/// Writes the loss curve of `metrics_csv_text` (a run's `metrics.csv`) to `path` as a 1200 x 900
/// PNG, whole or not at all. Bad input (see [`parse_metrics`]) is an error naming the problem.
pub fn write_loss_curve(path: &Path, metrics_csv_text: &str, title: &str) -> Result<(), String> {
    let rows = parse_metrics(metrics_csv_text).map_err(|e| format!("{}: {e}", path.display()))?;
    style::write_figure_png(path, W, H, |root, s| draw(root, s, &rows, title))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "step,epoch,split,loss,pred_loss,sigreg,lr,grad_norm,samples_per_s";

    #[test]
    fn parses_train_and_val_rows_and_names_what_is_wrong() {
        let text = format!("{HEADER}\n1,0,train,0.3,0.2,0.7,0e0,8.6,14.4\n1,0,val,0.15,0.07,0.85,,,\n");
        let rows = parse_metrics(&text).unwrap();
        assert_eq!(rows.len(), 2);
        assert!(!rows[0].val && rows[1].val && rows[1].pred_loss == 0.07);
        let bad = |t: &str, want: &str| {
            let e = parse_metrics(t).unwrap_err();
            assert!(e.contains(want), "{e:?} lacks {want:?}");
        };
        bad("", "empty");
        bad(&format!("{HEADER}\n"), "no rows");
        bad("step,epoch,split,total\n1,0,train,0.3\n", "no column 'loss'");
        bad(
            &format!("{HEADER}\n1,0,train,NaN,0.2,0.7,0,1,1\n"),
            "line 2: loss is NaN",
        );
        bad(&format!("{HEADER}\n1,0,train,0.3,inf,0.7,0,1,1\n"), "pred_loss is inf");
        bad(&format!("{HEADER}\n1,0,test,0.3,0.2,0.7,0,1,1\n"), "split 'test'");
        bad(&format!("{HEADER}\n1,0,train,0.3\n"), "4 fields");
        bad(&format!("{HEADER}\nx,0,train,0.3,0.2,0.7,0,1,1\n"), "step 'x'");
    }

    #[test]
    fn the_running_mean_trails_over_its_window() {
        let pts = [(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)];
        assert_eq!(running_mean(&pts, 2), vec![(0.0, 1.0), (1.0, 2.0), (2.0, 4.0)]);
    }
}
