//! Planning costs (docs/model.md §2.4, §5) and the timed batched cost function CEM calls.

use std::time::{Duration, Instant};

use fastlewm_infer::PlanningModel;

use crate::error::PlanError;

/// Blocks after which self-consistency re-anchors by default (t + 10 with frameskip 5); the
/// rest of the horizon is the second hop. The release's `action_num_blocks_per_step: [2, 3]`.
pub const CONSISTENCY_SPLIT: usize = 2;

/// The default self-consistency hops for `nblocks` blocks: `[2, nblocks - 2]`.
pub fn default_hops(nblocks: usize) -> Vec<usize> {
    vec![CONSISTENCY_SPLIT, nblocks.saturating_sub(CONSISTENCY_SPLIT)]
}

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
/// `||zhat_H - z_goal||^2`, plus `beta * ||zhat_H - ztilde_H||^2` where `ztilde_H` is reached
/// in `hops` (blocks per hop, adding up to `nblocks`; the release's
/// `rollout_action_num_blocks_per_step`): the latent after the first hop, then each further hop
/// predicted from the latent the one before it reached.
#[allow(clippy::too_many_arguments)]
pub fn plan_costs(
    model: &mut dyn PlanningModel,
    z0: &[f32],
    goal: &[f32],
    cands: &[f32],
    batch: usize,
    nblocks: usize,
    beta: f32,
    hops: &[usize],
    timer: &mut DynamicsTimer,
) -> Result<Vec<f32>, PlanError> {
    let d = model.latent_dim();
    let bd = model.block_dim();
    let per = model.blocks_per_output();
    let outs = nblocks / per;
    if beta != 0.0 {
        check_hops(hops, nblocks, per)?;
    }
    // Only the latents the costs read: the terminal one, and with self-consistency the one
    // after the first hop, which anchors the next.
    let wanted: Vec<usize> = if beta != 0.0 {
        vec![hops[0] - 1, outs - 1]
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
        let mut anchors: Vec<f32> = (0..batch).flat_map(|b| row(&zhat, b, 0, w)).collect();
        let mut start = hops[0];
        for &hop in &hops[1..] {
            let mut tail = Vec::with_capacity(batch * hop * bd);
            for b in 0..batch {
                tail.extend_from_slice(&cands[(b * nblocks + start) * bd..(b * nblocks + start + hop) * bd]);
            }
            let t0 = Instant::now();
            anchors = model.predict_outputs(&anchors, &tail, batch, hop, &[hop - 1])?;
            timer.total += t0.elapsed();
            timer.calls += 1;
            start += hop;
        }
        for (b, c) in costs.iter_mut().enumerate() {
            *c += beta * sq_dist(&row(&zhat, b, w - 1, w), &row(&anchors, b, 0, 1));
        }
    }
    Ok(costs)
}

/// Self-consistency hops must be at least two of at least one block each, add up to the
/// horizon, and need a model with one latent per block.
pub fn check_hops(hops: &[usize], nblocks: usize, blocks_per_output: usize) -> Result<(), PlanError> {
    if blocks_per_output != 1 {
        return Err(PlanError::Unsupported(
            "self-consistency needs a model with one latent per block".into(),
        ));
    }
    if hops.len() < 2 || hops.contains(&0) || hops.iter().sum::<usize>() != nblocks {
        return Err(PlanError::Unsupported(format!(
            "self-consistency hops {hops:?}: at least two hops of at least one block each, adding up to the horizon's {nblocks} blocks"
        )));
    }
    Ok(())
}
