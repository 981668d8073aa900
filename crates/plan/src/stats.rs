//! The statistics a reviewer needs beside a success rate out of 50 episodes: the 95% Wilson
//! score interval of one rate, and the exact McNemar test of two models on the same episodes.

use serde::{Deserialize, Serialize};

/// The standard normal's 97.5% quantile: the z of a two-sided 95% interval.
pub const Z95: f64 = 1.959963984540054;

/// A confidence interval of a proportion, both ends in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub lower: f64,
    pub upper: f64,
}

impl Default for Interval {
    /// Knowing nothing: all of [0, 1] (what a report written before intervals loads with
    /// until `EvalReport::recount` fills it in).
    fn default() -> Self {
        Interval { lower: 0.0, upper: 1.0 }
    }
}

impl std::fmt::Display for Interval {
    /// In percent with one decimal, `[29.4, 55.8]`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{:.1}, {:.1}]", 100.0 * self.lower, 100.0 * self.upper)
    }
}

/// The Wilson score interval of `successes` out of `n` trials at normal quantile `z`
/// ([`Z95`] for 95%). Unlike the normal approximation it stays inside [0, 1] and is not a
/// single point at 0 or `n` successes, which matters at the protocol's 50 episodes.
/// `n = 0` gives all of [0, 1]: no trial says nothing.
pub fn wilson(successes: usize, n: usize, z: f64) -> Interval {
    assert!(successes <= n, "{successes} successes out of {n} trials");
    if n == 0 {
        return Interval::default();
    }
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // The ends are exactly 0 and 1 at 0 and n successes; say so rather than leave rounding.
    Interval {
        lower: if successes == 0 { 0.0 } else { (centre - half).max(0.0) },
        upper: if k == n { 1.0 } else { (centre + half).min(1.0) },
    }
}

/// The 95% Wilson interval.
pub fn wilson95(successes: usize, n: usize) -> Interval {
    wilson(successes, n, Z95)
}

/// The exact McNemar test of two evaluations paired episode by episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McNemar {
    /// Episodes the first succeeded on and the second failed.
    pub b: usize,
    /// Episodes the second succeeded on and the first failed.
    pub c: usize,
    /// Two-sided exact p-value of "both succeed equally often".
    pub p: f64,
}

impl McNemar {
    /// The test on `b` and `c` discordant episodes: under the null each discordant episode is
    /// a fair coin, so p = min(1, 2 P[Binom(b + c, 1/2) <= min(b, c)]), and 1 with none.
    /// Concordant episodes carry no information about the difference and do not enter.
    pub fn exact(b: usize, c: usize) -> Self {
        let n = b + c;
        let p = if n == 0 {
            1.0
        } else {
            (2.0 * binomial_half_cdf(b.min(c), n)).min(1.0)
        };
        McNemar { b, c, p }
    }
}

/// P[Binom(n, 1/2) <= k], summed in log space: 2^-n underflows past n = 1074.
fn binomial_half_cdf(k: usize, n: usize) -> f64 {
    let ln_half_n = -(n as f64) * std::f64::consts::LN_2;
    // ln C(n, i) term by term: C(n, i + 1) = C(n, i) (n - i) / (i + 1).
    let mut ln_choose = 0.0;
    let mut terms = Vec::with_capacity(k + 1);
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        terms.push(ln_choose + ln_half_n);
    }
    // Factor out the largest term so that the sum itself cannot underflow.
    let top = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    top.exp() * terms.iter().map(|t| (t - top).exp()).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    /// Reference values from scipy 1.17.1 (the project's `.cache/torch-venv`):
    /// `scipy.stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")`,
    /// whose z is `scipy.stats.norm.ppf(0.975)` = 1.959963984540054.
    #[test]
    fn wilson_matches_scipy() {
        for (k, n, lower, upper) in [
            (21, 50, 0.2937500335471198, 0.5576655823142176),
            (10, 50, 0.11243750015776106, 0.33037105932225413),
            (7, 20, 0.1811918241010821, 0.5671457233147637),
            (3, 7, 0.1582198552514697, 0.7495416354723428),
            (0, 50, 0.0, 0.07134759913335872),
            (50, 50, 0.9286524008666412, 1.0),
            (0, 1, 0.0, 0.7934506856227626),
            (1, 1, 0.20654931437723745, 1.0),
        ] {
            let i = wilson95(k, n);
            assert!(close(i.lower, lower) && close(i.upper, upper), "{k}/{n}: {i:?}");
        }
        assert_eq!(wilson95(0, 50).lower, 0.0);
        assert_eq!(wilson95(50, 50).upper, 1.0);
        assert_eq!(wilson95(0, 0), Interval { lower: 0.0, upper: 1.0 });
        assert_eq!(wilson95(21, 50).to_string(), "[29.4, 55.8]");
        // A wider z gives a wider interval around the same centre.
        let (narrow, wide) = (wilson(21, 50, 1.0), wilson95(21, 50));
        assert!(wide.lower < narrow.lower && wide.upper > narrow.upper);
    }

    /// Reference p-values from scipy 1.17.1: `scipy.stats.binomtest(min(b, c), b + c, 0.5).pvalue`,
    /// checked against `min(1, 2 * sum(math.comb(b + c, i) for i in range(min(b, c) + 1)) / 2**(b + c))`.
    #[test]
    fn mcnemar_matches_scipy() {
        for (b, c, p) in [
            (5, 0, 0.0625),
            (0, 5, 0.0625),
            (6, 1, 0.125),
            (10, 3, 0.09228515625),
            (3, 10, 0.09228515625),
            (2, 8, 0.109375),
            (40, 25, 0.08168153394154003),
            (12, 12, 1.0),
            (1, 0, 1.0),
            // 2^-1160 underflows f64: the log-space sum must still get it.
            (600, 560, 0.25216568555347174),
        ] {
            let t = McNemar::exact(b, c);
            assert!((t.p - p).abs() <= 1e-10 * p, "b {b} c {c}: {} vs {p}", t.p);
            assert_eq!((t.b, t.c), (b, c));
        }
        // No discordant episode: nothing tells the two apart.
        assert_eq!(McNemar::exact(0, 0).p, 1.0);
    }
}
