//! iCEM, the improved cross-entropy method of Pinneri et al. (CoRL 2020, "Sample-efficient
//! Cross-Entropy Method for Real-time Planning"): CEM with
//! - coloured sampling noise: power spectrum ~ 1/f^beta along the plan's time axis (one
//!   primitive action per step, `horizon * frameskip` steps; beta 0 is CEM's white noise), so
//!   candidates are smooth action sequences rather than jitter;
//! - a share of the previous iteration's elites kept in the next population (their costs are
//!   kept too: the world model's cost is deterministic, so they are not evaluated again);
//! - population decay: iteration i samples `max(samples * decay^-i, 2 * elites)` candidates;
//! - momentum on the mean and std (`alpha * old + (1 - alpha) * elite`);
//! - the best candidate seen is the plan (Pinneri's choice; `return_mean` gives the mean);
//! - the mean added as a candidate in the last iteration;
//! - the MPC warm start: the previous plan, shifted by what was executed, is the first mean.
//!
//! stable-worldmodel's `ICEMSolver` (0.1.1) differs: it colours noise over action blocks, keeps
//! 5 elites re-evaluated, samples a fixed population and returns the mean; docs/planners.md.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::cem::{elite_stats, lowest};
use crate::optimiser::{Cost, Optimiser, Problem, Solution};

/// iCEM's budget and shape; the defaults are Pinneri et al.'s, with CEM's population.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IcemConfig {
    /// Candidates in the first iteration.
    pub samples: usize,
    pub iterations: usize,
    pub elites: usize,
    /// Action blocks per plan (H).
    pub horizon: usize,
    /// Initial standard deviation of every coordinate.
    pub init_std: f32,
    /// Exponent of the noise's power spectrum, 1/f^beta (0: white).
    pub noise_exponent: f32,
    /// Share of an iteration's elites kept in the next population.
    pub keep_elites: f32,
    /// Population decay factor per iteration (>= 1; 1 keeps the population).
    pub decay: f32,
    /// Weight of the old mean and std in each update.
    pub momentum: f32,
    /// Plan = the final mean instead of the best candidate seen.
    pub return_mean: bool,
}

impl Default for IcemConfig {
    fn default() -> Self {
        IcemConfig {
            samples: 300,
            iterations: 10,
            elites: 30,
            horizon: 5,
            init_std: 1.0,
            noise_exponent: 2.0,
            keep_elites: 0.3,
            decay: 1.25,
            momentum: 0.1,
            return_mean: false,
        }
    }
}

impl IcemConfig {
    /// Candidates sampled in iteration `i` (population decay, never below 2 x elites).
    pub fn population(&self, i: usize) -> usize {
        let n = (self.samples as f64 * (self.decay as f64).powi(-(i as i32))).round() as usize;
        n.max(2 * self.elites)
    }

    /// Elites carried into the next iteration.
    fn kept(&self) -> usize {
        ((self.keep_elites as f64 * self.elites as f64).round() as usize).min(self.elites)
    }

    /// Candidates evaluated by one solve (what a budget comparison counts).
    pub fn evaluations(&self) -> usize {
        (0..self.iterations).map(|i| self.population(i)).sum::<usize>() + usize::from(self.iterations > 0)
    }
}

/// Gaussian noise with power spectrum ~ 1/f^beta over `steps` time steps, unit variance per
/// step: white noise shaped in the frequency domain (a real DFT of `steps` points, the zero
/// frequency given the lowest frequency's amplitude), as the `colorednoise` package does.
pub struct ColouredNoise {
    steps: usize,
    /// Amplitude per frequency 0..=steps/2.
    scale: Vec<f64>,
    /// Frequencies without a conjugate partner (0, and steps/2 for even steps): real, once.
    edge: Vec<bool>,
    /// 1 / the standard deviation a step would have unnormalised.
    norm: f64,
}

impl ColouredNoise {
    pub fn new(steps: usize, beta: f32) -> Self {
        let half = steps / 2;
        let mut scale: Vec<f64> = (0..=half)
            .map(|k| {
                let f = k.max(1) as f64 / steps as f64;
                f.powf(-beta as f64 / 2.0)
            })
            .collect();
        if steps == 1 {
            scale = vec![1.0];
        }
        let edge: Vec<bool> = (0..scale.len())
            .map(|k| k == 0 || (steps.is_multiple_of(2) && k == half))
            .collect();
        // Var of one step: the edge terms count once, the others twice in amplitude
        // (conjugate pairs), each with a real and an imaginary N(0, 1) part.
        let var: f64 = scale
            .iter()
            .zip(&edge)
            .map(|(s, e)| if *e { s * s } else { 4.0 * s * s })
            .sum::<f64>()
            / (steps * steps) as f64;
        ColouredNoise {
            steps,
            scale,
            edge,
            norm: 1.0 / var.sqrt(),
        }
    }

