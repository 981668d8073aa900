//! Error-vs-horizon charts as SVG and PNG, with no system fonts needed: SVG carries its text
//! as text, PNG draws it with an embedded 8x8 bitmap font. Both show every curve with its
//! spread (error bars) and its least-squares line (dashed), axis labels and a legend.

use std::path::Path;

use crate::canvas::{COLOURS, Canvas, write_png};
use crate::openloop::Curve;

const W: usize = 720;
const H: usize = 440;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 190.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

/// Data-to-pixel mapping of the plot area.
struct Frame {
    x_max: f64,
    y_max: f64,
}

impl Frame {
    fn of(curves: &[Curve]) -> Frame {
        let x_max = curves
            .iter()
            .flat_map(|c| c.t.iter())
            .copied()
            .max()
            .unwrap_or(50)
            .max(1) as f64;
        let y_max = curves
            .iter()
            .flat_map(|c| c.mean.iter().zip(&c.std).map(|(m, s)| m + s))
            .fold(0.0, f64::max)
            .max(1e-9)
            * 1.1;
        Frame { x_max, y_max }
    }
    fn px(&self, x: f64) -> f64 {
        LEFT + x / self.x_max * (W as f64 - LEFT - RIGHT)
    }
    fn py(&self, y: f64) -> f64 {
        H as f64 - BOTTOM - y / self.y_max * (H as f64 - TOP - BOTTOM)
    }
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn ticks(max: f64) -> Vec<f64> {
    (0..=5).map(|i| max * i as f64 / 5.0).collect()
}

/// The chart as an SVG document.
pub fn svg(curves: &[Curve], title: &str) -> String {
    let f = Frame::of(curves);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    s += &format!(
        "<text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"15\">{title}</text>\n",
        W / 2
    );
    let (x0, y0, x1, y1) = (f.px(0.0), f.py(0.0), f.px(f.x_max), f.py(f.y_max));
    s += &format!("<path d=\"M{x0},{y1} L{x0},{y0} L{x1},{y0}\" stroke=\"black\" fill=\"none\"/>\n");
    for t in ticks(f.x_max) {
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{t:.0}</text>\n",
            f.px(t),
            y0 + 18.0
        );
    }
    for v in ticks(f.y_max) {
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{v:.3}</text>\n",
            x0 - 6.0,
            f.py(v) + 4.0
        );
    }
    s += &format!(
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">env steps after the start (t)</text>\n",
        (x0 + x1) / 2.0,
        H - 10
    );
    s += &format!(
        "<text x=\"16\" y=\"{}\" transform=\"rotate(-90 16 {})\" text-anchor=\"middle\">latent MSE vs encoded truth</text>\n",
        (y0 + y1) / 2.0,
        (y0 + y1) / 2.0
    );
    for (i, c) in curves.iter().enumerate() {
        let col = hex(COLOURS[i % COLOURS.len()]);
        let pts: Vec<String> =
            c.t.iter()
                .zip(&c.mean)
                .map(|(t, m)| format!("{:.1},{:.1}", f.px(*t as f64), f.py(*m)))
                .collect();
        s += &format!(
            "<polyline points=\"{}\" stroke=\"{col}\" stroke-width=\"2\" fill=\"none\"/>\n",
            pts.join(" ")
        );
        let shift = 3.0 * (i as f64 - (curves.len() as f64 - 1.0) / 2.0);
        for ((t, m), sd) in c.t.iter().zip(&c.mean).zip(&c.std) {
            let x = f.px(*t as f64) + shift;
            s += &format!(
                "<circle cx=\"{x:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{col}\"/>\n",
                f.py(*m)
            );
            s += &format!(
                "<line x1=\"{x:.1}\" y1=\"{:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"{col}\" stroke-opacity=\"0.5\"/>\n",
                f.py((m - sd).max(0.0)),
                f.py(m + sd)
            );
        }
        if let Some(fit) = c.fit {
            let ya = (fit.intercept).clamp(0.0, f.y_max);
            let yb = (fit.intercept + fit.slope * f.x_max).clamp(0.0, f.y_max);
            s += &format!(
                "<line x1=\"{x0}\" y1=\"{:.1}\" x2=\"{x1}\" y2=\"{:.1}\" stroke=\"{col}\" stroke-dasharray=\"6,4\"/>\n",
                f.py(ya),
                f.py(yb)
            );
        }
        let ly = TOP + 20.0 + 36.0 * i as f64;
        s += &format!(
            "<rect x=\"{}\" y=\"{}\" width=\"14\" height=\"4\" fill=\"{col}\"/>\n",
            W as f64 - RIGHT + 14.0,
            ly - 4.0
        );
        s += &format!(
            "<text x=\"{}\" y=\"{ly}\">{}</text>\n",
            W as f64 - RIGHT + 34.0,
            c.label
        );
        if let Some(fit) = c.fit {
            s += &format!(
                "<text x=\"{}\" y=\"{}\" font-size=\"10\">slope {:.2e}</text>\n",
                W as f64 - RIGHT + 34.0,
                ly + 14.0,
                fit.slope
            );
        }
    }
    s + "</svg>\n"
}

