//! The cross-entropy method exactly as LeWM's solver (docs/model.md §5): Gaussian sampling in
//! z-scored action-block space, candidate 0 = the current mean, elite mean and unbiased std,
//! no momentum, no clipping; the final mean is the plan.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::optimiser::{Cost, Optimiser, Problem, Solution};

/// CEM budget and shape; the defaults are the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CemConfig {
    /// Candidates per iteration.
    pub samples: usize,
    pub iterations: usize,
    /// Lowest-cost candidates that set the next mean and std.
    pub elites: usize,
    /// Action blocks per plan (H).
    pub horizon: usize,
    /// Initial standard deviation of every coordinate (initial mean is 0).
    pub init_std: f32,
}

impl Default for CemConfig {
    fn default() -> Self {
        CemConfig {
            samples: 300,
            iterations: 30,
            elites: 30,
            horizon: 5,
            init_std: 1.0,
        }
    }
}

/// Elite statistics: per-coordinate mean and unbiased standard deviation of the rows of
/// `cands` (each `dim` long) selected by `elite`.
pub fn elite_stats(cands: &[f32], dim: usize, elite: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let k = elite.len() as f64;
    let mut mean = vec![0f64; dim];
    for &e in elite {
        for (m, v) in mean.iter_mut().zip(&cands[e * dim..(e + 1) * dim]) {
            *m += *v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= k);
    let mut var = vec![0f64; dim];
    for &e in elite {
        for ((s, v), m) in var.iter_mut().zip(&cands[e * dim..(e + 1) * dim]).zip(&mean) {
            *s += (*v as f64 - m).powi(2);
        }
    }
    let denom = (k - 1.0).max(1.0);
    (
        mean.iter().map(|m| *m as f32).collect(),
        var.iter().map(|s| (s / denom).sqrt() as f32).collect(),
    )
}

/// Indices of the `k` lowest costs (ties by index; NaN counts as +inf).
pub fn lowest(costs: &[f32], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..costs.len()).collect();
    let key = |i: &usize| if costs[*i].is_nan() { f32::INFINITY } else { costs[*i] };
    idx.sort_by(|a, b| key(a).total_cmp(&key(b)).then(a.cmp(b)));
    idx.truncate(k);
    idx
}

/// Minimises `cost` over `[horizon, block_dim]` action plans. `cost` receives all
/// candidates of an iteration at once, `[samples, horizon, block_dim]` flattened, and returns
/// one cost per candidate (a batched call, as the world model wants it).
pub fn solve(cfg: &CemConfig, block_dim: usize, seed: u64, cost: impl FnMut(&[f32], usize) -> Vec<f32>) -> Solution {
    solve_keeping_std(cfg, block_dim, seed, cost).0
}

/// [`solve`], also returning the final std (the gradient hybrid spreads its starts with it).
pub fn solve_keeping_std(
    cfg: &CemConfig,
    block_dim: usize,
    seed: u64,
    cost: impl FnMut(&[f32], usize) -> Vec<f32>,
) -> (Solution, Vec<f32>) {
    solve_from_mean(cfg, block_dim, seed, vec![0f32; cfg.horizon * block_dim], cost)
}

/// [`solve_keeping_std`] from the initial mean `mean` (`[horizon, block_dim]`) instead of 0:
/// stable-worldmodel's CEM starts there when its caller passes `init_action` (LeWM's protocol
/// never does, executing the whole plan).
pub fn solve_from_mean(
    cfg: &CemConfig,
    block_dim: usize,
    seed: u64,
    mut mean: Vec<f32>,
    mut cost: impl FnMut(&[f32], usize) -> Vec<f32>,
) -> (Solution, Vec<f32>) {
    assert!(
        cfg.samples >= 1 && cfg.elites >= 1 && cfg.elites <= cfg.samples,
        "invalid CEM budget"
    );
    let dim = cfg.horizon * block_dim;
    assert_eq!(mean.len(), dim, "initial mean of the wrong length");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut std = vec![cfg.init_std; dim];
    let mut cands = vec![0f32; cfg.samples * dim];
    let mut best_cost = Vec::with_capacity(cfg.iterations);
    for _ in 0..cfg.iterations {
        for (i, c) in cands.chunks_exact_mut(dim).enumerate() {
            if i == 0 {
                c.copy_from_slice(&mean);
                continue;
            }
            for ((v, m), s) in c.iter_mut().zip(&mean).zip(&std) {
                let n: f32 = StandardNormal.sample(&mut rng);
                *v = m + s * n;
            }
        }
        let costs = cost(&cands, cfg.samples);
        assert_eq!(
            costs.len(),
            cfg.samples,
            "cost function returned the wrong number of costs"
        );
        let elite = lowest(&costs, cfg.elites);
        best_cost.push(costs[elite[0]]);
        (mean, std) = elite_stats(&cands, dim, &elite);
    }
    (Solution { plan: mean, best_cost }, std)
}

impl Optimiser for CemConfig {
    fn name(&self) -> &'static str {
        "cem"
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn batch(&self) -> usize {
        self.samples
    }

