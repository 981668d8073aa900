use serde::{Deserialize, Serialize};

/// Per-dimension z-scoring of primitive actions (docs/model.md §2.2): mean and unbiased std over the
/// rows that hold no NaN, as LeWM computes them. Stored with each run so that planning
/// de-normalises with the statistics the model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Below this a dimension is treated as constant (std 1) instead of dividing by ~0.
const MIN_STD: f64 = 1e-6;

impl ActionStats {
    /// Statistics of `[N, dim]` actions over finite rows; `None` if there are none.
    pub fn from_actions(actions: &[f32], dim: usize) -> Option<ActionStats> {
        let rows = actions.chunks_exact(dim).filter(|r| r.iter().all(|v| v.is_finite()));
        let mut n = 0usize;
        let mut sum = vec![0f64; dim];
        let mut sq = vec![0f64; dim];
        for r in rows.clone() {
            n += 1;
            for (d, v) in r.iter().enumerate() {
                sum[d] += *v as f64;
            }
        }
        if n == 0 {
            return None;
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
        for r in rows {
            for (d, v) in r.iter().enumerate() {
                sq[d] += (*v as f64 - mean[d]).powi(2);
            }
        }
        let std = sq
            .iter()
            .map(|s| if n > 1 { (s / (n - 1) as f64).sqrt() } else { 0.0 })
            .map(|s| if s < MIN_STD { 1.0 } else { s as f32 })
            .collect();
        Some(ActionStats {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std,
        })
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// z-scores one primitive action in place; NaN (an episode's last row) becomes 0.
    pub fn normalise(&self, a: &mut [f32]) {
        for (d, v) in a.iter_mut().enumerate() {
            let z = (*v - self.mean[d]) / self.std[d];
            *v = if z.is_finite() { z } else { 0.0 };
        }
    }

    /// Inverse of [`ActionStats::normalise`]: z-scored to raw env units.
    pub fn denormalise(&self, z: &mut [f32]) {
        for (d, v) in z.iter_mut().enumerate() {
            *v = *v * self.std[d] + self.mean[d];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skips_nan_rows_uses_unbiased_std_and_round_trips() {
        let a = [1.0, 10.0, 3.0, 30.0, f32::NAN, 0.0, 5.0, 20.0];
        let s = ActionStats::from_actions(&a, 2).unwrap();
        assert_eq!(s.mean, vec![3.0, 20.0]);
        assert_eq!(s.std, vec![2.0, 10.0]); // sample std of (1,3,5) and (10,30,20)
        let mut v = [5.0, 0.0];
        s.normalise(&mut v);
        assert_eq!(v, [1.0, -2.0]);
        s.denormalise(&mut v);
        assert_eq!(v, [5.0, 0.0]);
        let mut nan = [f32::NAN, f32::NAN];
        s.normalise(&mut nan);
        assert_eq!(nan, [0.0, 0.0]);
    }

    #[test]
    fn constant_dimension_gets_unit_std_and_empty_is_none() {
        let s = ActionStats::from_actions(&[2.0, 2.0, 2.0], 1).unwrap();
        assert_eq!(s.std, vec![1.0]);
        assert!(ActionStats::from_actions(&[f32::NAN, 1.0], 2).is_none());
    }
}
