//! Precise BatchNorm (Wu & Johnson, "Rethinking 'Batch' in BatchNorm", 2021): the projectors'
//! running statistics recomputed at the current weights, as the plain average of the batch
//! statistics of a few training-mode forwards, instead of the exponential average training
//! keeps.
//!
//! Why: the exponential average mixes statistics of the last ~10 steps' weights. At LeWM's
//! learning rate (5e-5) they barely differ; at the CPU recipes' 1e-3 the projector's input
//! drifts between steps by many times its spread within a batch, and the average lags so far
//! that evaluation-mode latents (what planning sees) leave the distribution training shaped:
//! measured on a tiny PushT run after 600 steps, the training loss of the same clips was 0.36
//! in training mode and 8.7 with the kept statistics (docs/presets.md "Precise BatchNorm").

use burn::nn::BatchNorm;
use burn::prelude::*;

use crate::error::ModelError;
use crate::world_model::{Dynamics, WorldModel};

impl WorldModel {
    fn norms(&mut self) -> [&mut BatchNorm; 2] {
        let pred = match &mut self.dynamics {
            Dynamics::Lewm(m) => &mut m.pred_proj.norm,
            Dynamics::FastLewm(m) => &mut m.pred_proj.norm,
        };
        [&mut self.projector.norm, pred]
    }

    /// Replaces both projectors' running statistics by the mean of the batch statistics of a
    /// training-mode forward of each clip batch (frames, action blocks) of `batches`, at the
    /// current weights; parameters are untouched. The model must be on an autodiff device (the
    /// training-mode forward); the batches should be training clips, seeded by the caller so
    /// that dropout is reproducible. burn shares running statistics between clones of a
    /// module, so clones of this model see the new statistics too.
    pub fn calibrate_batch_norm(
        mut self,
        batches: impl IntoIterator<Item = (Tensor<5, Int>, Tensor<3>)>,
    ) -> Result<Self, ModelError> {
        let momentum = self.norms().map(|n| n.momentum);
        for (i, (frames, actions)) in batches.into_iter().enumerate() {
            if !frames.device().is_autodiff() {
                return Err(ModelError::InvalidConfig(
                    "BatchNorm calibration needs the model on an autodiff (training) device".into(),
                ));
            }
            // Momentum 1/(i+1): the running value becomes the plain mean of batches 0..=i.
            for n in self.norms() {
                n.momentum = 1.0 / (i + 1) as f64;
            }
            let _ = self.loss(frames, actions)?;
        }
        for (n, m) in self.norms().into_iter().zip(momentum) {
            n.momentum = m;
        }
        // Fold the pending per-thread updates into the kept values.
        let _ = self.valid();
        Ok(self)
    }
}
