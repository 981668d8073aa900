//! Gradient planning on the fused engine: the fused engine encodes frames and scores candidates
//! as always, and burn's autodiff (a frozen copy of the same weights) gives the gradients that
//! the gradient planner descends. burn's own path (`--engine burn`) has gradients itself.

use fastlewm_infer::{InferError, PlanningModel};
use fastlewm_model::BurnPlanning;

/// A planning model with a second one for gradients.
pub struct WithGradients {
    fast: Box<dyn PlanningModel>,
    grad: BurnPlanning,
}

impl WithGradients {
    pub fn new(fast: Box<dyn PlanningModel>, grad: BurnPlanning) -> Self {
        WithGradients { fast, grad }
    }
}

impl PlanningModel for WithGradients {
    fn names(&self) -> (&'static str, &'static str) {
        self.fast.names()
    }

    fn latent_dim(&self) -> usize {
        self.fast.latent_dim()
    }

    fn block_dim(&self) -> usize {
        self.fast.block_dim()
    }

    fn image_size(&self) -> usize {
        self.fast.image_size()
    }

    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        self.fast.model_calls_per_candidate(blocks)
    }

    fn blocks_per_output(&self) -> usize {
        self.fast.blocks_per_output()
    }

    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError> {
        self.fast.encode(frames, n)
    }

    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError> {
        self.fast.predict(z, blocks, batch, nblocks)
    }

    fn predict_outputs(
        &mut self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: &[usize],
    ) -> Result<Vec<f32>, InferError> {
        self.fast.predict_outputs(z, blocks, batch, nblocks, outputs)
    }

    fn has_gradients(&self) -> bool {
        true
    }

    fn terminal_cost_gradient(
        &mut self,
        z0: &[f32],
        goal: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
    ) -> Result<(Vec<f32>, Vec<f32>), InferError> {
        self.grad.terminal_cost_gradient(z0, goal, blocks, batch, nblocks)
    }
}