    /// One sequence of `steps` values.
    pub fn sample(&self, rng: &mut ChaCha8Rng, out: &mut [f32]) {
        let t_n = self.steps;
        let mut coef = Vec::with_capacity(self.scale.len());
        for (s, edge) in self.scale.iter().zip(&self.edge) {
            let re: f64 = StandardNormal.sample(rng);
            let im: f64 = if *edge { 0.0 } else { StandardNormal.sample(rng) };
            coef.push((re * s, im * s));
        }
        for (t, o) in out.iter_mut().enumerate().take(t_n) {
            let mut x = 0.0;
            for (k, ((re, im), edge)) in coef.iter().zip(&self.edge).enumerate() {
                let w = 2.0 * std::f64::consts::PI * (k * t) as f64 / t_n as f64;
                let term = re * w.cos() - im * w.sin();
                x += if *edge { term } else { 2.0 * term };
            }
            *o = (x / t_n as f64 * self.norm) as f32;
        }
    }
}

impl Optimiser for IcemConfig {
    fn name(&self) -> &'static str {
        "icem"
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn batch(&self) -> usize {
        self.population(0)
    }

    fn check(&self) -> Result<(), String> {
        if self.samples == 0 || self.elites == 0 || self.horizon == 0 || self.iterations == 0 {
            return Err(format!(
                "iCEM needs samples, elites, iterations and horizon of at least 1 (got {} samples, {} elites, {} iterations, horizon {})",
                self.samples, self.elites, self.iterations, self.horizon
            ));
        }
        if self.elites > self.samples {
            return Err(format!(
                "iCEM keeps {} elites of only {} samples: elites must not exceed samples",
                self.elites, self.samples
            ));
        }
        let in_range = |v: f32, hi: f32| v.is_finite() && (0.0..=hi).contains(&v);
        if !(self.init_std.is_finite() && self.init_std > 0.0) {
            return Err(format!(
                "iCEM's init std is {}: it must be a finite number above 0",
                self.init_std
            ));
        }
        if !in_range(self.noise_exponent, 8.0) {
            return Err(format!(
                "iCEM's noise exponent is {}: it must be in [0, 8]",
                self.noise_exponent
            ));
        }
        if !in_range(self.keep_elites, 1.0) {
            return Err(format!(
                "iCEM's elite share kept is {}: it must be in [0, 1]",
                self.keep_elites
            ));
        }
        if !(in_range(self.momentum, 1.0) && self.momentum < 1.0) {
            return Err(format!("iCEM's momentum is {}: it must be in [0, 1)", self.momentum));
        }
        if !(self.decay.is_finite() && self.decay >= 1.0) {
            return Err(format!(
                "iCEM's population decay is {}: it must be a finite number >= 1",
                self.decay
            ));
        }
        Ok(())
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("plain numbers")
    }