/// The chart as RGB pixels, `[H, W, 3]`.
pub fn raster(curves: &[Curve], title: &str) -> (usize, usize, Vec<u8>) {
    let f = Frame::of(curves);
    let mut cv = Canvas::new(W, H);
    let black = [0, 0, 0];
    cv.text_mid(title, W as f64 / 2.0, 12.0, black);
    let (x0, y0, x1, y1) = (f.px(0.0), f.py(0.0), f.px(f.x_max), f.py(f.y_max));
    cv.line((x0, y1), (x0, y0), black, 1, None);
    cv.line((x0, y0), (x1, y0), black, 1, None);
    for t in ticks(f.x_max) {
        cv.line((f.px(t), y0), (f.px(t), y0 + 4.0), black, 1, None);
        cv.text_mid(&format!("{t:.0}"), f.px(t), y0 + 10.0, black);
    }
    for v in ticks(f.y_max) {
        cv.line((x0 - 4.0, f.py(v)), (x0, f.py(v)), black, 1, None);
        let label = format!("{v:.3}");
        cv.text(&label, x0 - 8.0 - 8.0 * label.len() as f64, f.py(v) - 4.0, black);
    }
    cv.text_mid("env steps after the start (t)", (x0 + x1) / 2.0, H as f64 - 18.0, black);
    cv.text("latent MSE", 4.0, TOP - 16.0, black);
    for (i, c) in curves.iter().enumerate() {
        let col = COLOURS[i % COLOURS.len()];
        let pts: Vec<(f64, f64)> =
            c.t.iter()
                .zip(&c.mean)
                .map(|(t, m)| (f.px(*t as f64), f.py(*m)))
                .collect();
        for w in pts.windows(2) {
            cv.line(w[0], w[1], col, 2, None);
        }
        let shift = 3.0 * (i as f64 - (curves.len() as f64 - 1.0) / 2.0);
        for ((t, m), sd) in c.t.iter().zip(&c.mean).zip(&c.std) {
            let x = f.px(*t as f64) + shift;
            cv.line((x, f.py((m - sd).max(0.0))), (x, f.py(m + sd)), col, 1, None);
            cv.line((x - 3.0, f.py(*m)), (x + 3.0, f.py(*m)), col, 3, None);
        }
        if let Some(fit) = c.fit {
            let ya = fit.intercept.clamp(0.0, f.y_max);
            let yb = (fit.intercept + fit.slope * f.x_max).clamp(0.0, f.y_max);
            cv.line((x0, f.py(ya)), (x1, f.py(yb)), col, 1, Some((6.0, 4.0)));
        }
        let ly = TOP + 16.0 + 36.0 * i as f64;
        cv.legend_entry(&c.label, W as f64 - RIGHT, ly, col);
        if let Some(fit) = c.fit {
            cv.text(
                &format!("slope {:.2e}", fit.slope),
                W as f64 - RIGHT + 34.0,
                ly + 8.0,
                black,
            );
        }
    }
    (W, H, cv.px)
}

/// Writes `path.svg` and `path.png`, each whole or not at all (fastlewm-files).
pub fn write_chart(path: &Path, curves: &[Curve], title: &str) -> Result<(), String> {
    let svg_path = path.with_extension("svg");
    fastlewm_files::write_file(&svg_path, svg(curves, title).as_bytes())
        .map_err(|e| format!("{}: {e}", svg_path.display()))?;
    let (w, h, px) = raster(curves, title);
    write_png(&path.with_extension("png"), w, h, &px)
}
