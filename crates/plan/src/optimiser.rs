//! The planner seam: an optimiser searches z-scored action-block plans against a batched cost.
//! CEM (`cem.rs`) is LeWM's and the default; other optimisers (iCEM, MPPI, gradient planning)
//! are one file each implementing [`Optimiser`], and [`crate::Planner`] holds whichever is chosen.

use std::fmt::Debug;

/// The outcome of one solve.
#[derive(Debug, Clone)]
pub struct Solution {
    /// The plan, `[horizon, block_dim]`, z-scored.
    pub plan: Vec<f32>,
    /// The lowest cost seen in each iteration.
    pub best_cost: Vec<f32>,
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
    /// Whether the settings can run (the planner asks before every solve), as the one-line
    /// reason they cannot.
    fn check(&self) -> Result<(), String> {
        Ok(())
    }
    /// Searches from `seed`. `cost` receives a batch of candidates `[n, horizon, block_dim]`
    /// flattened, with `n`, and returns one cost per candidate (the world model wants batches).
    fn solve(&self, block_dim: usize, seed: u64, cost: &mut dyn FnMut(&[f32], usize) -> Vec<f32>) -> Solution;
}
