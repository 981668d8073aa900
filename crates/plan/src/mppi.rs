//! MPPI, model-predictive path integral control (Williams et al. 2017) as a plan optimiser:
//! each iteration samples Gaussian perturbations of the current plan with a fixed noise std,
//! and the new plan is the candidates' average weighted by `exp(-(cost - min cost) /
//! temperature)` (a softmax over the lowest `elites` costs, or over all when `elites` is 0).
//! Candidate 0 is the current plan. The std is not adapted (MPPI's noise is a setting, not a
//! belief); the MPC warm start (the previous plan, shifted) is the first plan.
//!
//! The defaults are stable-worldmodel's `MPPISolver` (0.1.1): 300 samples, 30 iterations, the
//! softmax over the 30 lowest costs, temperature 0.5, noise std 1 in z-scored action units.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::cem::lowest;
use crate::optimiser::{Cost, Optimiser, Problem, Solution};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MppiConfig {
    pub samples: usize,
    pub iterations: usize,
    /// Candidates the weighted average runs over (the lowest costs; 0 = all).
    pub elites: usize,
    /// Action blocks per plan (H).
    pub horizon: usize,
    /// Standard deviation of the perturbations, every coordinate.
    pub noise_std: f32,
    /// Softmax temperature, in cost units (lower: closer to the best candidate).
    pub temperature: f32,
}

impl Default for MppiConfig {
    fn default() -> Self {
        MppiConfig {
            samples: 300,
            iterations: 30,
            elites: 30,
            horizon: 5,
            noise_std: 1.0,
            temperature: 0.5,
        }
    }
}

/// Softmax weights of `-(cost - min) / temperature` over `idx` (NaN costs weigh 0).
pub fn weights(costs: &[f32], idx: &[usize], temperature: f32) -> Vec<f64> {
    let finite = |c: f32| if c.is_nan() { f32::INFINITY } else { c };
    let min = idx.iter().map(|&i| finite(costs[i])).fold(f32::INFINITY, f32::min) as f64;
    let w: Vec<f64> = idx
        .iter()
        .map(|&i| (-(finite(costs[i]) as f64 - min) / temperature as f64).exp())
        .collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|v| v / total).collect()
}

impl Optimiser for MppiConfig {
    fn name(&self) -> &'static str {
        "mppi"
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn batch(&self) -> usize {
        self.samples
    }

    fn check(&self) -> Result<(), String> {
        if self.samples == 0 || self.horizon == 0 || self.iterations == 0 {
            return Err(format!(
                "MPPI needs samples, iterations and horizon of at least 1 (got {} samples, {} iterations, horizon {})",
                self.samples, self.iterations, self.horizon
            ));
        }
        if self.elites > self.samples {
            return Err(format!(
                "MPPI averages the {} lowest costs of only {} samples: elites must not exceed samples (0 = all)",
                self.elites, self.samples
            ));
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            return Err(format!(
                "MPPI's temperature is {}: it must be a finite number above 0",
                self.temperature
            ));
        }
        if !(self.noise_std.is_finite() && self.noise_std > 0.0) {
            return Err(format!(
                "MPPI's noise std is {}: it must be a finite number above 0",
                self.noise_std
            ));
        }
        Ok(())
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("plain numbers")
    }

