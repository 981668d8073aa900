//! The planner's view of a world model: encode frames, predict latents.

use crate::InferError;

/// What CEM, the analyses and the benchmarks need from a world model; LeWM, Fast-LeWM, their
/// ablations and any inference engine (burn, fused CPU) all look the same through it.
///
/// Actions are given as primitive action blocks `[B, blocks, frameskip * A]` in z-scored
/// space, the planner's layout. A model whose own blocks are longer (Long-Action LeWM: one
/// block of 25 primitive actions) regroups them; the primitive order is the same.
///
/// Inputs whose lengths do not fit the stated shapes are an [`InferError`], never a panic.
pub trait PlanningModel {
    /// (model, variant) names as reports print them, e.g. `("fast-lewm", "full")`.
    fn names(&self) -> (&'static str, &'static str);
    /// Latent dimension D.
    fn latent_dim(&self) -> usize;
    /// Length of one planner block (frameskip * A).
    fn block_dim(&self) -> usize;
    /// Square image size the encoder takes.
    fn image_size(&self) -> usize;
    /// Sequential model calls needed per candidate to reach the horizon (LeWM 5, Fast-LeWM 1).
    fn model_calls_per_candidate(&self, blocks: usize) -> usize;
    /// Planner blocks covered by each output latent (1 for LeWM / Fast-LeWM, 5 for
    /// Long-Action LeWM, whose one output reaches t + 25).
    fn blocks_per_output(&self) -> usize {
        1
    }
    /// Latents of `n` uint8 frames `[n, S, S, 3]`, returned as `[n, D]`.
    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError>;
    /// Every predicted latent of `batch` candidates: `z` is `[1, D]` (broadcast to all
    /// candidates) or `[batch, D]`; `blocks` is `[batch, nblocks, block_dim]`. Returns
    /// `[batch, nblocks / blocks_per_output, D]`.
    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError>;
    /// Only the latents at output indices `outputs` (ascending, each below
    /// `nblocks / blocks_per_output`), as `[batch, outputs.len(), D]`: the planner's costs read
    /// the terminal latent (and with self-consistency one more). Fast-LeWM's outputs are
    /// independent given the prefixes, so an engine can skip the predictor for the others; the
    /// default predicts everything and picks.
    fn predict_outputs(
        &mut self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: &[usize],
    ) -> Result<Vec<f32>, InferError> {
        let d = self.latent_dim();
        let p = nblocks / self.blocks_per_output();
        let all = self.predict(z, blocks, batch, nblocks)?;
        pick_outputs(&all, batch, p, d, outputs)
    }
    /// Whether [`PlanningModel::terminal_cost_gradient`] works (gradient planning needs it).
    fn has_gradients(&self) -> bool {
        false
    }
    /// The terminal costs `||zhat_last - goal||^2` of `batch` candidates from `z0` (`[D]`),
    /// and their gradients with respect to `blocks` (`[batch, nblocks, block_dim]`, the same
    /// layout): what gradient planning descends. A model without a backward pass refuses.
    fn terminal_cost_gradient(
        &mut self,
        z0: &[f32],
        goal: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
    ) -> Result<(Vec<f32>, Vec<f32>), InferError> {
        let _ = (z0, goal, blocks, batch, nblocks);
        Err(InferError::Model(format!(
            "the {} model on this engine has no backward pass, which gradient planning needs",
            self.names().0
        )))
    }
}

/// Rows `outputs` of every candidate's `[p, d]` latents in `all` (`[batch, p, d]`).
pub fn pick_outputs(all: &[f32], batch: usize, p: usize, d: usize, outputs: &[usize]) -> Result<Vec<f32>, InferError> {
    if all.len() != batch * p * d {
        return Err(InferError::shape(format!(
            "{} predicted values for {batch} candidates x {p} outputs x {d}",
            all.len()
        )));
    }
    if let Some(&o) = outputs.iter().find(|&&o| o >= p) {
        return Err(InferError::shape(format!("output {o} asked of {p} predicted latents")));
    }
    let mut out = Vec::with_capacity(batch * outputs.len() * d);
    for b in 0..batch {
        for &o in outputs {
            out.extend_from_slice(&all[(b * p + o) * d..(b * p + o + 1) * d]);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_rows_per_candidate() {
        // 2 candidates x 3 outputs x 2 dims, values = their flat index.
        let all: Vec<f32> = (0..12).map(|i| i as f32).collect();
        assert_eq!(pick_outputs(&all, 2, 3, 2, &[2]).unwrap(), vec![4.0, 5.0, 10.0, 11.0]);
        assert_eq!(
            pick_outputs(&all, 2, 3, 2, &[0, 1]).unwrap(),
            vec![0.0, 1.0, 2.0, 3.0, 6.0, 7.0, 8.0, 9.0]
        );
    }

    #[test]
    fn bad_shapes_are_errors() {
        let all = vec![0.0; 12];
        assert!(
            pick_outputs(&all, 2, 3, 2, &[3])
                .unwrap_err()
                .to_string()
                .contains("output 3")
        );
        assert!(pick_outputs(&all[..11], 2, 3, 2, &[0]).is_err());
    }
}
