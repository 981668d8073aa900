//! Planning costs (docs/model.md §2.4, §5) and the timed batched cost function CEM calls.

use std::time::{Duration, Instant};

use fastlewm_infer::PlanningModel;

use crate::error::PlanError;

/// Blocks after which self-consistency re-anchors (t + 10 with frameskip 5).
pub const CONSISTENCY_SPLIT: usize = 2;

/// Squared L2 distance.
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Time spent in the dynamics (action encoding + latent prediction) by cost evaluations.
#[derive(Debug, Default, Clone, Copy)]
pub struct DynamicsTimer {
    pub total: Duration,
    pub calls: usize,
}

/// Costs of `batch` candidates `[batch, nblocks, block_dim]` from anchor `z0` toward `goal`:
/// `||zhat_H - z_goal||^2`, plus `beta * ||zhat_H - ztilde_H||^2` where `ztilde_H` is
/// predicted again from the latent after the first [`CONSISTENCY_SPLIT`] blocks.
#[allow(clippy::too_many_arguments)]
pub fn plan_costs(
    model: &mut dyn PlanningModel,
    z0: &[f32],
    goal: &[f32],
    cands: &[f32],
    batch: usize,
    nblocks: usize,
    beta: f32,
    timer: &mut DynamicsTimer,
) -> Result<Vec<f32>, PlanError> {
    let d = model.latent_dim();
    let bd = model.block_dim();
    let per = model.blocks_per_output();
    let outs = nblocks / per;
    if beta != 0.0 && (per != 1 || nblocks <= CONSISTENCY_SPLIT) {
        return Err(PlanError::Unsupported(
            "self-consistency needs a model with one latent per block and a horizon above 2 blocks".into(),
        ));
    }
    // Only the latents the costs read: the terminal one, and with self-consistency the one
    // after CONSISTENCY_SPLIT blocks that re-anchors the second prediction.
    let wanted: Vec<usize> = if beta != 0.0 {
        vec![CONSISTENCY_SPLIT - 1, outs - 1]
    } else {
        vec![outs - 1]
    };
    let w = wanted.len();
    let t0 = Instant::now();
    let zhat = model.predict_outputs(z0, cands, batch, nblocks, &wanted)?;
    timer.total += t0.elapsed();
    timer.calls += 1;
    let row = |z: &[f32], b: usize, o: usize, n: usize| z[(b * n + o) * d..(b * n + o + 1) * d].to_vec();
    let mut costs: Vec<f32> = (0..batch).map(|b| sq_dist(&row(&zhat, b, w - 1, w), goal)).collect();
    if beta != 0.0 {
        let rest = nblocks - CONSISTENCY_SPLIT;
        let mut anchors = Vec::with_capacity(batch * d);
        let mut tail = Vec::with_capacity(batch * rest * bd);
        for b in 0..batch {
            anchors.extend_from_slice(&row(&zhat, b, 0, w));
            tail.extend_from_slice(&cands[(b * nblocks + CONSISTENCY_SPLIT) * bd..(b + 1) * nblocks * bd]);
        }
        let t0 = Instant::now();
        let ztilde = model.predict_outputs(&anchors, &tail, batch, rest, &[rest - 1])?;
        timer.total += t0.elapsed();
        timer.calls += 1;
        for (b, c) in costs.iter_mut().enumerate() {
            *c += beta * sq_dist(&row(&zhat, b, w - 1, w), &row(&ztilde, b, 0, 1));
        }
    }
    Ok(costs)
}
