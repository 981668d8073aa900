//! Loading a run for planning, through the fused CPU engine (default) or burn's forward.

use std::path::Path;

use fastlewm_engine::{EngineKind, Precision, planning_model, planning_model_with_gradients};
use fastlewm_infer::PlanningModel;
use fastlewm_model::WorldModel;
use fastlewm_train::{RunConfig, RunDir, cpu_device};

/// The inference path every model-running command takes: `--engine` and `--precision`.
#[derive(Clone, Copy, Debug, clap::Args)]
pub struct EngineChoice {
    /// Inference path: `fused` (the fused CPU engine) or `burn` (burn's forward, the reference).
    #[arg(long, default_value = "fused")]
    pub engine: EngineKind,
    /// Arithmetic of the planning dynamics: `fp32`, or `bf16` (fused engine on AMX; an error
    /// without it).
    #[arg(long, default_value = "fp32")]
    pub precision: Precision,
}

impl Default for EngineChoice {
    fn default() -> Self {
        EngineChoice {
            engine: EngineKind::Fused,
            precision: Precision::F32,
        }
    }
}

impl EngineChoice {
    /// The name reports give this choice (`fastlewm`, `fastlewm-bf16`, `burn`).
    pub fn name(self) -> &'static str {
        self.engine.name(self.precision)
    }
}

/// A run's config with its model on the chosen engine.
pub struct LoadedRun {
    pub run: RunConfig,
    pub model: Box<dyn PlanningModel>,
}

/// Loads `RUN/config.json` and `RUN/model.safetensors` onto `choice`, with terminal-cost
/// gradients when `gradients` (gradient planning).
fn load_run_with(run_dir: &Path, choice: EngineChoice, gradients: bool) -> anyhow::Result<LoadedRun> {
    let dir = RunDir::new(run_dir);
    let run = dir.read_config()?;
    let model = WorldModel::load(&run.model, &dir.weights(), &cpu_device())?;
    let model = if gradients {
        planning_model_with_gradients(model, choice.engine, choice.precision)?
    } else {
        planning_model(model, choice.engine, choice.precision)?
    };
    Ok(LoadedRun { model, run })
}

/// A run for use on `ds`: the run must have been trained on the dataset's env.
pub fn load_run_for(run_dir: &Path, choice: EngineChoice, ds: &fastlewm_data::Dataset) -> anyhow::Result<LoadedRun> {
    load_run_for_planner(run_dir, choice, ds, false)
}

/// [`load_run_for`], with gradients when the planner descends them.
pub fn load_run_for_planner(
    run_dir: &Path,
    choice: EngineChoice,
    ds: &fastlewm_data::Dataset,
    gradients: bool,
) -> anyhow::Result<LoadedRun> {
    let loaded = load_run_with(run_dir, choice, gradients)?;
    anyhow::ensure!(
        loaded.run.env == ds.meta.env,
        "{}: dataset is {} but the run {} was trained on {}",
        ds.dir.display(),
        ds.meta.env,
        run_dir.display(),
        loaded.run.env
    );
    anyhow::ensure!(
        loaded.model.image_size() == ds.image_size(),
        "{}: frames are {} px but the run {} encodes {} px",
        ds.dir.display(),
        ds.image_size(),
        run_dir.display(),
        loaded.model.image_size()
    );
    Ok(loaded)
}
