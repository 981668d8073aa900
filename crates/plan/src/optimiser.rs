//! The planner seam: an optimiser searches z-scored action-block plans against a batched cost.
//! CEM (`cem.rs`) is LeWM's and the default; the others (`icem.rs`, `mppi.rs`) are one file
//! each implementing [`Optimiser`], and [`crate::Planner`] holds whichever is chosen.

use std::fmt::Debug;

/// The outcome of one solve.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The plan, `[horizon, block_dim]`, z-scored.
    pub plan: Vec<f32>,
    /// The lowest cost seen in each iteration.
    pub best_cost: Vec<f32>,
}

/// What one solve is asked: the plan's shape, its seed and where to start.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Values per action block (`frameskip * action_dim`).
    pub block_dim: usize,
    /// Values per primitive action: a block is `block_dim / action_dim` consecutive actions
    /// (optimisers that shape noise over time need the time axis).
    pub action_dim: usize,
    pub seed: u64,
    /// The previous MPC step's plan shifted by what was executed (`[horizon, block_dim]`,
    /// z-scored, zeros where nothing carries over); `None` on an episode's first plan.
    /// Optimisers that warm-start use it as their initial mean; LeWM's CEM ignores it.
    pub warm: Option<&'a [f32]>,
}

impl Problem<'_> {
    /// The first mean of a `dim`-value plan: the warm start where it has that length, else 0.
    pub fn start(&self, dim: usize) -> Vec<f32> {
        match self.warm {
            Some(w) if w.len() == dim => w.to_vec(),
            _ => vec![0f32; dim],
        }
    }
}

/// The batched cost an optimiser minimises: candidates `[n, horizon, block_dim]` flattened in,
/// one cost per candidate out (the world model wants batches); and, where the model has a
/// backward pass, the costs with their gradients with respect to the candidates.
pub trait Cost {
    fn cost(&mut self, candidates: &[f32], n: usize) -> Vec<f32>;
    /// Costs and gradients (`[n, horizon, block_dim]`); `None` without a backward pass.
    fn cost_grad(&mut self, candidates: &[f32], n: usize) -> Option<(Vec<f32>, Vec<f32>)> {
        let _ = (candidates, n);
        None
    }
}

/// Any batched cost function is a [`Cost`] without gradients.
impl<F: FnMut(&[f32], usize) -> Vec<f32>> Cost for F {
    fn cost(&mut self, candidates: &[f32], n: usize) -> Vec<f32> {
        self(candidates, n)
    }
}

/// Minimises a cost over `[horizon, block_dim]` action plans.
pub trait Optimiser: Debug + Send + Sync {
    /// The name reports and flags use (`cem`).
    fn name(&self) -> &'static str;
    /// Action blocks per plan (H).
    fn horizon(&self) -> usize;
    /// The most candidates one cost call evaluates (what the model must hold at once).
    fn batch(&self) -> usize {
        1
    }
    /// Whether it descends gradients ([`Cost::cost_grad`]): the planner then asks the model
    /// for a backward pass before it solves.
    fn needs_gradients(&self) -> bool {
        false
    }
    /// Whether the settings can run (the planner asks before every solve), as the one-line
    /// reason they cannot.
    fn check(&self) -> Result<(), String> {
        Ok(())
    }
    /// The settings as reports record them (every field, by name).
    fn settings(&self) -> serde_json::Value;
    /// Searches one plan against `cost`.
    fn solve(&self, problem: &Problem<'_>, cost: &mut dyn Cost) -> Solution;
}
