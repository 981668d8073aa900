//! The look every figure shares: the embedded font, the colour-blind-safe palette, the sizes of
//! text and strokes, and the rendering of one drawing into an anti-aliased PNG (drawn at twice
//! the size and averaged down, so lines are smoothed as well as text) or an SVG document.
//!
//! The font is DejaVu Sans 2.37 (`fonts/DejaVuSans.ttf`), vendored from Debian's
//! `fonts-dejavu-core` 2.37-6 package; it is under the Bitstream Vera licence (DejaVu's changes
//! are in the public domain), whose text is `fonts/LICENSE`. It is embedded in the binary and
//! registered with plotters as `sans-serif`, so no system font is ever looked up, and SVG
//! output names the same family.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::axis::{Axis, Ticked};
use crate::canvas::write_png;

/// DejaVu Sans, the one typeface of every figure (see the module doc for its origin and licence).
pub static FONT_TTF: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// The family name the font is registered under (and SVG output names).
pub const FAMILY: &str = "sans-serif";

/// Okabe & Ito's colour-blind-safe palette, in the order series take it (blue, vermilion,
/// bluish green, orange, reddish purple, sky blue, black; their yellow is too pale on white).
pub const PALETTE: [[u8; 3]; 7] = [
    [0, 114, 178],
    [213, 94, 0],
    [0, 158, 115],
    [230, 159, 0],
    [204, 121, 167],
    [86, 180, 233],
    [0, 0, 0],
];

/// Series `i`'s colour (the palette repeats after seven).
pub fn colour(i: usize) -> RGBColor {
    let [r, g, b] = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

/// Light grey of grid lines, and the mid grey of reference lines.
pub const GRID: RGBColor = RGBColor(225, 225, 225);
pub const REFERENCE: RGBColor = RGBColor(110, 110, 110);

/// Registers the embedded font with plotters (once per process); every figure calls it first.
pub fn ensure_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_TTF)
            .map_err(|_| "the embedded DejaVu Sans font does not parse".to_string())
    })
    .clone()
}

/// Lengths of one rendering: the drawing code gives every size in figure pixels and multiplies
/// it by the scale, 2 for the supersampled PNG and 1 for SVG.
#[derive(Debug, Clone, Copy)]
pub struct Scale(pub f64);

impl Scale {
    /// A length in backend pixels.
    pub fn px(self, v: f64) -> u32 {
        (v * self.0).round().max(0.0) as u32
    }
    /// A signed offset in backend pixels.
    pub fn i(self, v: f64) -> i32 {
        (v * self.0).round() as i32
    }
    /// Black text of `size` figure pixels in the embedded font.
    pub fn text(self, size: f64) -> TextStyle<'static> {
        (FAMILY, size * self.0).into_font().color(&BLACK)
    }
    /// A stroke of `colour`, `width` figure pixels wide.
    pub fn stroke(self, colour: RGBColor, width: f64) -> ShapeStyle {
        colour.stroke_width(self.px(width).max(1))
    }
}

/// Text sizes in figure pixels.
pub const TITLE: f64 = 26.0;
pub const AXIS_LABEL: f64 = 22.0;
pub const TICK_LABEL: f64 = 19.0;
pub const LEGEND: f64 = 19.0;

/// Turns a plotters error into the figure's error text.
pub fn err<E: std::fmt::Display>(e: E) -> String {
    format!("drawing failed: {e}")
}

/// Draws a `w` x `h` figure with `draw` at twice the size, averages it down (anti-aliasing every
/// line and glyph) and returns RGB pixels `[h, w, 3]`.
pub fn raster(
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>, Scale) -> Result<(), String>,
) -> Result<Vec<u8>, String> {
    ensure_font()?;
    const S: u32 = 2;
    let (bw, bh) = (w * S, h * S);
    let mut big = vec![255u8; (bw * bh * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut big, (bw, bh)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root, Scale(S as f64))?;
        root.present().map_err(err)?;
    }
    Ok(downsample(&big, bw as usize, bh as usize, S as usize))
}

