//! fastlewm-bench: the benchmark laboratory behind `fastlewm bench`. Env throughput, whole
//! CEM plans per engine, training steps, and the side-by-side against the PyTorch reference
//! (`torch/`: the same models in PyTorch, run from a venv under `.cache/`). The machine's fp32
//! peak is measured, not assumed (`machine`). Nothing in the product depends on this crate
//! except the CLI's thin `bench` subcommand.
//!
//! Reading order: `stats` (medians) -> `machine` (peak, load) -> `timing` (one plan timed) ->
//! `plan` (plans per engine) -> `torch_ref` (the PyTorch worker) -> `compare` (side by side) ->
//! `train` (training throughput).

use std::path::Path;

pub mod compare;
pub mod env;
pub mod machine;
pub mod plan;
pub mod stats;
pub mod timing;
pub mod torch_ref;
pub mod train;

pub use machine::fp32_peak_gflops;
pub use timing::{PlanTimes, time_plan};

use fastlewm_engine::{EngineKind, Precision};
use fastlewm_model::{ComputeDevice, DeviceChoice};

/// One engine to time: its implementation and number format.
pub(crate) type Engine = (EngineKind, Precision);

/// Where an engine runs: the fused engine always on the CPU, burn's forward on `--device`.
pub(crate) fn engine_device(engine: EngineKind, device: &ComputeDevice) -> ComputeDevice {
    match engine {
        EngineKind::Fused => ComputeDevice::cpu(),
        EngineKind::Burn => device.clone(),
    }
}

/// An engine's row name: `burn-wgpu` for burn on a GPU, else the engine's own name.
pub(crate) fn engine_label((engine, precision): Engine, device: &ComputeDevice) -> &'static str {
    match engine {
        EngineKind::Burn if !device.is_cpu() => "burn-wgpu",
        _ => engine.name(precision),
    }
}

/// Opens `--device` for a benchmark and says what it is.
pub(crate) fn open_device(choice: DeviceChoice) -> anyhow::Result<ComputeDevice> {
    let d = fastlewm_model::device::open(choice).map_err(anyhow::Error::msg)?;
    if !d.is_cpu() {
        println!("device: {}", d.description);
    }
    Ok(d)
}

/// One `bench plan` request: the engines to time, the CEM budget, the repeats, where the JSON
/// goes; `preset` labels the rows ("run" for trained runs).
#[derive(Clone, Copy)]
pub(crate) struct PlanRequest<'a> {
    pub preset: &'a str,
    pub engines: &'a [Engine],
    pub repeats: usize,
    pub samples: usize,
    pub iterations: usize,
    pub json: Option<&'a Path>,
    /// Where burn's engine runs (the fused one is the CPU's).
    pub device: &'a ComputeDevice,
    /// The PyTorch reference's device (`cpu`, `cuda`) with `--compare-torch`.
    pub torch_device: &'a str,
}

#[derive(clap::Subcommand)]
pub enum Command {
    /// Env step + render throughput (one core), median over repeats.
    Env {
        #[arg(long, default_value = "two-room")]
        env: String,
        /// Image sizes to render at.
        #[arg(long, value_delimiter = ',', default_value = "64,224")]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 20000)]
        steps: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Time full CEM plans (300 x 30, H = 5) for LeWM and Fast-LeWM at a preset, with
    /// freshly initialised weights: dynamics vs whole solve, median and spread, and the ratio.
    Plan {
        /// Size preset (default: tiny; paper with --compare-torch).
        #[arg(long)]
        preset: Option<String>,
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        #[arg(long, default_value_t = 300)]
        samples: usize,
        #[arg(long, default_value_t = 30)]
        iterations: usize,
        /// Engines to time, in this order: `fused`, `burn`.
        #[arg(long, value_delimiter = ',', default_value = "fused,burn")]
        engine: Vec<EngineKind>,
        /// Number formats of the fused engine to time, in this order: `fp32`, `bf16` (AMX);
        /// burn runs fp32 only.
        #[arg(long, value_delimiter = ',', default_value = "fp32")]
        precision: Vec<Precision>,
        /// Write the measurements as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Also run the PyTorch reference (crates/bench/pytorch, eager and torch.compile), interleaved
        /// with the engines above; sets up .cache/torch-venv on first use.
        #[arg(long)]
        compare_torch: bool,
        /// Time these trained (or imported, e.g. `import-lewm`) runs instead of fresh models
        /// at a preset (repeat the flag); frames come from the run's own env.
        #[arg(long, conflicts_with_all = ["preset", "compare_torch"])]
        run: Vec<std::path::PathBuf>,
        /// Where burn's engine runs: `cpu`, `wgpu`, `wgpu:N`, `auto` (the fused engine is the
        /// CPU's; a GPU needs the `wgpu` build, docs/gpu.md).
        #[arg(long, default_value = "cpu")]
        device: DeviceChoice,
        /// The PyTorch reference's device with --compare-torch: `cpu`, `cuda`, `cuda:N`.
        #[arg(long, default_value = "cpu")]
        torch_device: String,
    },
    /// Training throughput (clips/s) of the trainer's step for LeWM and Fast-LeWM at a preset
    /// (default small), median over rounds; `--compare-torch` adds the PyTorch reference.
    Train(crate::train::Args),
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Env {
            env,
            image_size,
            steps,
            repeats,
        } => env::bench_env(&env, &image_size, steps, repeats),
        Command::Train(a) => train::run(a),
        Command::Plan {
            preset,
            repeats,
            samples,
            iterations,
            engine,
            precision,
            json,
            compare_torch,
            run,
            device,
            torch_device,
        } => {
            let device = open_device(device)?;
            let engine = engine_list(&engine, &precision);
            let preset = preset.unwrap_or_else(|| if compare_torch { "paper" } else { "tiny" }.into());
            let req = PlanRequest {
                preset: &preset,
                engines: &engine,
                repeats,
                samples,
                iterations,
                json: json.as_deref(),
                device: &device,
                torch_device: &torch_device,
            };
            if !run.is_empty() {
                let setups = run
                    .iter()
                    .map(|r| plan::run_setup(r, samples, iterations))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                plan::bench_setups(setups, PlanRequest { preset: "run", ..req })
            } else if compare_torch {
                compare::compare_plan(req)
            } else {
                plan::bench_plan(req)
            }
        }
    }
}

/// Every (engine, precision) to time, engine-major, without repeats: burn only in fp32.
fn engine_list(engines: &[EngineKind], precisions: &[Precision]) -> Vec<Engine> {
    let mut out = Vec::new();
    for &e in engines {
        for &p in precisions {
            let pair = match e {
                EngineKind::Burn => (e, Precision::F32),
                EngineKind::Fused => (e, p),
            };
            if !out.contains(&pair) {
                out.push(pair);
            }
        }
    }
    out
}

/// Writes JSON through a temporary name, so a reader never sees half a file.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| anyhow::anyhow!("{}: {e}", parent.display()))?;
    }
    fastlewm_train::run::write_atomic(path, text.as_bytes())?;
    Ok(())
}
