//! Least-squares line fits for error-vs-horizon curves.

use serde::Serialize;

/// `y ~ intercept + slope * x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LineFit {
    pub slope: f64,
    pub intercept: f64,
}

/// Ordinary least squares over the points; `None` with fewer than two distinct x.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<LineFit> {
    let n = x.len().min(y.len()) as f64;
    if n < 2.0 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let slope = sxy / sxx;
    Some(LineFit {
        slope,
        intercept: my - slope * mx,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_synthetic_line_and_fits_noise_in_least_squares() {
        let x: Vec<f64> = (1..=10).map(|t| 5.0 * t as f64).collect();
        let y: Vec<f64> = x.iter().map(|t| 0.25 + 0.01 * t).collect();
        let f = fit_line(&x, &y).unwrap();
        assert!((f.slope - 0.01).abs() < 1e-12 && (f.intercept - 0.25).abs() < 1e-12);
        // Symmetric noise around the line leaves the fit on the line.
        let noisy: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(i, v)| v + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let g = fit_line(&x, &noisy).unwrap();
        assert!((g.slope - 0.01).abs() < 2e-3, "{g:?}");
        assert!(fit_line(&[1.0], &[2.0]).is_none());
        assert!(fit_line(&[3.0, 3.0], &[1.0, 2.0]).is_none());
    }
}
