//! burn's forward behind the planning interface: the reference the fused engine is tested
//! against, and the path any burn backend plans on.

use burn::prelude::*;
use burn::tensor::TensorData;
use fastlewm_infer::{InferError, PlanningModel};

use crate::encoder::frames_tensor;
use crate::world_model::WorldModel;

/// A [`WorldModel`] (eval mode) on `device`, seen through [`PlanningModel`]; with a frozen
/// copy on `device`'s autodiff twin, made on first use, for the gradients of gradient planning.
pub struct BurnPlanning {
    model: WorldModel,
    device: Device,
    differentiable: Option<WorldModel>,
}

impl BurnPlanning {
    pub fn new(model: WorldModel, device: Device) -> Self {
        BurnPlanning {
            model,
            device,
            differentiable: None,
        }
    }

    /// Anchors (one row broadcast to every candidate, or one per candidate) and action blocks
    /// as tensors, after checking their lengths.
    fn inputs(
        &self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
    ) -> Result<(Tensor<2>, Tensor<3>), InferError> {
        let (d, bd) = (self.latent_dim(), self.block_dim());
        if z.len() != d && z.len() != batch * d {
            return Err(InferError::shape(format!(
                "{} anchor values: expected {d} (one latent) or {} ({batch} x {d})",
                z.len(),
                batch * d
            )));
        }
        if blocks.len() != batch * nblocks * bd {
            return Err(InferError::shape(format!(
                "{} action values: expected {batch} candidates x {nblocks} blocks x {bd}",
                blocks.len()
            )));
        }
        let rows = z.len() / d;
        let z = Tensor::<2>::from_data(TensorData::new(z.to_vec(), [rows, d]), &self.device);
        let z = if rows == 1 && batch > 1 {
            z.repeat_dim(0, batch)
        } else {
            z
        };
        let a = Tensor::<3>::from_data(TensorData::new(blocks.to_vec(), [batch, nblocks, bd]), &self.device);
        Ok((z, a))
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, InferError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| InferError::Model(format!("reading a tensor back: {e:?}")))
}

/// A shape the model refuses is the caller's mistake; anything else is the model's.
fn model_error(e: crate::ModelError) -> InferError {
    match e {
        crate::ModelError::Shape { .. } => InferError::Shape(e.to_string()),
        other => InferError::Model(other.to_string()),
    }
}

impl PlanningModel for BurnPlanning {
    fn names(&self) -> (&'static str, &'static str) {
        self.model.config().names()
    }

    fn latent_dim(&self) -> usize {
        self.model.config().latent_dim
    }

    fn block_dim(&self) -> usize {
        self.model.config().planner_block_dim()
    }

    fn image_size(&self) -> usize {
        self.model.config().encoder.image_size
    }

    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        self.model.config().model_calls_per_candidate(blocks)
    }

    fn blocks_per_output(&self) -> usize {
        self.model.config().blocks_per_output()
    }

    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError> {
        let s = self.image_size();
        if frames.len() < n * s * s * 3 {
            return Err(InferError::shape(format!(
                "{} frame bytes: expected {n} frames of {s} x {s} x 3",
                frames.len()
            )));
        }
        let t = frames_tensor(frames[..n * s * s * 3].to_vec(), [n, s, s, 3], &self.device);
        to_vec(self.model.encode(t).map_err(model_error)?)
    }

    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError> {
        if batch == 0 {
            return Ok(Vec::new());
        }
        let (z, a) = self.inputs(z, blocks, batch, nblocks)?;
        to_vec(self.model.predict(z, a).map_err(model_error)?)
    }

    fn predict_outputs(
        &mut self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: &[usize],
    ) -> Result<Vec<f32>, InferError> {
        if batch == 0 {
            return Ok(Vec::new());
        }
        let (z, a) = self.inputs(z, blocks, batch, nblocks)?;
        to_vec(self.model.predict_outputs(z, a, outputs).map_err(model_error)?)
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
        let d = self.latent_dim();
        if z0.len() != d || goal.len() != d {
            return Err(InferError::shape(format!(
                "anchor of {} and goal of {} values: expected one latent of {d}",
                z0.len(),
                goal.len()
            )));
        }
        let (z, a) = self.inputs(z0, blocks, batch, nblocks)?;
        let grad_device = self.device.clone().autodiff();
        // Frozen: no parameter takes a gradient and BatchNorm keeps its running statistics.
        let model = self
            .differentiable
            .get_or_insert_with(|| self.model.clone().to_device(&grad_device).freeze());
        let a = a.autodiff().require_grad();
        let last = nblocks / self.model.config().blocks_per_output() - 1;
        let zhat = model
            .predict_outputs(z.autodiff(), a.clone(), &[last])
            .map_err(model_error)?;
        let g = Tensor::<1>::from_data(TensorData::new(goal.to_vec(), [d]), &self.device)
            .autodiff()
            .reshape([1, 1, d]);
        let costs = (zhat - g).powi_scalar(2).sum_dim(2).reshape([batch]);
        let grads = costs.clone().sum().backward();
        let da = a
            .grad(&grads)
            .ok_or_else(|| InferError::Model("no gradient reached the action blocks".into()))?;
        Ok((to_vec(costs)?, to_vec(da)?))
    }
}