    fn solve(&self, p: &Problem<'_>, cost: &mut dyn Cost) -> Solution {
        let dim = self.horizon * p.block_dim;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut plan = p.start(dim);
        let n = self.samples;
        let k = if self.elites == 0 { n } else { self.elites };
        let mut cands = vec![0f32; n * dim];
        let mut best_cost = Vec::with_capacity(self.iterations);
        for _ in 0..self.iterations {
            for (i, c) in cands.chunks_exact_mut(dim).enumerate() {
                for (v, m) in c.iter_mut().zip(&plan) {
                    let e: f32 = if i == 0 { 0.0 } else { StandardNormal.sample(&mut rng) };
                    *v = m + self.noise_std * e;
                }
            }
            let costs = cost.cost(&cands, n);
            assert_eq!(costs.len(), n, "cost function returned the wrong number of costs");
            let idx = lowest(&costs, k);
            best_cost.push(costs[idx[0]]);
            let w = weights(&costs, &idx, self.temperature);
            let mut next = vec![0f64; dim];
            for (&i, wi) in idx.iter().zip(&w) {
                for (s, v) in next.iter_mut().zip(&cands[i * dim..(i + 1) * dim]) {
                    *s += wi * *v as f64;
                }
            }
            plan = next.into_iter().map(|v| v as f32).collect();
        }
        Solution { plan, best_cost }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{problem, quadratic, two_wells};

    #[test]
    fn weights_are_a_softmax_of_the_lowest_costs() {
        let costs = [3.0, 1.0, f32::NAN, 2.0];
        let w = weights(&costs, &[1, 3, 0, 2], 1.0);
        let e = [1.0, (-1f64).exp(), (-2f64).exp(), 0.0];
        let total: f64 = e.iter().sum();
        for (a, b) in w.iter().zip(e) {
            assert!((a - b / total).abs() < 1e-12, "{w:?}");
        }
    }

    #[test]
    fn finds_a_quadratics_minimum() {
        let target: Vec<f32> = (0..10).map(|i| (i as f32 * 0.37).sin()).collect();
        let cfg = MppiConfig {
            temperature: 0.05,
            noise_std: 0.3,
            ..Default::default()
        };
        let r = cfg.solve(&problem(2, 2, 1), &mut quadratic(&target));
        let err = r
            .plan
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.15, "max error {err}");
    }

    #[test]
    fn finds_the_deeper_of_two_wells() {
        let cfg = MppiConfig {
            horizon: 1,
            ..Default::default()
        };
        for seed in 0..10 {
            let r = cfg.solve(&problem(2, 2, seed), &mut two_wells(2));
            assert!(
                r.plan.iter().all(|v| (v - 1.5).abs() < 0.1),
                "seed {seed}: {:?}",
                r.plan
            );
        }
    }

    #[test]
    fn seeds_are_deterministic_and_warm_start_is_the_first_plan() {
        let target = vec![0.5f32; 10];
        let cfg = MppiConfig {
            iterations: 2,
            ..Default::default()
        };
        let a = cfg.solve(&problem(2, 2, 7), &mut quadratic(&target)).plan;
        assert_eq!(a, cfg.solve(&problem(2, 2, 7), &mut quadratic(&target)).plan);
        assert_ne!(a, cfg.solve(&problem(2, 2, 8), &mut quadratic(&target)).plan);
        let warm = vec![0.25f32; 10];
        let mut first = None;
        cfg.solve(
            &Problem {
                warm: Some(&warm),
                ..problem(2, 2, 7)
            },
            &mut |c: &[f32], n: usize| {
                first.get_or_insert_with(|| c[..10].to_vec());
                quadratic(&target)(c, n)
            },
        );
        assert_eq!(first.unwrap(), warm);
    }

    #[test]
    fn bad_settings_are_one_clear_error() {
        assert!(MppiConfig::default().check().is_ok());
        let with = |set: fn(&mut MppiConfig)| {
            let mut c = MppiConfig::default();
            set(&mut c);
            c
        };
        for (cfg, want) in [
            (with(|c| c.temperature = -1.0), "temperature is -1"),
            (with(|c| c.temperature = 0.0), "temperature is 0"),
            (with(|c| c.samples = 0), "at least 1"),
            (with(|c| c.noise_std = f32::INFINITY), "noise std is inf"),
            (with(|c| c.elites = 301), "301 lowest costs of only 300"),
        ] {
            let e = cfg.check().unwrap_err();
            assert!(e.contains(want) && !e.contains('\n'), "{e}");
        }
    }
}
