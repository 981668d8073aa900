//! The world model: shared encoder + projector and one of the two dynamics, behind the four
//! verbs a trainer and a planner need (encode, predict, loss, save/load). The planner only sees
//! `encode` and `predict`, so it never needs to know which dynamics it holds.
//!
//! Prediction loss, both models: mean squared error over every element, i.e.
//! `(1/H) sum_k (1/D) ||zhat_{t+k} - z_{t+k}||^2` averaged over the batch (LeWM's MSE). The
//! paper's `||.||^2` is summed over D; the two differ by the constant factor D = 192, which only
//! rescales the prediction term against `lambda * SIGReg`. We keep LeWM's convention, for which
//! lambda = 0.09 was tuned.

use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};

use crate::config::{ModelConfig, ModelKind, Variant};
use crate::encoder::VitEncoder;
use crate::error::ModelError;
use crate::fast_lewm::FastLewmDynamics;
use crate::lewm::LewmDynamics;
use crate::params::{ParameterCounts, count_trainable};
use crate::projector::Projector;
use crate::sigreg::{random_projections, sigreg};

/// The dynamics module behind the encoder. (One per model and never moved in a loop, so the
/// size difference between the variants does not matter.)
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Dynamics {
    Lewm(LewmDynamics),
    FastLewm(FastLewmDynamics),
}

/// The three terms of the training objective, each a one-element tensor.
#[derive(Clone, Debug)]
pub struct LossOutput {
    /// `prediction + lambda * sigreg`: what the optimiser minimises.
    pub total: Tensor<1>,
    pub prediction: Tensor<1>,
    pub sigreg: Tensor<1>,
}

#[derive(Module, Debug)]
pub struct WorldModel {
    pub encoder: VitEncoder,
    pub projector: Projector,
    pub dynamics: Dynamics,
    #[module(skip)]
    config: ModelConfig,
}

fn shape_error(what: &'static str, expected: String, got: &[usize]) -> ModelError {
    ModelError::Shape {
        what,
        expected,
        got: got.to_vec(),
    }
}

