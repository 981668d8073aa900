//! `fastlewm bench train`: training throughput (clips per second) of the trainer's own step
//! (`fastlewm_train::train_step`: loss, backward, global clipping, AdamW) for LeWM and
//! Fast-LeWM at a preset, optionally side by side with the PyTorch reference
//! (`crates/bench/pytorch/train_bench.py`, eager and torch.compile) on the same real clip batch,
//! interleaved round by round.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use burn::prelude::*;
use fastlewm_data::{ClipSampler, CollectConfig, Dataset, collect};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_train::{StepResult, TrainConfig, batch_tensors, cpu_device, optimizer, train_step};
use serde::Deserialize;

use crate::machine::{announce_round, fp32_peak_gflops, loadavg};
use crate::stats::{Spread, spread};
use crate::torch_ref::{self, ScriptWorker, TORCH_ENGINES};
use crate::write_json;

#[derive(clap::Args)]
pub struct Args {
    /// Size preset (`small`: 64 px frames, the CPU training preset).
    #[arg(long, default_value = "small")]
    pub preset: String,
    /// Clips per batch (the paper trains with 128, docs/model.md §2.6; 32 keeps a CPU step to seconds).
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Timed optimizer steps per (round, model, engine).
    #[arg(long, default_value_t = 3)]
    pub steps: usize,
    /// Timed rounds after the warm-up round.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Models to time, in this order.
    #[arg(long, value_delimiter = ',', default_value = "lewm,fast-lewm")]
    pub model: Vec<String>,
    /// Also run the PyTorch reference (eager and torch.compile), interleaved with ours; sets
    /// up .cache/torch-venv on first use.
    #[arg(long)]
    pub compare_torch: bool,
    /// Write the measurements as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Where our trainer runs: `cpu`, `wgpu`, `wgpu:N`, `auto` (a GPU needs the `wgpu` build,
    /// docs/gpu.md).
    #[arg(long, default_value = "cpu")]
    pub device: fastlewm_model::DeviceChoice,
    /// The PyTorch reference's device with --compare-torch: `cpu`, `cuda`, `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub torch_device: String,
}

/// One model's set-up, the same for every engine.
struct TrainModel {
    name: &'static str,
    config: ModelConfig,
    model: Option<WorldModel>,
    optim: burn::optim::ModuleOptimizer,
    frames: Tensor<5, Int>,
    actions: Tensor<3>,
    /// The batch as written for the torch script: (frames file, actions file, steps, block dim).
    files: (PathBuf, PathBuf, usize, usize),
    parameters: BTreeMap<String, usize>,
}

/// One timed (round, model, engine): per-step seconds and losses.
#[derive(Debug, Default, Deserialize)]
struct Steps {
    step_s: Vec<f64>,
    loss: Vec<f64>,
    #[serde(default)]
    note: Option<String>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Reply {
    Steps(Steps),
    Error { error: String },
}

#[derive(Deserialize)]
struct TorchTrainModel {
    model: String,
    parameters: BTreeMap<String, usize>,
    total: usize,
    flop_per_step: f64,
}

#[derive(Deserialize)]
struct Ready {
    torch: String,
    threads: usize,
    #[serde(default)]
    device: String,
    models: Vec<TorchTrainModel>,
}

fn model_kind(name: &str) -> anyhow::Result<(ModelKind, &'static str)> {
    match name {
        "lewm" => Ok((ModelKind::Lewm, "lewm")),
        "fast-lewm" => Ok((ModelKind::FastLewm, "fast-lewm")),
        other => anyhow::bail!("--model {other}: unknown (known: lewm, fast-lewm)"),
    }
}

/// A small real Two-Room dataset at `image_size` px (expert policy), enough for `batch` clips
/// of every model.
fn collect_clips(dir: &Path, image_size: usize, batch: usize) -> anyhow::Result<Dataset> {
    let cfg = CollectConfig {
        env: "two-room".into(),
        policy: fastlewm_env::policy_names("two-room")?[0].to_string(),
        episodes: batch.div_ceil(8).max(4),
        image_size,
        seed: 7,
        max_steps: None,
        full_length: false,
        out: dir.to_path_buf(),
        overwrite: true,
    };
    collect(&cfg, |_, _| {})?;
    Ok(Dataset::open(dir)?)
}

fn write_bytes(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("{}", path.display()))
}

