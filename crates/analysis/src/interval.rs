//! Confidence intervals for success rates.

/// The Wilson score interval of `successes` out of `n` at 95% (z = 1.96): unlike the normal
/// approximation it stays inside [0, 1] and is not empty at 0 or n successes.
pub fn wilson(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    const Z: f64 = 1.959963984540054;
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let z2 = Z * Z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_textbook_values() {
        // Wilson (1927) at z = 1.96, as statsmodels' proportion_confint(10, 50, method="wilson"): (0.1124, 0.3304).
        let (lo, hi) = wilson(10, 50);
        assert!((lo - 0.11243).abs() < 1e-4 && (hi - 0.33037).abs() < 1e-4, "{lo} {hi}");
        let (lo, hi) = wilson(0, 50);
        assert!(lo == 0.0 && (hi - 0.07135).abs() < 1e-4, "{hi}");
        let (lo, hi) = wilson(50, 50);
        assert!((lo - 0.92865).abs() < 1e-4 && hi == 1.0, "{lo}");
    }
}
