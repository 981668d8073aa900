//! The burn world model behind the planner's [`PlanningModel`] interface: loads a run
//! directory and runs inference on the CPU device (eval mode: BatchNorm running stats, no
//! dropout).

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_model::{ModelKind, Variant, WorldModel, frames_tensor};
use fastlewm_plan::PlanningModel;
use fastlewm_train::{RunConfig, RunDir, cpu_device};

pub struct BurnEngine {
    pub model: WorldModel,
    pub run: RunConfig,
    device: Device,
}

impl BurnEngine {
    /// Loads `RUN/config.json` and `RUN/model.safetensors`.
    pub fn load(run_dir: &Path) -> anyhow::Result<Self> {
        let dir = RunDir::new(run_dir);
        let run = dir.read_config()?;
        let device = cpu_device();
        let model = WorldModel::load(&run.model, &dir.weights(), &device)?;
        Ok(BurnEngine { model, run, device })
    }

    /// A freshly initialised model (benchmarks on random weights).
    pub fn fresh(run: RunConfig, seed: u64) -> anyhow::Result<Self> {
        let device = cpu_device();
        device.seed(seed);
        let model = WorldModel::new(&run.model, &device)?;
        Ok(BurnEngine { model, run, device })
    }

    pub fn names(&self) -> (&'static str, &'static str) {
        let kind = match self.run.model.kind {
            ModelKind::Lewm => "lewm",
            ModelKind::FastLewm => "fast-lewm",
        };
        let variant = match self.run.model.variant {
            Variant::Full => "full",
            Variant::TerminalOnly => "terminal-only",
            Variant::NoStateToken => "no-state-token",
            Variant::LongAction => "long-action",
        };
        (kind, variant)
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 tensor data")
}

impl PlanningModel for BurnEngine {
    fn latent_dim(&self) -> usize {
        self.run.model.latent_dim
    }

    fn block_dim(&self) -> usize {
        self.run.model.frameskip * self.run.model.action_dim
    }

    fn image_size(&self) -> usize {
        self.run.model.encoder.image_size
    }

    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        match (self.run.model.kind, self.run.model.variant) {
            (ModelKind::FastLewm, _) => 1,
            (ModelKind::Lewm, Variant::LongAction) => blocks / self.blocks_per_output(),
            (ModelKind::Lewm, _) => blocks,
        }
    }

    fn blocks_per_output(&self) -> usize {
        self.run.model.block_steps() / self.run.model.frameskip
    }

    fn encode(&mut self, frames: &[u8], n: usize) -> Vec<f32> {
        let s = self.image_size();
        let t = frames_tensor(frames[..n * s * s * 3].to_vec(), [n, s, s, 3], &self.device);
        to_vec(self.model.encode(t).expect("frames of the model's size"))
    }

    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Vec<f32> {
        let d = self.latent_dim();
        let rows = z.len() / d;
        let z = Tensor::<2>::from_data(TensorData::new(z.to_vec(), [rows, d]), &self.device);
        let z = if rows == 1 && batch > 1 {
            z.repeat_dim(0, batch)
        } else {
            z
        };
        let a = Tensor::<3>::from_data(
            TensorData::new(blocks.to_vec(), [batch, nblocks, self.block_dim()]),
            &self.device,
        );
        to_vec(self.model.predict(z, a).expect("planner shapes"))
    }
}