/// Averages `s` x `s` blocks of an RGB image `[h, w, 3]`.
fn downsample(px: &[u8], w: usize, h: usize, s: usize) -> Vec<u8> {
    let (ow, oh) = (w / s, h / s);
    let mut out = vec![0u8; ow * oh * 3];
    for y in 0..oh {
        for x in 0..ow {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..s {
                    for dx in 0..s {
                        sum += px[((y * s + dy) * w + x * s + dx) * 3 + c] as u32;
                    }
                }
                out[(y * ow + x) * 3 + c] = ((sum + (s * s / 2) as u32) / (s * s) as u32) as u8;
            }
        }
    }
    out
}

/// [`raster`] written to `path` as a PNG, whole or not at all.
pub fn write_figure_png(
    path: &Path,
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>, Scale) -> Result<(), String>,
) -> Result<(), String> {
    let px = raster(w, h, draw).map_err(|e| format!("{}: {e}", path.display()))?;
    write_png(path, w as usize, h as usize, &px)
}

/// The same drawing as an SVG document (text stays text, in the `sans-serif` family).
pub fn svg(
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>, Scale) -> Result<(), String>,
) -> Result<String, String> {
    ensure_font()?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root, Scale(1.0))?;
        root.present().map_err(err)?;
    }
    Ok(out)
}

/// The chart type of every figure: linear coordinates with [`Axis`] ticks (a logarithmic axis
/// is linear over log10 of the data).
pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Ticked, Ticked>>;

/// A chart on `area` with `x` and `y` axes, their descriptions (with units), light grid lines at
/// the ticks and `title` above it (none when empty).
#[allow(clippy::too_many_arguments)]
pub fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    s: Scale,
    title: &str,
    x: &Axis,
    y: &Axis,
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, DB>, String> {
    let mut b = ChartBuilder::on(area);
    b.margin(s.px(14.0))
        .margin_right(s.px(30.0))
        .x_label_area_size(s.px(62.0))
        .y_label_area_size(s.px(96.0));
    if !title.is_empty() {
        b.caption(title, s.text(TITLE));
    }
    let mut c = b.build_cartesian_2d(x.coord(), y.coord()).map_err(err)?;
    c.configure_mesh()
        .bold_line_style(s.stroke(GRID, 1.0))
        .light_line_style(TRANSPARENT)
        .axis_style(s.stroke(BLACK, 1.5))
        .set_all_tick_mark_size(s.px(6.0))
        .x_label_style(s.text(TICK_LABEL))
        .y_label_style(s.text(TICK_LABEL))
        .x_label_formatter(&|v| x.label(*v))
        .y_label_formatter(&|v| y.label(*v))
        .x_desc(x_desc)
        .y_desc(y_desc)
        .axis_desc_style(s.text(AXIS_LABEL))
        .draw()
        .map_err(err)?;
    Ok(c)
}

/// Draws `title` centred at the top of `area` and returns the area below it.
pub fn titled<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: Scale,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, String> {
    let (band, rest) = area.split_vertically(s.px(TITLE + 26.0));
    let style = s.text(TITLE).pos(Pos::new(HPos::Center, VPos::Top));
    band.draw_text(title, &style, (band.dim_in_pixel().0 as i32 / 2, s.i(14.0)))
        .map_err(err)?;
    Ok(rest)
}

/// Writes `legend` entries' box: white, a thin black border, in the given corner.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    s: Scale,
    pos: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(pos)
        .margin(s.px(12.0))
        .legend_area_size(s.px(34.0))
        .background_style(WHITE.mix(0.92))
        .border_style(s.stroke(BLACK, 1.0))
        .label_font(s.text(LEGEND))
        .draw()
        .map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_font_registers_and_the_downsample_averages() {
        ensure_font().unwrap();
        let px = [0, 0, 0, 255, 255, 255, 100, 100, 100, 0, 0, 0];
        // a 2x2 image: (0, 255, 100, 0) per channel averages to 89 (rounded)
        assert_eq!(downsample(&px, 2, 2, 2), vec![89, 89, 89]);
    }
}