    fn solve(&self, p: &Problem<'_>, cost: &mut dyn Cost) -> Solution {
        let dim = self.horizon * p.block_dim;
        let a = p.action_dim.max(1);
        let steps = dim / a;
        let noise = ColouredNoise::new(steps, self.noise_exponent);
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut mean = p.start(dim);
        let mut std = vec![self.init_std; dim];
        let (mut best, mut best_cost_seen) = (mean.clone(), f32::INFINITY);
        let mut kept: Vec<(Vec<f32>, f32)> = Vec::new();
        let mut best_cost = Vec::with_capacity(self.iterations);
        let mut seq = vec![0f32; steps];
        for it in 0..self.iterations {
            let last = it + 1 == self.iterations;
            let n = self.population(it) + usize::from(last);
            let mut cands = vec![0f32; n * dim];
            for (i, c) in cands.chunks_exact_mut(dim).enumerate() {
                if last && i == n - 1 {
                    c.copy_from_slice(&mean);
                    continue;
                }
                // One coloured sequence per action coordinate, over the plan's time steps.
                for j in 0..a {
                    noise.sample(&mut rng, &mut seq);
                    for (t, e) in seq.iter().enumerate() {
                        let q = t * a + j;
                        c[q] = mean[q] + std[q] * e;
                    }
                }
            }
            let mut costs = cost.cost(&cands, n);
            assert_eq!(costs.len(), n, "cost function returned the wrong number of costs");
            for (c, v) in &kept {
                cands.extend_from_slice(c);
                costs.push(*v);
            }
            let elite = lowest(&costs, self.elites.min(costs.len()));
            best_cost.push(costs[elite[0]]);
            if costs[elite[0]] < best_cost_seen {
                best_cost_seen = costs[elite[0]];
                best.copy_from_slice(&cands[elite[0] * dim..(elite[0] + 1) * dim]);
            }
            let (em, es) = elite_stats(&cands, dim, &elite);
            let m = self.momentum;
            for q in 0..dim {
                mean[q] = m * mean[q] + (1.0 - m) * em[q];
                std[q] = m * std[q] + (1.0 - m) * es[q];
            }
            kept = elite
                .iter()
                .take(self.kept())
                .map(|&e| (cands[e * dim..(e + 1) * dim].to_vec(), costs[e]))
                .collect();
        }
        Solution {
            plan: if self.return_mean { mean } else { best },
            best_cost,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{problem, quadratic, two_wells};

    #[test]
    fn coloured_noise_has_unit_variance_and_the_asked_smoothness() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (beta, want_corr) in [(0.0f32, (-0.1, 0.1)), (2.0, (0.7, 1.0))] {
            let noise = ColouredNoise::new(25, beta);
            let (mut sq, mut lag, mut n) = (0.0f64, 0.0f64, 0usize);
            let mut seq = vec![0f32; 25];
            for _ in 0..4000 {
                noise.sample(&mut rng, &mut seq);
                sq += seq.iter().map(|v| (*v as f64).powi(2)).sum::<f64>();
                lag += seq.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>();
                n += 1;
            }
            let var = sq / (n * 25) as f64;
            let corr = lag / (n * 24) as f64 / var;
            assert!((var - 1.0).abs() < 0.05, "beta {beta}: variance {var}");
            assert!(
                corr > want_corr.0 && corr < want_corr.1,
                "beta {beta}: lag-1 correlation {corr}"
            );
        }
    }

    #[test]
    fn population_decays_to_twice_the_elites() {
        let c = IcemConfig::default();
        assert_eq!((c.population(0), c.population(1), c.population(2)), (300, 240, 192));
        assert_eq!(c.population(9), 60);
        assert_eq!(c.evaluations(), (0..10).map(|i| c.population(i)).sum::<usize>() + 1);
    }

    #[test]
    fn finds_a_quadratics_minimum() {
        let target: Vec<f32> = (0..10).map(|i| (i as f32 * 0.37).sin() * 1.5).collect();
        let r = IcemConfig::default().solve(&problem(2, 2, 1), &mut quadratic(&target));
        let err = r
            .plan
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        // The plan is the best sample, as precise as the last iteration's std allows.
        assert!(err < 0.15, "max error {err}");
        assert!(
            r.best_cost.windows(2).all(|w| w[1] <= w[0]),
            "kept elites: the best never worsens"
        );
    }

    #[test]
    fn finds_the_deeper_of_two_wells() {
        let cfg = IcemConfig {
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
    fn warm_start_is_the_first_mean_and_seeds_are_deterministic() {
        let target = vec![0.5f32; 10];
        let cfg = IcemConfig {
            iterations: 2,
            ..Default::default()
        };
        let warm = vec![0.25f32; 10];
        let mut first_mean = None;
        cfg.solve(
            &Problem {
                warm: Some(&warm),
                ..problem(2, 1, 7)
            },
            &mut |c: &[f32], n: usize| {
                // The last iteration's final candidate is the mean; the first iteration's
                // candidates are centred on the warm start.
                first_mean.get_or_insert_with(|| {
                    let mut m = vec![0f32; 10];
                    for row in c.chunks_exact(10) {
                        m.iter_mut().zip(row).for_each(|(a, b)| *a += b / n as f32);
                    }
                    m
                });
                quadratic(&target)(c, n)
            },
        );
        let m = first_mean.unwrap();
        assert!(m.iter().all(|v| (v - 0.25).abs() < 0.2), "{m:?}");
        let a = cfg.solve(&problem(2, 1, 7), &mut quadratic(&target)).plan;
        let b = cfg.solve(&problem(2, 1, 7), &mut quadratic(&target)).plan;
        let c = cfg.solve(&problem(2, 1, 8), &mut quadratic(&target)).plan;
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn bad_settings_are_one_clear_error() {
        assert!(IcemConfig::default().check().is_ok());
        let with = |set: fn(&mut IcemConfig)| {
            let mut c = IcemConfig::default();
            set(&mut c);
            c
        };
        for (cfg, want) in [
            (with(|c| c.samples = 0), "at least 1"),
            (with(|c| c.elites = 301), "301 elites of only 300"),
            (with(|c| c.decay = 0.5), "decay is 0.5"),
            (with(|c| c.noise_exponent = f32::NAN), "noise exponent is NaN"),
            (with(|c| c.keep_elites = 1.5), "elite share kept is 1.5"),
            (with(|c| c.init_std = 0.0), "init std is 0"),
        ] {
            let e = cfg.check().unwrap_err();
            assert!(e.contains(want) && !e.contains('\n'), "{e}");
        }
    }
}
