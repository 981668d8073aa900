//! Known costs the optimisers' tests minimise, in the batched form the planner calls.

use crate::optimiser::Problem;

/// A cold-start problem of blocks of `block_dim` values, `action_dim` per primitive action.
pub fn problem(block_dim: usize, action_dim: usize, seed: u64) -> Problem<'static> {
    Problem {
        block_dim,
        action_dim,
        seed,
        warm: None,
    }
}

/// Sum of squared distances to `target`: convex, minimum 0 at `target`.
pub fn quadratic(target: &[f32]) -> impl FnMut(&[f32], usize) -> Vec<f32> + '_ {
    move |c, n| {
        let d = target.len();
        (0..n)
            .map(|i| {
                c[i * d..(i + 1) * d]
                    .iter()
                    .zip(target)
                    .map(|(x, t)| (x - t).powi(2))
                    .sum()
            })
            .collect()
    }
}

/// Two wells per coordinate, over `dim` coordinates: a wide shallow one at -1 (cost 0.5) and
/// the narrower global minimum at 1.5 (cost 0), both a unit's distance or more from the start
/// at 0, where the shallow well's slope is the gentler pull.
pub fn two_wells(dim: usize) -> impl FnMut(&[f32], usize) -> Vec<f32> {
    move |c, n| {
        (0..n)
            .map(|i| {
                c[i * dim..(i + 1) * dim]
                    .iter()
                    .map(|x| ((x + 1.0).powi(2) + 0.5).min(2.0 * (x - 1.5).powi(2)))
                    .sum()
            })
            .collect()
    }
}

/// A cost with its analytic gradient, for the gradient planner's tests.
pub struct WithGradient<F, G> {
    pub cost: F,
    pub grad: G,
    pub dim: usize,
}

impl<F: Fn(&[f32]) -> f32, G: Fn(&[f32]) -> Vec<f32>> crate::optimiser::Cost for WithGradient<F, G> {
    fn cost(&mut self, c: &[f32], n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (self.cost)(&c[i * self.dim..(i + 1) * self.dim]))
            .collect()
    }

    fn cost_grad(&mut self, c: &[f32], n: usize) -> Option<(Vec<f32>, Vec<f32>)> {
        let costs = self.cost(c, n);
        let grads = (0..n)
            .flat_map(|i| (self.grad)(&c[i * self.dim..(i + 1) * self.dim]))
            .collect();
        Some((costs, grads))
    }
}

/// [`quadratic`] with its gradient.
pub fn quadratic_with_gradient(target: Vec<f32>) -> impl crate::optimiser::Cost {
    let t2 = target.clone();
    WithGradient {
        dim: target.len(),
        cost: move |x: &[f32]| x.iter().zip(&target).map(|(a, b)| (a - b).powi(2)).sum(),
        grad: move |x: &[f32]| x.iter().zip(&t2).map(|(a, b)| 2.0 * (a - b)).collect(),
    }
}

/// [`two_wells`] with its gradient (of whichever well is lower at each coordinate).
pub fn two_wells_with_gradient(dim: usize) -> impl crate::optimiser::Cost {
    let well = |x: f32| ((x + 1.0).powi(2) + 0.5, 2.0 * (x - 1.5).powi(2));
    WithGradient {
        dim,
        cost: move |x: &[f32]| x.iter().map(|&v| well(v).0.min(well(v).1)).sum(),
        grad: move |x: &[f32]| {
            x.iter()
                .map(|&v| {
                    let (a, b) = well(v);
                    if a <= b { 2.0 * (v + 1.0) } else { 4.0 * (v - 1.5) }
                })
                .collect()
        },
    }
}
