//! Gradient planning: Adam on the z-scored action blocks, descending the terminal cost through
//! the differentiable world model (burn's autodiff; for Fast-LeWM one forward and one backward
//! per step for every start at once). Several starts run side by side as one batch: start 0 at
//! the warm start (or 0), the others drawn around it with std `init_std`. With a positive
//! `cem_iterations` it is a hybrid: that many iterations of LeWM's CEM first, whose mean is
//! start 0 and whose final std spreads the other starts. Actions stay in range by projection: after every step
//! each value is clamped to +-`clip` z-scored units (the data's actions lie within about +-3).
//! The plan is the lowest-cost candidate seen.
//!
//! It descends the terminal cost only: self-consistency (`--beta`) is refused with it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::cem::{self, CemConfig, lowest};
use crate::optimiser::{Cost, Optimiser, Problem, Solution};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GradConfig {
    /// Plans descended side by side (one batch).
    pub starts: usize,
    /// Adam steps.
    pub steps: usize,
    /// Adam's step size, in z-scored action units.
    pub lr: f32,
    /// Action blocks per plan (H).
    pub horizon: usize,
    /// Spread of the random starts around start 0.
    pub init_std: f32,
    /// Each value is kept within +-clip (z-scored).
    pub clip: f32,
    /// CEM iterations before the descent (0: gradient only), with `cem_samples` candidates and
    /// `cem_elites` elites.
    pub cem_iterations: usize,
    pub cem_samples: usize,
    pub cem_elites: usize,
}

impl Default for GradConfig {
    fn default() -> Self {
        GradConfig {
            starts: 16,
            steps: 30,
            lr: 0.1,
            horizon: 5,
            init_std: 1.0,
            clip: 3.0,
            cem_iterations: 0,
            cem_samples: 300,
            cem_elites: 30,
        }
    }
}

/// Adam (Kingma & Ba) with PyTorch's defaults besides the step size: betas 0.9 / 0.999, eps 1e-8.
struct Adam {
    lr: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    fn new(lr: f32, n: usize) -> Self {
        Adam {
            lr,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    fn step(&mut self, x: &mut [f32], g: &[f32]) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        self.t += 1;
        let (c1, c2) = (1.0 - B1.powi(self.t), 1.0 - B2.powi(self.t));
        for (((x, g), m), v) in x.iter_mut().zip(g).zip(&mut self.m).zip(&mut self.v) {
            *m = B1 * *m + (1.0 - B1) * g;
            *v = B2 * *v + (1.0 - B2) * g * g;
            *x -= self.lr * (*m / c1) / ((*v / c2).sqrt() + 1e-8);
        }
    }
}

impl Optimiser for GradConfig {
    fn name(&self) -> &'static str {
        "grad"
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn batch(&self) -> usize {
        if self.cem_iterations > 0 {
            self.starts.max(self.cem_samples)
        } else {
            self.starts
        }
    }

    fn needs_gradients(&self) -> bool {
        true
    }

    fn check(&self) -> Result<(), String> {
        if self.starts == 0 || self.steps == 0 || self.horizon == 0 {
            return Err(format!(
                "gradient planning needs starts, steps and horizon of at least 1 (got {} starts, {} steps, horizon {})",
                self.starts, self.steps, self.horizon
            ));
        }
        for (name, v) in [("step size", self.lr), ("clip", self.clip)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "gradient planning's {name} is {v}: it must be a finite number above 0"
                ));
            }
        }
        if !(self.init_std.is_finite() && self.init_std >= 0.0) {
            return Err(format!(
                "gradient planning's init std is {}: it must be a finite number >= 0",
                self.init_std
            ));
        }
        if self.cem_iterations > 0 {
            self.cem().check()?;
        }
        Ok(())
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("plain numbers")
    }

    fn solve(&self, p: &Problem<'_>, cost: &mut dyn Cost) -> Solution {
        let dim = self.horizon * p.block_dim;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut best_cost = Vec::with_capacity(self.steps + self.cem_iterations);
        let (centre, spread) = if self.cem_iterations > 0 {
            let (cem, std) = cem::solve_keeping_std(&self.cem(), p.block_dim, p.seed, |c, n| cost.cost(c, n));
            best_cost.extend(&cem.best_cost);
            (cem.plan, std)
        } else {
            (p.start(dim), vec![self.init_std; dim])
        };
        let n = self.starts;
        let mut x = vec![0f32; n * dim];
        for (i, row) in x.chunks_exact_mut(dim).enumerate() {
            for ((v, c), s) in row.iter_mut().zip(&centre).zip(&spread) {
                let e: f32 = if i == 0 { 0.0 } else { StandardNormal.sample(&mut rng) };
                *v = (c + s * e).clamp(-self.clip, self.clip);
            }
        }
        let mut adam = Adam::new(self.lr, n * dim);
        let (mut best, mut lowest_seen) = (x[..dim].to_vec(), f32::INFINITY);
        for step in 0..=self.steps {
            let Some((costs, grads)) = cost.cost_grad(&x, n) else {
                // The planner checks for gradients before it solves; without them, no descent.
                break;
            };
            assert_eq!(costs.len(), n, "cost function returned the wrong number of costs");
            let i = lowest(&costs, 1)[0];
            best_cost.push(costs[i]);
            if costs[i] < lowest_seen {
                lowest_seen = costs[i];
                best.copy_from_slice(&x[i * dim..(i + 1) * dim]);
            }
            if step == self.steps {
                break;
            }
            adam.step(&mut x, &grads);
            x.iter_mut().for_each(|v| *v = v.clamp(-self.clip, self.clip));
        }
        Solution { plan: best, best_cost }
    }
}