impl WorldModel {
    /// A freshly initialised model (draws from the device's RNG; seed it first).
    pub fn new(config: &ModelConfig, device: &Device) -> Result<Self, ModelError> {
        config.validate()?;
        let d = config.latent_dim;
        let dynamics = match config.kind {
            ModelKind::Lewm => Dynamics::Lewm(LewmDynamics::new(config, device)),
            ModelKind::FastLewm => Dynamics::FastLewm(FastLewmDynamics::new(config, device)),
        };
        Ok(Self {
            encoder: VitEncoder::new(&config.encoder, device),
            projector: Projector::new(config.encoder.width, config.projector_hidden, d, device),
            dynamics,
            config: config.clone(),
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    fn check_frames(&self, dims: &[usize]) -> Result<(), ModelError> {
        let s = self.config.encoder.image_size;
        let n = dims.len();
        if dims[n - 3..] != [s, s, 3] {
            return Err(shape_error("frames", format!("[.., {s}, {s}, 3] uint8"), dims));
        }
        Ok(())
    }

    /// uint8 frames [N, H, W, 3] -> latents [N, D]. In training mode (autodiff device) the
    /// projector's BatchNorm normalises over these N rows.
    pub fn encode(&self, frames: Tensor<4, Int>) -> Result<Tensor<2>, ModelError> {
        self.check_frames(&frames.dims())?;
        Ok(self.projector.forward(self.encoder.forward(frames)))
    }

    /// Arrange planner-side action blocks [B, H, 5A] for the dynamics: Long-Action LeWM takes
    /// the H blocks concatenated into blocks of 25 primitive actions.
    fn model_blocks(&self, blocks: Tensor<3>) -> Result<Tensor<3>, ModelError> {
        let [b, h, a] = blocks.dims();
        let want = self.config.action_block_dim();
        if a == want {
            return Ok(blocks);
        }
        let primitive = self.config.frameskip * self.config.action_dim;
        if a == primitive && (h * a) % want == 0 && h * a >= want {
            return Ok(blocks.reshape([b, h * a / want, want]));
        }
        Err(shape_error(
            "action blocks",
            format!("[B, H, {want}] or [B, H, {primitive}] z-scored"),
            &[b, h, a],
        ))
    }

    /// Every prefix latent from z_t [B, D] and action blocks [B, H, 5A]: [B, P, D], the last
    /// being the latent after all H blocks. P = H (LeWM by autoregressive rollout from the single
    /// observed latent; Fast-LeWM in one pass) or 1 for Long-Action LeWM.
    pub fn predict(&self, z_t: Tensor<2>, action_blocks: Tensor<3>) -> Result<Tensor<3>, ModelError> {
        let [b, d] = z_t.dims();
        if d != self.config.latent_dim || action_blocks.dims()[0] != b {
            return Err(shape_error(
                "z_t",
                format!("[B, {}] with B = action blocks' B", self.config.latent_dim),
                &z_t.dims(),
            ));
        }
        let blocks = self.model_blocks(action_blocks)?;
        Ok(match &self.dynamics {
            Dynamics::Lewm(m) => m.rollout(z_t.reshape([b, 1, d]), blocks),
            Dynamics::FastLewm(m) => m.forward(z_t, blocks),
        })
    }

    /// [`Self::predict`] at the output indices `outputs` only (ascending): `[B, outputs.len(), D]`.
    /// Fast-LeWM runs its pointwise predictor on those prefixes alone (predictor token k reads
    /// prefix k only), and its last prefix layer past the keys/values too; LeWM rolls out every
    /// step and keeps the wanted ones.
    pub fn predict_outputs(
        &self,
        z_t: Tensor<2>,
        action_blocks: Tensor<3>,
        outputs: &[usize],
    ) -> Result<Tensor<3>, ModelError> {
        let device = z_t.device();
        let picks = |n: usize| -> Result<Tensor<1, Int>, ModelError> {
            if outputs.is_empty() || outputs.windows(2).any(|w| w[0] >= w[1]) || outputs[outputs.len() - 1] >= n {
                return Err(shape_error("outputs", format!("ascending indices below {n}"), outputs));
            }
            let idx: Vec<i64> = outputs.iter().map(|&o| o as i64).collect();
            Ok(Tensor::<1, Int>::from_data(
                burn::tensor::TensorData::new(idx, [outputs.len()]),
                &device,
            ))
        };
        match &self.dynamics {
            Dynamics::FastLewm(m) => {
                let [b, d] = z_t.dims();
                if d != self.config.latent_dim || action_blocks.dims()[0] != b {
                    return self.predict(z_t, action_blocks);
                }
                let blocks = self.model_blocks(action_blocks)?;
                picks(blocks.dims()[1])?;
                Ok(m.predict_at(z_t, blocks, Some(outputs)))
            }
            _ => {
                let all = self.predict(z_t, action_blocks)?;
                let idx = picks(all.dims()[1])?;
                Ok(all.select(1, idx))
            }
        }
    }

    /// Training objective for a batch of clips, with fresh SIGReg projections from the CPU's
    /// generator (the same on every device; [`random_projections`]). `frames` [B, T, H, W, 3] uint8 at stride `block_steps`, `action_blocks`
    /// [B, T, block_dim] z-scored (the last block is unused).
    pub fn loss(&self, frames: Tensor<5, Int>, action_blocks: Tensor<3>) -> Result<LossOutput, ModelError> {
        let projections = random_projections(self.config.latent_dim, self.config.sigreg_projections, &frames.device());
        self.loss_with_projections(frames, action_blocks, projections)
    }

    /// [`Self::loss`] with given SIGReg projections [D, K] (unit columns).
    pub fn loss_with_projections(
        &self,
        frames: Tensor<5, Int>,
        action_blocks: Tensor<3>,
        projections: Tensor<2>,
    ) -> Result<LossOutput, ModelError> {
        let dims = frames.dims();
        self.check_frames(&dims)?;
        let [b, t, h, w, c] = dims;
        // Terminal-only Fast-LeWM encodes the clip's two ends alone, as the release does: its
        // SIGReg then sees those two frames.
        let frames = match (self.config.kind, self.config.variant) {
            (ModelKind::FastLewm, Variant::TerminalOnly) if t > 2 => {
                Tensor::cat(vec![frames.clone().narrow(1, 0, 1), frames.narrow(1, t - 1, 1)], 1)
            }
            _ => frames,
        };
        let tf = frames.dims()[1];
        let latents = self
            .encode(frames.reshape([b * tf, h, w, c]))?
            .reshape([b, tf, self.config.latent_dim]);
        let prediction = if tf < t {
            self.terminal_loss(latents.clone(), action_blocks.narrow(1, 0, t - 1))?
        } else {
            self.prediction_loss(latents.clone(), action_blocks)?
        };
        let sigreg = sigreg(latents.swap_dims(0, 1), projections);
        let total = prediction.clone() + sigreg.clone() * self.config.sigreg_lambda;
        Ok(LossOutput {
            total,
            prediction,
            sigreg,
        })
    }

    /// Terminal-only Fast-LeWM's prediction term from the clip's two end latents `[B, 2, D]` and
    /// its `k` action blocks `[B, k, block_dim]`: the latent after the k-th prefix against the last.
    fn terminal_loss(&self, ends: Tensor<3>, action_blocks: Tensor<3>) -> Result<Tensor<1>, ModelError> {
        let Dynamics::FastLewm(m) = &self.dynamics else {
            unreachable!("terminal-only is a Fast-LeWM variant");
        };
        let [b, _, d] = ends.dims();
        let k = action_blocks.dims()[1];
        let z_t = ends.clone().narrow(1, 0, 1).reshape([b, d]);
        let pred = m.predict_at(z_t, action_blocks, Some(&[k - 1]));
        Ok(mse(pred, ends.narrow(1, 1, 1)))
    }

    /// The prediction term for clip latents [B, T, D] (targets not detached) and action blocks
    /// [B, >= T-1, block_dim]. LeWM: teacher-forced, emb[0..T-1] with actions[0..T-1] predict
    /// emb[1..T]. Fast-LeWM: from emb[0], the first h = min(H, T-1) prefixes predict emb[1..=h]
    /// (terminal-only: the last one only).
    pub fn prediction_loss(&self, latents: Tensor<3>, action_blocks: Tensor<3>) -> Result<Tensor<1>, ModelError> {
        let [b, t, d] = latents.dims();
        if t < 2 || d != self.config.latent_dim {
            return Err(shape_error(
                "clip latents",
                format!("[B, T >= 2, {}]", self.config.latent_dim),
                &[b, t, d],
            ));
        }
        let ad = action_blocks.dims();
        if ad[0] != b || ad[1] < t - 1 || ad[2] != self.config.action_block_dim() {
            return Err(shape_error(
                "clip action blocks",
                format!("[{b}, >= {}, {}]", t - 1, self.config.action_block_dim()),
                &ad,
            ));
        }
        Ok(match &self.dynamics {
            Dynamics::Lewm(m) => {
                let n = t - 1;
                if n > self.config.history {
                    return Err(shape_error(
                        "LeWM clip latents",
                        format!("T <= history + 1 = {}", self.config.history + 1),
                        &[b, t, d],
                    ));
                }
                let pred = m.forward(latents.clone().narrow(1, 0, n), action_blocks.narrow(1, 0, n));
                mse(pred, latents.narrow(1, 1, n))
            }
            Dynamics::FastLewm(m) => {
                // From emb[0] (history 1), the first k = min(H, T - 1) prefixes predict emb[1..=k].
                let k = self.config.horizon.min(t - 1);
                match self.config.variant {
                    Variant::TerminalOnly => {
                        let ends = Tensor::cat(vec![latents.clone().narrow(1, 0, 1), latents.narrow(1, k, 1)], 1);
                        self.terminal_loss(ends, action_blocks.narrow(1, 0, k))?
                    }
                    _ => {
                        let z_t = latents.clone().narrow(1, 0, 1).reshape([b, d]);
                        let pred = m.forward(z_t, action_blocks.narrow(1, 0, k));
                        mse(pred, latents.narrow(1, 1, k))
                    }
                }
            }
        })
    }

    /// Trainable parameters per named part (BatchNorm running statistics excluded).
    pub fn parameter_counts(&self) -> ParameterCounts {
        let mut parts = vec![
            ("encoder".to_string(), count_trainable(&self.encoder)),
            ("projector".to_string(), count_trainable(&self.projector)),
        ];
        match &self.dynamics {
            Dynamics::Lewm(m) => {
                parts.push(("action_encoder".into(), count_trainable(&m.action_encoder)));
                parts.push(("predictor".into(), count_trainable(&m.predictor)));
                parts.push(("pred_proj".into(), count_trainable(&m.pred_proj)));
            }
            Dynamics::FastLewm(m) => {
                parts.push(("prefix_encoder".into(), count_trainable(&m.prefix_encoder)));
                parts.push(("predictor".into(), count_trainable(&m.predictor)));
                parts.push(("pred_proj".into(), count_trainable(&m.pred_proj)));
            }
        }
        ParameterCounts::from_parts(parts)
    }

    /// The same model, value for value, on `device` (an autodiff device keeps the parameters
    /// trainable). The trainer initialises every model on the CPU's seeded generator and moves
    /// it here, so a seed gives the same starting weights on every device.
    pub fn on_device(&self, device: &Device) -> Result<Self, ModelError> {
        let err = |message: String| ModelError::Checkpoint {
            path: format!("(the model moved to {device:?})").into(),
            message,
        };
        let mut out = SafetensorsStore::from_bytes(None);
        self.save_into(&mut out).map_err(|e| err(e.to_string()))?;
        let bytes = out.get_bytes().map_err(|e| err(e.to_string()))?;
        let mut model = Self::new(&self.config, device)?;
        let result = model
            .load_from(&mut SafetensorsStore::from_bytes(Some(bytes)))
            .map_err(|e| err(e.to_string()))?;
        if !result.is_success() || !result.missing.is_empty() || !result.unused.is_empty() {
            return Err(err(format!(
                "{} tensors did not move",
                result.errors.len() + result.missing.len()
            )));
        }
        Ok(model)
    }

    /// Write all parameters and BatchNorm running statistics to a safetensors file (staged by
    /// fastlewm-files, so a failed or interrupted save leaves no partial file).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let err = |message: String| ModelError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        let staging = fastlewm_files::Staging::file(path).map_err(|e| err(e.to_string()))?;
        let mut store = SafetensorsStore::from_file(staging.path()).overwrite(true);
        self.save_into(&mut store).map_err(|e| err(e.to_string()))?;
        staging.commit().map_err(|e| err(e.to_string()))
    }

    /// Build a model for `config` and fill it from a checkpoint written by [`Self::save`]. A
    /// checkpoint of another architecture (missing, extra or mis-shaped tensors) is an error.
    pub fn load(config: &ModelConfig, path: &Path, device: &Device) -> Result<Self, ModelError> {
        let err = |message: String| ModelError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        if !path.is_file() {
            return Err(err("no such file".into()));
        }
        let mut model = Self::new(config, device)?;
        let mut store = SafetensorsStore::from_file(path);
        let result = model.load_from(&mut store).map_err(|e| err(e.to_string()))?;
        if !result.is_success() || !result.missing.is_empty() || !result.unused.is_empty() {
            return Err(err(format!(
                "does not match this model config ({} errors, missing {:?}, unused {:?})",
                result.errors.len(),
                result.missing.iter().map(|m| &m.0).take(5).collect::<Vec<_>>(),
                result.unused.iter().take(5).collect::<Vec<_>>()
            )));
        }
        // A bit flip or a diverged save would make every latent NaN, and a plan of NaN costs
        // still "succeeds" or fails silently: refuse such weights here, once.
        if let Some(param) = crate::params::first_non_finite(&model) {
            return Err(err(format!(
                "{param} holds a NaN or an infinity: the weights are damaged"
            )));
        }
        Ok(model)
    }
}

/// Mean of squared differences over all elements.
fn mse<const D: usize>(pred: Tensor<D>, target: Tensor<D>) -> Tensor<1> {
    (pred - target).powi_scalar(2).mean()
}
