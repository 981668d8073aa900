//! Medians and spreads of timings: every benchmark quotes medians (the machine is shared and
//! noisy), with the extremes beside them.

/// Median and extremes of a set of timings.
#[derive(Clone, Copy, Debug)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

/// The spread of `values` (at least one).
pub fn spread(values: impl Iterator<Item = f64>) -> Spread {
    let mut v: Vec<f64> = values.collect();
    assert!(!v.is_empty(), "a spread of no timings");
    v.sort_by(f64::total_cmp);
    Spread {
        median: v[v.len() / 2],
        min: v[0],
        max: v[v.len() - 1],
    }
}

/// The median of `values` (the upper one of an even count, as the benchmarks have always
/// quoted).
pub fn median(values: impl IntoIterator<Item = f64>) -> f64 {
    spread(values.into_iter()).median
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_extremes() {
        let s = spread([3.0, 1.0, 2.0, 10.0].into_iter());
        assert_eq!((s.median, s.min, s.max), (3.0, 1.0, 10.0));
        assert_eq!(median([5.0, 1.0, 4.0]), 4.0);
    }
}