    fn check(&self) -> Result<(), String> {
        if self.samples == 0 || self.elites == 0 || self.horizon == 0 {
            return Err(format!(
                "CEM needs samples, elites and horizon of at least 1 (got {} samples, {} elites, horizon {})",
                self.samples, self.elites, self.horizon
            ));
        }
        if self.elites > self.samples {
            return Err(format!(
                "CEM keeps {} elites of only {} samples: elites must not exceed samples",
                self.elites, self.samples
            ));
        }
        Ok(())
    }

    fn settings(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("plain numbers")
    }

    /// LeWM's CEM starts every plan from mean 0 and std `init_std`: `problem.warm` is unused.
    fn solve(&self, problem: &Problem<'_>, cost: &mut dyn Cost) -> Solution {
        solve(self, problem.block_dim, problem.seed, |c, n| cost.cost(c, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{quadratic, two_wells};

    #[test]
    fn minimises_a_quadratic_to_its_optimum() {
        let target: Vec<f32> = (0..20).map(|i| (i as f32 * 0.37).sin() * 1.5).collect();
        let r = solve(&CemConfig::default(), 4, 1, quadratic(&target));
        let err: f32 = r
            .plan
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 0.05, "max error {err}");
        assert!(r.best_cost.last().unwrap() < &1e-2);
        assert!(
            r.best_cost.windows(2).all(|w| w[1] <= w[0] + 1e-6),
            "candidate 0 keeps the mean: best never worsens much"
        );
    }

    #[test]
    fn finds_the_deeper_of_two_wells() {
        let cfg = CemConfig {
            horizon: 1,
            ..Default::default()
        };
        for seed in 0..10 {
            let r = solve(&cfg, 2, seed, two_wells(2));
            assert!(
                r.plan.iter().all(|v| (v - 1.5).abs() < 0.1),
                "seed {seed}: {:?}",
                r.plan
            );
        }
    }

    #[test]
    fn same_seed_same_plan_other_seed_other_plan() {
        let target = vec![0.5f32; 10];
        let cfg = CemConfig {
            iterations: 3,
            ..Default::default()
        };
        let a = solve(&cfg, 2, 7, quadratic(&target)).plan;
        let b = solve(&cfg, 2, 7, quadratic(&target)).plan;
        let c = solve(&cfg, 2, 8, quadratic(&target)).plan;
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn candidate_zero_is_the_current_mean() {
        let cfg = CemConfig {
            samples: 10,
            iterations: 4,
            elites: 3,
            horizon: 2,
            init_std: 1.0,
        };
        let mut means: Vec<Vec<f32>> = Vec::new();
        let mut firsts: Vec<Vec<f32>> = Vec::new();
        let r = solve(&cfg, 3, 0, |c, n| {
            firsts.push(c[..6].to_vec());
            let costs: Vec<f32> = (0..n)
                .map(|i| c[i * 6..(i + 1) * 6].iter().map(|v| v * v).sum())
                .collect();
            let e = lowest(&costs, 3);
            means.push(elite_stats(c, 6, &e).0);
            costs
        });
        assert_eq!(firsts[0], vec![0.0; 6]);
        for it in 1..4 {
            assert_eq!(firsts[it], means[it - 1], "iteration {it}");
        }
        assert_eq!(r.plan, means[3]);
    }

    #[test]
    fn budgets_that_cannot_run_are_refused_by_the_check() {
        assert!(CemConfig::default().check().is_ok());
        let too_many = CemConfig {
            elites: 400,
            ..Default::default()
        };
        assert!(too_many.check().unwrap_err().contains("400 elites of only 300 samples"));
        let none = CemConfig {
            samples: 0,
            ..Default::default()
        };
        assert!(none.check().is_err());
    }

    #[test]
    fn elite_statistics_on_a_hand_made_case() {
        // Rows: [1, 10], [3, 10], [5, 40], [100, 100]; elites 0, 1, 2.
        let c = [1.0, 10.0, 3.0, 10.0, 5.0, 40.0, 100.0, 100.0];
        let (m, s) = elite_stats(&c, 2, &[0, 1, 2]);
        assert_eq!(m, vec![3.0, 20.0]);
        assert_eq!(s, vec![2.0, 300f32.sqrt()]); // unbiased: var = (4+0+4)/2, (100+100+400)/2
        assert_eq!(lowest(&[3.0, f32::NAN, 1.0, 2.0, 1.0], 3), vec![2, 4, 3]);
    }

    #[test]
    fn a_given_initial_mean_is_the_first_candidate() {
        let cfg = CemConfig {
            samples: 8,
            iterations: 1,
            elites: 2,
            horizon: 2,
            init_std: 1.0,
        };
        let init = vec![0.5, -1.0, 2.0, 0.25];
        let mut first = Vec::new();
        let (r, _) = solve_from_mean(&cfg, 2, 3, init.clone(), |c, n| {
            first = c[..4].to_vec();
            (0..n).map(|i| i as f32).collect()
        });
        assert_eq!(first, init);
        // From the zero mean the same seed samples other candidates 1..: the mean moved them.
        let zero = solve(&cfg, 2, 3, |_, n| (0..n).map(|i| i as f32).collect());
        assert_ne!(r.plan, zero.plan);
    }
}