impl GradConfig {
    /// The hybrid's CEM stage.
    fn cem(&self) -> CemConfig {
        CemConfig {
            samples: self.cem_samples,
            iterations: self.cem_iterations,
            elites: self.cem_elites,
            horizon: self.horizon,
            init_std: self.init_std.max(f32::MIN_POSITIVE),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{problem, quadratic, quadratic_with_gradient, two_wells_with_gradient};

    #[test]
    fn adam_descends_a_quadratic_to_its_minimum() {
        let target: Vec<f32> = (0..10).map(|i| (i as f32 * 0.37).sin() * 1.5).collect();
        let cfg = GradConfig {
            steps: 200,
            ..Default::default()
        };
        let r = cfg.solve(&problem(2, 2, 1), &mut quadratic_with_gradient(target.clone()));
        let err = r
            .plan
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.01, "max error {err}");
    }

    #[test]
    fn random_starts_find_the_deeper_of_two_wells() {
        // Start 0 at the origin slides into the shallow well; the spread starts reach the deep one.
        let cfg = GradConfig {
            horizon: 1,
            starts: 32,
            init_std: 1.5,
            steps: 100,
            ..Default::default()
        };
        for seed in 0..10 {
            let r = cfg.solve(&problem(2, 2, seed), &mut two_wells_with_gradient(2));
            assert!(
                r.plan.iter().all(|v| (v - 1.5).abs() < 0.05),
                "seed {seed}: {:?}",
                r.plan
            );
        }
        let one = GradConfig { starts: 1, ..cfg };
        let r = one.solve(&problem(2, 2, 0), &mut two_wells_with_gradient(2));
        assert!(
            r.plan.iter().all(|v| (v + 1.0).abs() < 0.05),
            "a single start from 0: {:?}",
            r.plan
        );
    }

    #[test]
    fn the_clip_keeps_actions_in_range_and_the_hybrid_starts_from_cem() {
        let far = vec![10.0f32; 10];
        let long = GradConfig {
            steps: 100,
            ..Default::default()
        };
        let r = long.solve(&problem(2, 2, 3), &mut quadratic_with_gradient(far));
        assert!(r.plan.iter().all(|v| (*v - 3.0).abs() < 1e-6), "{:?}", r.plan);
        let hybrid = GradConfig {
            cem_iterations: 3,
            steps: 5,
            ..Default::default()
        };
        let target = vec![0.7f32; 10];
        let r = hybrid.solve(&problem(2, 2, 3), &mut quadratic_with_gradient(target.clone()));
        // CEM's 3 iterations, then the descent's 6 evaluations (the start and 5 steps).
        assert_eq!(r.best_cost.len(), 3 + 6);
        assert!(r.best_cost[8] <= r.best_cost[2]);
        let a = hybrid
            .solve(&problem(2, 2, 3), &mut quadratic_with_gradient(target.clone()))
            .plan;
        assert_eq!(a, r.plan, "deterministic for a seed");
    }

    #[test]
    fn without_gradients_it_returns_its_start_and_bad_settings_are_errors() {
        let target = vec![0.5f32; 10];
        let r = GradConfig::default().solve(&problem(2, 2, 1), &mut quadratic(&target));
        assert!(r.best_cost.is_empty() && r.plan == vec![0.0; 10]);
        assert!(GradConfig::default().check().is_ok());
        let with = |set: fn(&mut GradConfig)| {
            let mut c = GradConfig::default();
            set(&mut c);
            c
        };
        for (cfg, want) in [
            (with(|c| c.lr = -0.1), "step size is -0.1"),
            (with(|c| c.starts = 0), "at least 1"),
            (with(|c| c.clip = f32::NAN), "clip is NaN"),
            (with(|c| c.cem_iterations = 2), ""),
            (
                with(|c| {
                    c.cem_iterations = 2;
                    c.cem_elites = 400
                }),
                "400 elites of only 300",
            ),
        ] {
            match cfg.check() {
                Ok(()) => assert!(want.is_empty(), "{cfg:?} passed"),
                Err(e) => assert!(!want.is_empty() && e.contains(want), "{e}"),
            }
        }
    }
}
