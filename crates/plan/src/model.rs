//! The planner's view of a world model (DESIGN §3): encode frames, predict latents.

/// What CEM and the analyses need from a world model; LeWM, Fast-LeWM, their ablations and
/// any inference engine (burn, fused CPU) all look the same through it.
///
/// Actions are given as primitive action blocks `[B, blocks, frameskip * A]` in z-scored
/// space, the planner's layout. A model whose own blocks are longer (Long-Action LeWM: one
/// block of 25 primitive actions) regroups them; the primitive order is the same.
pub trait PlanningModel {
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
    fn encode(&mut self, frames: &[u8], n: usize) -> Vec<f32>;
    /// Every predicted latent of `batch` candidates: `z` is `[1, D]` (broadcast to all
    /// candidates) or `[batch, D]`; `blocks` is `[batch, nblocks, block_dim]`. Returns
    /// `[batch, nblocks / blocks_per_output, D]`.
    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Vec<f32>;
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
    ) -> Vec<f32> {
        let d = self.latent_dim();
        let p = nblocks / self.blocks_per_output();
        let all = self.predict(z, blocks, batch, nblocks);
        pick_outputs(&all, batch, p, d, outputs)
    }
}

/// Rows `outputs` of every candidate's `[p, d]` latents in `all` (`[batch, p, d]`).
pub fn pick_outputs(all: &[f32], batch: usize, p: usize, d: usize, outputs: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(batch * outputs.len() * d);
    for b in 0..batch {
        for &o in outputs {
            assert!(o < p, "output {o} of {p}");
            out.extend_from_slice(&all[(b * p + o) * d..(b * p + o + 1) * d]);
        }
    }
    out
}