fn setup(
    (kind, name): (ModelKind, &'static str),
    preset: &str,
    batch: usize,
    ds: &Dataset,
    dir: &Path,
    device: &Device,
) -> anyhow::Result<TrainModel> {
    let config = ModelConfig::preset(preset, kind, ds.action_dim())?;
    if config.encoder.image_size != ds.image_size() {
        anyhow::bail!("preset {preset} takes {} px frames", config.encoder.image_size);
    }
    let stats = ds.action_stats()?;
    let index = fastlewm_data::ClipIndex::new(
        ds,
        &(0..ds.episodes()).collect::<Vec<_>>(),
        config.clip_frames(),
        config.block_steps(),
    );
    if index.len() < batch {
        anyhow::bail!(
            "{}: only {} clips for a batch of {batch}",
            ds.dir.display(),
            index.len()
        );
    }
    let clips = ClipSampler::new(index, batch, 0).batch(ds, &stats, 0);
    let frames_file = dir.join(format!("{name}-frames.u8"));
    let actions_file = dir.join(format!("{name}-actions.f32"));
    write_bytes(&frames_file, &clips.frames)?;
    let action_bytes: Vec<u8> = clips.actions.iter().flat_map(|a| a.to_le_bytes()).collect();
    write_bytes(&actions_file, &action_bytes)?;
    let files = (frames_file, actions_file, clips.steps, clips.block_dim);
    // Initialised on the CPU's generator and moved, as the trainer does.
    cpu_device().seed(0);
    let model = WorldModel::new(&config, &cpu_device())?.on_device(device)?;
    let parameters = model.parameter_counts().parts;
    let (frames, actions) = batch_tensors(clips, device);
    let train = TrainConfig::paper_defaults(batch, 1, 0);
    Ok(TrainModel {
        name,
        optim: optimizer(&train),
        config,
        model: Some(model),
        frames,
        actions,
        files,
        parameters,
    })
}

/// `steps` optimizer steps of our trainer on the fixed batch, at the paper's lr and clip (docs/model.md §2.6).
fn burn_steps(m: &mut TrainModel, steps: usize, seed: u64, device: &Device) -> Result<Steps, String> {
    let train = TrainConfig::paper_defaults(m.frames.dims()[0], 1, 0);
    let mut out = Steps::default();
    for s in 0..steps {
        cpu_device().seed(seed * 1000 + s as u64);
        device.seed(seed * 1000 + s as u64);
        let model = m.model.take().ok_or("the model was lost in a failed step")?;
        let t0 = Instant::now();
        let r = train_step(
            model,
            &mut m.optim,
            m.frames.clone(),
            m.actions.clone(),
            train.lr,
            train.grad_clip,
        )
        .map_err(|e| e.to_string())?;
        // A GPU queues the optimizer's update: the step ends when the device has run it.
        device.sync().map_err(|e| format!("the device failed: {e:?}"))?;
        match r {
            StepResult::Updated(model, loss) => {
                out.step_s.push(t0.elapsed().as_secs_f64());
                out.loss.push(loss.total as f64);
                m.model = Some(*model);
            }
            StepResult::NonFinite(v) => return Err(format!("non-finite loss {v}")),
        }
    }
    Ok(out)
}

struct TorchTrain {
    worker: ScriptWorker,
    ready: Ready,
}

/// Starts the torch script on the same batch files and checks its parameter counts against
/// ours, part by part.
fn start_torch(python: &Path, models: &[TrainModel], batch: usize, device: &str) -> anyhow::Result<TorchTrain> {
    let mut args: Vec<OsString> = vec!["--threads".into(), "2".into(), "--device".into(), device.into()];
    let mut jobs = Vec::new();
    for m in models {
        let (frames, actions, steps, block_dim) = &m.files;
        let job = serde_json::json!({
            "config": m.config, "batch": batch, "steps": steps, "image_size": m.config.encoder.image_size,
            "block_dim": block_dim, "frames": frames, "actions": actions,
        });
        let path = torch_ref::temp_json(&format!("train-job-{}", m.name), &job)?;
        args.extend(["--job".into(), path.clone().into()]);
        jobs.push(path);
    }
    let started = ScriptWorker::start(python, &torch_ref::train_script_path(), &args);
    for p in &jobs {
        let _ = std::fs::remove_file(p);
    }
    let (worker, line) = started?;
    let ready: Ready =
        serde_json::from_str(&line).with_context(|| format!("bad ready line from the torch script: {line}"))?;
    for m in models {
        let t = ready
            .models
            .iter()
            .find(|t| t.model == m.name)
            .ok_or_else(|| anyhow::anyhow!("the torch script did not build {}", m.name))?;
        torch_ref::check_counts(m.name, &m.parameters, &t.parameters, t.total)?;
    }
    Ok(TorchTrain { worker, ready })
}

impl TorchTrain {
    fn steps(&mut self, model: &str, engine: &str, steps: usize, seed: u64) -> anyhow::Result<Result<Steps, String>> {
        let req = serde_json::json!({ "model": model, "engine": engine, "steps": steps, "seed": seed });
        let line = self.worker.ask(&req, &format!("training {model} on {engine}"))?;
        Ok(
            match serde_json::from_str(&line).with_context(|| format!("bad reply from the torch script: {line}"))? {
                Reply::Steps(s) => Ok(s),
                Reply::Error { error } => Err(error),
            },
        )
    }

    fn flop_per_step(&self, model: &str) -> Option<f64> {
        self.ready
            .models
            .iter()
            .find(|t| t.model == model)
            .map(|t| t.flop_per_step)
    }
}

/// The measured figures of one (model, engine), or why it could not run.
struct Outcome {
    model: &'static str,
    engine: &'static str,
    result: Result<(Spread, f64, f64), String>,
    note: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let batch = a.batch.max(1);
    let steps = a.steps.max(1);
    let repeats = a.repeats.max(1);
    let image_size = ModelConfig::preset(&a.preset, ModelKind::Lewm, 2)?.encoder.image_size;
    let kinds = a
        .model
        .iter()
        .map(|n| model_kind(n))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let work = tempfile::Builder::new().prefix("fastlewm-bench-train").tempdir()?;
    eprintln!("collecting Two-Room clips at {image_size} px ...");
    let ds = collect_clips(&work.path().join("data"), image_size, batch)?;
    let compute = crate::open_device(a.device)?;
    let device = compute.device.clone().autodiff();
    let burn = if compute.is_cpu() { "burn" } else { "burn-wgpu" };
    let mut models = kinds
        .into_iter()
        .map(|k| setup(k, &a.preset, batch, &ds, work.path(), &device))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut torch = if a.compare_torch {
        Some(start_torch(
            &torch_ref::ensure_venv()?,
            &models,
            batch,
            &a.torch_device,
        )?)
    } else {
        None
    };
    let engines: Vec<&'static str> = std::iter::once(burn)
        .chain(torch.iter().flat_map(|_| TORCH_ENGINES))
        .collect();
    let load_start = loadavg();
    println!(
        "preset {}, batch {batch} clips, {steps} steps x {repeats} rounds per engine, fp32{}; load average {load_start}",
        a.preset,
        torch.as_ref().map_or(String::new(), |t| format!(
            "; torch {} ({} threads, on {})",
            t.ready.torch, t.ready.threads, t.ready.device
        ))
    );
    for m in &models {
        println!(
            "{}: {} parameters{}, clips of {} frames",
            m.name,
            m.parameters.values().sum::<usize>(),
            if torch.is_some() {
                ", identical in torch part by part"
            } else {
                ""
            },
            m.files.2
        );
    }
    let mut timed: BTreeMap<(usize, usize), Vec<f64>> = BTreeMap::new();
    let mut losses: BTreeMap<(usize, usize), Vec<f64>> = BTreeMap::new();
    let mut errors: BTreeMap<(usize, usize), String> = BTreeMap::new();
    let mut notes: BTreeMap<(usize, usize), String> = BTreeMap::new();
    for round in 0..=repeats {
        announce_round(round, repeats);
        for (mi, m) in models.iter_mut().enumerate() {
            for (ei, &engine) in engines.iter().enumerate() {
                if errors.contains_key(&(mi, ei)) {
                    continue;
                }
                let r = match (engine, torch.as_mut()) {
                    (e, _) if e == burn => burn_steps(m, steps, round as u64, &device),
                    (e, Some(t)) => t.steps(m.name, e, steps, round as u64)?,
                    (e, None) => Err(format!("{e} needs --compare-torch")),
                };
                match r {
                    Ok(s) => {
                        if let Some(n) = s.note {
                            notes.insert((mi, ei), n);
                        }
                        losses.entry((mi, ei)).or_default().extend(&s.loss);
                        if round > 0 {
                            timed.entry((mi, ei)).or_default().extend(s.step_s);
                        }
                    }
                    Err(e) => {
                        eprintln!("{} on {engine}: {e}", m.name);
                        errors.insert((mi, ei), e);
                    }
                }
            }
        }
    }
    let load_end = loadavg();
    let mut outcomes = Vec::new();
    for (mi, m) in models.iter().enumerate() {
        let flop = torch.as_ref().and_then(|t| t.flop_per_step(m.name)).unwrap_or(f64::NAN);
        for (ei, &engine) in engines.iter().enumerate() {
            let result = match (errors.get(&(mi, ei)), timed.get(&(mi, ei))) {
                (Some(e), _) => Err(e.clone()),
                (None, Some(s)) => {
                    let l = &losses[&(mi, ei)];
                    Ok((spread(s.iter().copied()), l[0], l[l.len() - 1]))
                }
                (None, None) => Err("no timed step".into()),
            };
            outcomes.push((
                Outcome {
                    model: m.name,
                    engine,
                    result,
                    note: notes.get(&(mi, ei)).cloned(),
                },
                flop,
            ));
        }
    }
    let on_cpu = |engine: &str| match engine {
        "burn-wgpu" => false,
        e if e.starts_with("torch") => a.torch_device == "cpu",
        _ => true,
    };
    print_table(&outcomes, batch, &on_cpu);
    println!("load average before {load_start}, after {load_end}");
    if let Some(path) = &a.json {
        let results: Vec<serde_json::Value> = outcomes.iter().map(|(o, f)| outcome_json(o, *f, batch)).collect();
        let value = serde_json::json!({
            "peak_gflops": fp32_peak_gflops(), "preset": a.preset, "batch": batch, "steps": steps, "repeats": repeats,
            "torch": torch.as_ref().map(|t| t.ready.torch.clone()),
            "device": compute.description, "torch_device": torch.as_ref().map(|t| t.ready.device.clone()),
            "loadavg_start": load_start, "loadavg_end": load_end,
            "parameters": models.iter().map(|m| (m.name, m.parameters.values().sum::<usize>())).collect::<BTreeMap<_, _>>(),
            "results": results,
        });
        write_json(path, &value)?;
    }
    Ok(())
}

fn outcome_json(o: &Outcome, flop: f64, batch: usize) -> serde_json::Value {
    match &o.result {
        Err(e) => serde_json::json!({ "model": o.model, "engine": o.engine, "error": e }),
        Ok((step, first, last)) => serde_json::json!({
            "model": o.model, "engine": o.engine,
            "step_s_median": step.median, "step_s_min": step.min, "step_s_max": step.max,
            "clips_per_s": batch as f64 / step.median,
            "gflop_per_step": if flop.is_finite() { Some(flop / 1e9) } else { None },
            "gflops": if flop.is_finite() { Some(flop / 1e9 / step.median) } else { None },
            "loss_first": first, "loss_last": last, "note": o.note,
        }),
    }
}

/// The table: step time, clips/s, FLOP rate (torch-counted FLOPs of one step), and the ratio to
/// torch eager; losses show every engine trains.
fn print_table(outcomes: &[(Outcome, f64)], batch: usize, on_cpu: &dyn Fn(&str) -> bool) {
    println!(
        "| model | engine | step (s): median [min, max] | clips/s | GFLOP / step | GFLOP/s | % of fp32 peak | vs torch-eager | loss first -> last |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (o, flop) in outcomes {
        match &o.result {
            Err(e) => println!("| {} | {} | error: {e} | | | | | | |", o.model, o.engine),
            Ok((step, first, last)) => {
                let eager = outcomes
                    .iter()
                    .find(|(e, _)| e.model == o.model && e.engine == "torch-eager")
                    .and_then(|(e, _)| e.result.as_ref().ok());
                let vs = eager.map_or("-".into(), |(e, _, _)| format!("{:.2}x", e.median / step.median));
                let (gflop, rate, pct) = if flop.is_finite() {
                    let r = flop / 1e9 / step.median;
                    (
                        format!("{:.1}", flop / 1e9),
                        format!("{r:.0}"),
                        if on_cpu(o.engine) {
                            format!("{:.0}%", 100.0 * r / fp32_peak_gflops())
                        } else {
                            "-".into()
                        },
                    )
                } else {
                    ("-".into(), "-".into(), "-".into())
                };
                println!(
                    "| {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} | {gflop} | {rate} | {pct} | {vs} | {first:.4} -> {last:.4} |",
                    o.model,
                    o.engine,
                    step.median,
                    step.min,
                    step.max,
                    batch as f64 / step.median,
                );
            }
        }
    }
    for (o, _) in outcomes.iter().filter(|(o, _)| o.note.is_some()) {
        println!("{} on {}: {}", o.model, o.engine, o.note.as_deref().unwrap_or_default());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::process::{Command, Stdio};

    /// The reference's SIGReg is the statistic of docs/model.md §2.5 as ours computes it, on the same latents and
    /// projections (needs the reference Python: fastlewm-testkit).
    #[test]
    fn torch_sigreg_matches_ours() {
        let Some(python) = fastlewm_testkit::reference_python("import torch, numpy; torch.__version__", "torch") else {
            return;
        };
        let (t, b, d, k) = (3, 16, 6, 5);
        let z: Vec<f32> = (0..t * b * d)
            .map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 1.5)
            .collect();
        let mut a: Vec<f32> = (0..d * k).map(|i| ((i * 53 % 89) as f32 / 44.0) - 1.0).collect();
        for j in 0..k {
            let norm = (0..d).map(|r| a[r * k + j].powi(2)).sum::<f32>().sqrt();
            (0..d).for_each(|r| a[r * k + j] /= norm);
        }
        let device = cpu_device();
        let zt = Tensor::<3>::from_data(burn::tensor::TensorData::new(z.clone(), [t, b, d]), &device);
        let at = Tensor::<2>::from_data(burn::tensor::TensorData::new(a.clone(), [d, k]), &device);
        let ours = fastlewm_model::sigreg::sigreg(zt, at).into_scalar::<f32>() as f64;
        let script = "import json, sys, torch\n\
            sys.path.insert(0, sys.argv[1])\n\
            from train_bench import sigreg\n\
            d = json.load(sys.stdin)\n\
            z = torch.tensor(d['z']).view(d['t'], d['b'], d['d'])\n\
            a = torch.tensor(d['a']).view(d['d'], d['k'])\n\
            print(float(sigreg(z, a)))\n";
        let dir = torch_ref::project_root().join("crates/bench/pytorch");
        let mut child = Command::new(&python)
            .args(["-c", script])
            .arg(&dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let input = serde_json::json!({ "z": z, "a": a, "t": t, "b": b, "d": d, "k": k });
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.to_string().as_bytes())
            .unwrap();
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success());
        let theirs: f64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
        assert!(ours > 0.1, "{ours}");
        assert!((ours - theirs).abs() <= 1e-5 * ours, "ours {ours} vs torch {theirs}");
    }

    /// The script trains the tiny models on our batch files with our parameter counts.
    #[test]
    fn torch_reference_trains_on_our_batch() {
        let Some(python) = fastlewm_testkit::reference_python("import torch, numpy; torch.__version__", "torch") else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        let ds = collect_clips(&tmp.path().join("data"), 64, 2).unwrap();
        let device = cpu_device().autodiff();
        let models: Vec<TrainModel> = ["lewm", "fast-lewm"]
            .into_iter()
            .map(|n| setup(model_kind(n).unwrap(), "tiny", 2, &ds, tmp.path(), &device).unwrap())
            .collect();
        let mut torch = start_torch(&python, &models, 2, "cpu").unwrap();
        for m in &models {
            let s = torch.steps(m.name, "torch-eager", 2, 1).unwrap().unwrap();
            assert_eq!(s.step_s.len(), 2);
            assert!(s.loss.iter().all(|l| l.is_finite()) && s.loss[0] != s.loss[1], "{s:?}");
            assert!(torch.flop_per_step(m.name).unwrap() > 0.0);
        }
        assert!(torch.steps("lewm", "torch-jit", 1, 1).unwrap().is_err());
    }
}
