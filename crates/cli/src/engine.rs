//! Loading a run for planning, through the fused CPU engine (default) or burn's forward, on
//! the CPU or a GPU (`--device`).

use std::path::Path;

use fastlewm_engine::{EngineKind, Precision, planning_model, planning_model_with_gradients};
use fastlewm_infer::PlanningModel;
use fastlewm_model::{ComputeDevice, DeviceChoice, WorldModel};
use fastlewm_train::{RunConfig, RunDir, cpu_device};

/// Where a model runs (`--device`), for the commands that train.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct DeviceArg {
    /// `cpu` (burn flex), `wgpu` (the default GPU adapter), `wgpu:N` (the N-th adapter
    /// `fastlewm model-info --devices` lists) or `auto` (a GPU when one is found, else the CPU).
    /// GPU devices need a binary built with `--features wgpu` (docs/gpu.md).
    #[arg(long, default_value = "cpu")]
    pub device: DeviceChoice,
}

impl DeviceArg {
    /// Opens the device and says which it is on stderr when it is not the CPU.
    pub fn open(self) -> anyhow::Result<ComputeDevice> {
        open_device(self.device)
    }
}

/// [`DeviceArg::open`] for a bare choice.
pub fn open_device(choice: DeviceChoice) -> anyhow::Result<ComputeDevice> {
    let d = fastlewm_model::device::open(choice).map_err(anyhow::Error::msg)?;
    if choice != DeviceChoice::Cpu {
        eprintln!("device: {}", d.description);
    }
    Ok(d)
}

/// The inference path every model-running command takes: `--engine`, `--precision` and
/// `--device`.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct EngineChoice {
    /// Inference path: `fused` (the fused CPU engine; the default on the CPU) or `burn` (burn's
    /// forward: the reference on the CPU, the only path on a GPU and its default there).
    #[arg(long)]
    pub engine: Option<EngineKind>,
    /// Arithmetic of the planning dynamics: `fp32`, or `bf16` (fused engine on AMX; an error
    /// without it).
    #[arg(long, default_value = "fp32")]
    pub precision: Precision,
    #[command(flatten)]
    pub device: DeviceArg,
}

impl EngineChoice {
    /// The engine on `device`: as asked, else fused on the CPU and burn elsewhere.
    pub fn engine_on(self, device: &ComputeDevice) -> EngineKind {
        self.engine.unwrap_or(if device.is_cpu() {
            EngineKind::Fused
        } else {
            EngineKind::Burn
        })
    }

    /// The name reports give this choice on the CPU (`fastlewm`, `fastlewm-bf16`, `burn`).
    pub fn name(self) -> &'static str {
        self.engine.unwrap_or(EngineKind::Fused).name(self.precision)
    }
}

/// A run's config with its model on the chosen engine and device.
pub struct LoadedRun {
    pub run: RunConfig,
    pub model: Box<dyn PlanningModel>,
    /// The engine's report name (`fastlewm`, `fastlewm-bf16`, `burn`).
    pub engine: &'static str,
    /// Where the model runs; its `description` is what reports record.
    pub device: ComputeDevice,
}

/// Loads `RUN/config.json` and `RUN/model.safetensors` onto `choice`, with terminal-cost
/// gradients when `gradients` (gradient planning).
fn load_run_with(run_dir: &Path, choice: EngineChoice, gradients: bool) -> anyhow::Result<LoadedRun> {
    let dir = RunDir::new(run_dir);
    let run = dir.read_config()?;
    let model = WorldModel::load(&run.model, &dir.weights(), &cpu_device())?;
    // Refused before a GPU is opened, so the error is the only line (`auto` is checked by the
    // engine once it has resolved).
    if choice.engine == Some(EngineKind::Fused) && matches!(choice.device.device, DeviceChoice::Wgpu(_)) {
        anyhow::bail!(
            "--engine fused runs on the CPU only: use --engine burn (the default off the CPU) with --device {}",
            choice.device.device
        );
    }
    let device = choice.device.open()?;
    let engine = choice.engine_on(&device);
    let model = if gradients {
        planning_model_with_gradients(model, engine, choice.precision, &device.device)?
    } else {
        planning_model(model, engine, choice.precision, &device.device)?
    };
    Ok(LoadedRun {
        model,
        run,
        engine: engine.name(choice.precision),
        device,
    })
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
    if let Some(sim) = &loaded.run.simulator {
        anyhow::ensure!(
            ds.meta.simulator == fastlewm_data::IMPORTED || *sim == ds.meta.simulator,
            "{}: dataset comes from simulator '{}' but the run {} was trained on '{sim}' data",
            ds.dir.display(),
            ds.meta.simulator,
            run_dir.display()
        );
    }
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
