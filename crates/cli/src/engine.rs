//! Loading a run for planning, through the fused CPU engine (default) or burn's forward.

use std::path::Path;

use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_engine::{Engine, Precision};
use fastlewm_model::{ModelConfig, ModelKind, Variant, WorldModel, frames_tensor};
use fastlewm_plan::PlanningModel;
use fastlewm_train::{RunConfig, RunDir, cpu_device};

/// Which inference path the planner runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EngineKind {
    /// The fused fp32 CPU engine (crates/engine).
    Fused,
    /// burn's own forward on the flex backend (the reference).
    Burn,
    /// The fused engine with its dynamics in bf16 on AMX (opt-in; an error without AMX).
    FusedBf16,
}

impl EngineKind {
    pub fn name(self) -> &'static str {
        match self {
            EngineKind::Fused => "fastlewm",
            EngineKind::Burn => "burn",
            EngineKind::FusedBf16 => "fastlewm-bf16",
        }
    }
}

/// Arithmetic of the planning dynamics (`--precision`): fp32, or bf16 on AMX through the fused
/// engine (the same as `--engine fused-bf16`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum PrecisionArg {
    #[default]
    Fp32,
    Bf16,
}

impl EngineKind {
    /// This engine at `precision`: bf16 turns the fused engine into its bf16 form; burn has none.
    pub fn at(self, precision: PrecisionArg) -> anyhow::Result<EngineKind> {
        match (self, precision) {
            (_, PrecisionArg::Fp32) => Ok(self),
            (EngineKind::Fused | EngineKind::FusedBf16, PrecisionArg::Bf16) => Ok(EngineKind::FusedBf16),
            (EngineKind::Burn, PrecisionArg::Bf16) => {
                anyhow::bail!("--precision bf16: only the fused engine has a bf16 path (not --engine burn)")
            }
        }
    }
}

/// (model, variant) names as reports print them.
pub fn model_names(c: &ModelConfig) -> (&'static str, &'static str) {
    let kind = match c.kind {
        ModelKind::Lewm => "lewm",
        ModelKind::FastLewm => "fast-lewm",
    };
    let variant = match c.variant {
        Variant::Full => "full",
        Variant::TerminalOnly => "terminal-only",
        Variant::NoStateToken => "no-state-token",
        Variant::LongAction => "long-action",
    };
    (kind, variant)
}

/// A run's config with its model on the chosen engine.
pub struct LoadedRun {
    pub run: RunConfig,
    pub model: Box<dyn PlanningModel>,
}

/// Wraps a burn model (plain device, eval mode) in the chosen engine.
pub fn planning_model(model: WorldModel, kind: EngineKind) -> anyhow::Result<Box<dyn PlanningModel>> {
    Ok(match kind {
        EngineKind::Fused => Box::new(Engine::from_model(&model)?),
        EngineKind::FusedBf16 => Box::new(Engine::from_model(&model)?.with_precision(Precision::Bf16)?),
        EngineKind::Burn => Box::new(BurnEngine {
            model,
            device: cpu_device(),
        }),
    })
}

/// Loads `RUN/config.json` and `RUN/model.safetensors` onto `kind`.
pub fn load_run(run_dir: &Path, kind: EngineKind) -> anyhow::Result<LoadedRun> {
    let dir = RunDir::new(run_dir);
    let run = dir.read_config()?;
    let model = WorldModel::load(&run.model, &dir.weights(), &cpu_device())?;
    Ok(LoadedRun {
        model: planning_model(model, kind)?,
        run,
    })
}

/// [`load_run`] for use on `ds`: the run must have been trained on the dataset's env.
pub fn load_run_for(run_dir: &Path, kind: EngineKind, ds: &fastlewm_data::Dataset) -> anyhow::Result<LoadedRun> {
    let loaded = load_run(run_dir, kind)?;
    anyhow::ensure!(
        loaded.run.env == ds.meta.env,
        "{}: dataset is {} but the run {} was trained on {}",
        ds.dir.display(),
        ds.meta.env,
        run_dir.display(),
        loaded.run.env
    );
    Ok(loaded)
}

/// burn's forward behind the planner interface.
pub struct BurnEngine {
    model: WorldModel,
    device: Device,
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 tensor data")
}

impl PlanningModel for BurnEngine {
    fn latent_dim(&self) -> usize {
        self.model.config().latent_dim
    }

    fn block_dim(&self) -> usize {
        self.model.config().frameskip * self.model.config().action_dim
    }

    fn image_size(&self) -> usize {
        self.model.config().encoder.image_size
    }

    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        match self.model.config().kind {
            ModelKind::FastLewm => 1,
            ModelKind::Lewm => blocks / self.blocks_per_output(),
        }
    }

    fn blocks_per_output(&self) -> usize {
        self.model.config().block_steps() / self.model.config().frameskip
    }

    fn encode(&mut self, frames: &[u8], n: usize) -> Vec<f32> {
        let s = self.image_size();
        let t = frames_tensor(frames[..n * s * s * 3].to_vec(), [n, s, s, 3], &self.device);
        to_vec(self.model.encode(t).expect("frames of the model's size"))
    }

    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Vec<f32> {
        let (z, a) = self.inputs(z, blocks, batch, nblocks);
        to_vec(self.model.predict(z, a).expect("planner shapes"))
    }

    fn predict_outputs(
        &mut self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: &[usize],
    ) -> Vec<f32> {
        let (z, a) = self.inputs(z, blocks, batch, nblocks);
        to_vec(self.model.predict_outputs(z, a, outputs).expect("planner shapes"))
    }
}

impl BurnEngine {
    /// Anchors (one row broadcast to every candidate, or one per candidate) and action blocks
    /// as tensors.
    fn inputs(&self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> (Tensor<2>, Tensor<3>) {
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
        (z, a)
    }
}
