//! The marks the figures are made of, each with its legend entry: a series' line with round
//! markers, error bars, dashed and reference lines, and legend-only entries that explain them.

use plotters::prelude::*;

use crate::style::{Chart, Scale, err};

/// Radius of a series' markers, in figure pixels.
const MARKER: f64 = 5.0;
/// Length of a legend entry's sample line, in figure pixels.
const SAMPLE: f64 = 26.0;

/// How a series is drawn.
#[derive(Debug, Clone, Copy)]
pub struct Look {
    pub colour: RGBColor,
    /// Line width in figure pixels.
    pub width: f64,
    /// Line opacity in (0, 1].
    pub opacity: f64,
    /// Round markers at the points.
    pub markers: bool,
}

impl Look {
    /// A 2.5 px line with markers.
    pub fn marked(colour: RGBColor) -> Look {
        Look {
            colour,
            width: 2.5,
            opacity: 1.0,
            markers: true,
        }
    }
    /// A line without markers, `width` px wide.
    pub fn line(colour: RGBColor, width: f64) -> Look {
        Look {
            colour,
            width,
            opacity: 1.0,
            markers: false,
        }
    }
}

/// Draws `pts` (chart coordinates) as `look` says, with a legend entry when `label` is given.
pub fn series<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    s: Scale,
    pts: &[(f64, f64)],
    look: Look,
    label: Option<&str>,
) -> Result<(), String> {
    let line = ShapeStyle {
        color: look.colour.mix(look.opacity),
        filled: false,
        stroke_width: s.px(look.width).max(1),
    };
    let (col, r, markers) = (look.colour, s.px(MARKER), look.markers);
    let anno = chart
        .draw_series(LineSeries::new(pts.iter().copied(), line).point_size(0))
        .map_err(err)?;
    if let Some(label) = label {
        anno.label(label).legend(move |(x, y)| {
            let sample = PathElement::new(vec![(0, 0), (s.i(SAMPLE), 0)], line);
            let dot = Circle::new((s.i(SAMPLE / 2.0), 0), if markers { r } else { 0 }, col.filled());
            EmptyElement::at((x, y)) + sample + dot
        });
    }
    if look.markers {
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, r, col.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// Vertical error bars `(x, low, mid, high)` (chart coordinates) with caps.
pub fn error_bars<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    s: Scale,
    bars: &[(f64, f64, f64, f64)],
    colour: RGBColor,
) -> Result<(), String> {
    chart
        .draw_series(
            bars.iter()
                .map(|&(x, lo, mid, hi)| ErrorBar::new_vertical(x, lo, mid, hi, s.stroke(colour, 1.5), s.px(10.0))),
        )
        .map_err(err)?;
    Ok(())
}

/// A dashed line through `pts` (chart coordinates), with a legend entry when `label` is given
/// (no points: the legend entry alone).
pub fn dashed<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    s: Scale,
    pts: &[(f64, f64)],
    colour: RGBColor,
    label: Option<&str>,
) -> Result<(), String> {
    let style = s.stroke(colour, 1.8);
    let anno = chart
        .draw_series(DashedLineSeries::new(pts.iter().copied(), s.px(9.0), s.px(6.0), style))
        .map_err(err)?;
    if let Some(label) = label {
        anno.label(label).legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (s.i(9.0), 0)], style)
                + PathElement::new(vec![(s.i(15.0), 0), (s.i(SAMPLE), 0)], style)
        });
    }
    Ok(())
}

/// A legend entry only, explaining a mark drawn elsewhere.
pub enum Note {
    /// Error bars (black, with caps).
    ErrorBar,
}

/// Adds `note`'s legend entry.
pub fn note<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    s: Scale,
    note: Note,
    label: &str,
) -> Result<(), String> {
    let style = s.stroke(BLACK, 1.5);
    let anno = chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), u32>>())
        .map_err(err)?
        .label(label);
    match note {
        Note::ErrorBar => anno.legend(move |(x, y)| {
            let (c, h, w) = (s.i(SAMPLE / 2.0), s.i(10.0), s.i(5.0));
            EmptyElement::at((x, y))
                + PathElement::new(vec![(c, -h), (c, h)], style)
                + PathElement::new(vec![(c - w, -h), (c + w, -h)], style)
                + PathElement::new(vec![(c - w, h), (c + w, h)], style)
        }),
    };
    Ok(())
}
