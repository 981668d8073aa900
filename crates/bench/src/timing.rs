//! Timing of whole CEM plans through any [`PlanningModel`] (this engine or burn's), for the
//! benchmark commands: one warm-up plan, then the median over repeats.

use fastlewm_infer::PlanningModel;
use fastlewm_plan::{PlanError, Planner};

use crate::stats::median;

/// Median seconds per plan, split as in the paper's efficiency table.
#[derive(Clone, Copy, Debug)]
pub struct PlanTimes {
    pub dynamics_s: f64,
    pub total_s: f64,
    pub dynamics_min_s: f64,
    pub dynamics_max_s: f64,
    pub repeats: usize,
}

/// Plans `repeats` times (after one warm-up) from `frame` toward the latent `goal`, seeds
/// 1..=repeats, and returns the median dynamics and total time per plan.
pub fn time_plan(
    model: &mut dyn PlanningModel,
    planner: &Planner,
    frame: &[u8],
    goal: &[f32],
    repeats: usize,
) -> Result<PlanTimes, PlanError> {
    let repeats = repeats.max(1);
    let (mut dynamics, mut total) = (Vec::new(), Vec::new());
    for r in 0..=repeats {
        let (_, t) = planner.plan(model, frame, goal, r as u64)?;
        if r > 0 {
            dynamics.push(t.dynamics.as_secs_f64());
            total.push(t.total.as_secs_f64());
        }
    }
    let min = dynamics.iter().copied().fold(f64::INFINITY, f64::min);
    let max = dynamics.iter().copied().fold(0.0, f64::max);
    Ok(PlanTimes {
        dynamics_s: median(dynamics),
        total_s: median(total),
        dynamics_min_s: min,
        dynamics_max_s: max,
        repeats,
    })
}
