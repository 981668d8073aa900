//! Axes with ticks at round numbers: linear (steps of 1, 2, 2.5 or 5 times a power of ten) or
//! logarithmic (decades, with 2 and 5 between them when the axis spans few decades). A
//! logarithmic axis is drawn as a linear one over log10 of the data, so one chart type serves
//! both: [`Axis::to`] maps a data value onto the chart, [`Axis::label`] writes a tick.

use std::ops::Range;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};

/// The chart coordinate of an [`Axis`]: linear over its range, with its ticks as the key
/// points (plotters' tick marks and grid lines).
#[derive(Debug, Clone)]
pub struct Ticked {
    range: Range<f64>,
    ticks: Vec<f64>,
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let (a, b) = (self.range.start, self.range.end);
        if b == a {
            return (limit.0 + limit.1) / 2;
        }
        limit.0 + ((v - a) / (b - a) * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.range.clone()
    }
}

/// One axis: its extent in data units and whether it is logarithmic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
}

/// The round step of about `span / n`.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(f64::MIN_POSITIVE);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// The finite values' (min, max), or None.
pub fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((a, b)) => Some((a.min(v), b.max(v))),
        })
}

impl Axis {
    /// A linear axis over [min, max] widened to round ticks (through 0 when `zero`).
    pub fn linear(min: f64, max: f64, zero: bool) -> Axis {
        let (mut lo, mut hi) = (min, max);
        if zero {
            lo = lo.min(0.0);
            hi = hi.max(0.0);
        }
        if hi - lo <= 0.0 {
            let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
            lo -= d;
            hi += d;
        }
        let step = nice_step(hi - lo, 5.0);
        Axis {
            lo: (lo / step + 1e-9).floor() * step,
            hi: (hi / step - 1e-9).ceil() * step,
            log: false,
        }
    }

    /// A logarithmic axis over [min, max] (both > 0), a little wider on each side and at least
    /// a decade wide.
    pub fn log(min: f64, max: f64) -> Axis {
        let (mut a, mut b) = (min.log10(), max.log10());
        if b - a < 1.0 {
            let c = (a + b) / 2.0;
            (a, b) = (c - 0.5, c + 0.5);
        }
        let pad = (b - a) * 0.05;
        Axis {
            lo: 10f64.powf(a - pad),
            hi: 10f64.powf(b + pad),
            log: true,
        }
    }

    /// Logarithmic when every value is positive and they span more than a decade, else linear
    /// from 0: the axis of a loss.
    pub fn for_loss(min: f64, max: f64) -> Axis {
        if min > 0.0 && max / min > 10.0 {
            Axis::log(min, max)
        } else {
            Axis::linear(min, max, true)
        }
    }

    /// A data value on the chart's (linear) coordinate.
    pub fn to(&self, v: f64) -> f64 {
        if self.log { v.max(f64::MIN_POSITIVE).log10() } else { v }
    }

    /// The chart's coordinate range.
    pub fn range(&self) -> Range<f64> {
        self.to(self.lo)..self.to(self.hi)
    }

    /// Tick positions, on the chart's coordinate.
    pub fn ticks(&self) -> Vec<f64> {
        let r = self.range();
        let eps = (r.end - r.start).abs() * 1e-9;
        if !self.log {
            let step = nice_step(self.hi - self.lo, 5.0);
            let first = (self.lo / step - 1e-9).ceil() as i64;
            let last = (self.hi / step + 1e-9).floor() as i64;
            return (first..=last).map(|k| k as f64 * step).collect();
        }
        let (d0, d1) = (r.start.floor() as i64, r.end.ceil() as i64);
        let every = ((d1 - d0) as f64 / 7.0).ceil().max(1.0) as i64;
        let within = |mantissas: &[f64]| -> Vec<f64> {
            (d0..=d1)
                .filter(|d| d.rem_euclid(every) == 0)
                .flat_map(|d| mantissas.iter().map(move |m| (m * 10f64.powi(d as i32)).log10()))
                .filter(|v| *v >= r.start - eps && *v <= r.end + eps)
                .collect()
        };
        // Decades alone, or with 2 and 5 between them when fewer than four decades show.
        let decades = within(&[1.0]);
        if decades.len() >= 4 {
            decades
        } else {
            within(&[1.0, 2.0, 5.0])
        }
    }

    /// The coordinate plotters draws on, with [`Axis::ticks`] as its tick marks.
    pub fn coord(&self) -> Ticked {
        Ticked {
            range: self.range(),
            ticks: self.ticks(),
        }
    }

    /// A tick's label, from its chart coordinate.
    pub fn label(&self, at: f64) -> String {
        if self.log {
            let v = 10f64.powf(at);
            let decade = at.floor() as i32;
            if (-3..=5).contains(&decade) {
                format!("{:.*}", (-decade).max(0) as usize, v)
            } else {
                let m = (v / 10f64.powi(decade)).round();
                if m == 1.0 {
                    format!("1e{decade}")
                } else {
                    format!("{m}e{decade}")
                }
            }
        } else {
            let step = nice_step(self.hi - self.lo, 5.0);
            let mut decimals = (-step.log10().floor()).max(0.0) as usize;
            if (step / 10f64.powf(step.log10().floor()) - 2.5).abs() < 1e-9 {
                decimals += 1;
            }
            let s = format!("{:.*}", decimals, at);
            if s.starts_with('-') && s.trim_start_matches(['-', '0', '.']).is_empty() {
                s[1..].to_string()
            } else {
                s
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_are_round_and_cover_the_data() {
        let a = Axis::linear(0.013, 0.087, true);
        assert_eq!((a.lo, a.hi), (0.0, 0.1));
        let labels: Vec<String> = a.ticks().iter().map(|t| a.label(*t)).collect();
        assert_eq!(labels, ["0.00", "0.02", "0.04", "0.06", "0.08", "0.10"]);
        let b = Axis::linear(0.0, 50.0, false);
        assert_eq!(
            b.ticks().iter().map(|t| b.label(*t)).collect::<Vec<_>>(),
            ["0", "10", "20", "30", "40", "50"]
        );
    }

    #[test]
    fn log_ticks_are_decades_with_twos_and_fives_when_few() {
        let a = Axis::log(0.03, 4.0);
        let labels: Vec<String> = a.ticks().iter().map(|t| a.label(*t)).collect();
        assert_eq!(labels, ["0.05", "0.1", "0.2", "0.5", "1", "2", "5"]);
        let one = Axis::log(0.3, 0.3);
        let labels: Vec<String> = one.ticks().iter().map(|t| one.label(*t)).collect();
        assert_eq!(labels, ["0.1", "0.2", "0.5", "1"]);
        let b = Axis::log(0.006, 0.35);
        let labels: Vec<String> = b.ticks().iter().map(|t| b.label(*t)).collect();
        assert_eq!(labels, ["0.005", "0.01", "0.02", "0.05", "0.1", "0.2"]);
        let wide = Axis::log(1e-6, 1e3);
        let labels: Vec<String> = wide.ticks().iter().map(|t| wide.label(*t)).collect();
        assert_eq!(labels, ["1e-6", "1e-4", "0.01", "1", "100"]);
        assert!(Axis::for_loss(0.01, 2.0).log && !Axis::for_loss(0.5, 2.0).log);
    }
}
