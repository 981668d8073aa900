//! The training loop: seeded, resumable exactly, checkpointed atomically.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_data::{ActionStats, ClipBatch, ClipIndex, ClipSampler, Dataset, split_episodes};
use fastlewm_model::{ModelConfig, ModelError, ModelKind, WorldModel};

use crate::TrainError;
use crate::clip::clip_global_norm;
use crate::run::{ClipLengths, RUN_FORMAT_VERSION, ResumeState, RunConfig, RunDir, TrainConfig, write_atomic};
use crate::schedule::learning_rate;

/// What one logged training step reports.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepMetrics {
    pub step: u64,
    pub epoch: u64,
    pub loss: f32,
    pub prediction: f32,
    pub sigreg: f32,
    pub lr: f64,
    pub grad_norm: f64,
    pub samples_per_s: f64,
}

/// Validation losses (model in eval mode: BatchNorm running stats, no dropout).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ValMetrics {
    pub step: u64,
    pub loss: f32,
    pub prediction: f32,
    pub sigreg: f32,
    pub batches: usize,
}

/// Receives progress; the CLI draws its bar from it.
pub trait Observer {
    fn start(&mut self, _first_step: u64, _total_steps: u64) {}
    fn step(&mut self, _m: &StepMetrics) {}
    fn validation(&mut self, _v: &ValMetrics) {}
    fn checkpoint(&mut self, _step: u64) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// What a finished (or stopped) run reports.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub steps: u64,
    pub last: StepMetrics,
    pub val: Option<ValMetrics>,
    pub train_clips: usize,
    pub val_clips: usize,
}

/// Everything `train` needs.
#[derive(Debug, Clone)]
pub struct TrainRequest {
    pub model: ModelConfig,
    pub train: TrainConfig,
    /// Continue the run in `out` from its last checkpoint instead of starting one.
    pub resume: bool,
    /// Stop after this many steps of this invocation (the schedule still spans
    /// `train.total_steps`); used to test interrupted runs.
    pub stop_after: Option<u64>,
    /// Where the steps run (plain device; the trainer adds autodiff): [`cpu_device`] or a wgpu
    /// device from `fastlewm_model::device::open`. Not part of the run's config: a run may be
    /// resumed on another device.
    pub device: Device,
}

/// The CPU device (burn's flex backend): the default training device, and the one whose
/// generator draws every initial weight and SIGReg projection on any device.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// A per-step seed for the device RNG (dropout, SIGReg projections), so a resumed run draws
/// exactly what an uninterrupted one would have.
fn step_seed(seed: u64, step: u64) -> u64 {
    let mut z = seed ^ step.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z ^ (z >> 27)
}

/// Frames and action blocks of a clip batch as tensors on `device`.
pub fn batch_tensors(b: ClipBatch, device: &Device) -> (Tensor<5, Int>, Tensor<3>) {
    let s = b.image_size;
    let frames = Tensor::<5, Int>::from_data(TensorData::new(b.frames, [b.batch, b.steps, s, s, 3]), device);
    let actions = Tensor::<3>::from_data(TensorData::new(b.actions, [b.batch, b.steps, b.block_dim]), device);
    (frames, actions)
}

fn check_dataset(ds: &Dataset, model: &ModelConfig) -> Result<(), TrainError> {
    let meta = ds.dir.join("meta.json");
    if ds.action_dim() != model.action_dim {
        return Err(TrainError::file(
            &meta,
            format!(
                "action dim {} does not fit the model's {}",
                ds.action_dim(),
                model.action_dim
            ),
        ));
    }
    if ds.image_size() != model.encoder.image_size {
        return Err(TrainError::file(
            &meta,
            format!(
                "frames are {} px but the model's encoder takes {} px (preset {})",
                ds.image_size(),
                model.encoder.image_size,
                model.preset
            ),
        ));
    }
    Ok(())
}

/// Creates the run directory (or reopens it for `--resume`) and returns its config and the
/// step to start from.
/// On resume, `ds` must be the dataset the run trained on (by its metadata, wherever it now
/// lies), not merely one that fits the model: continuing on other data would silently change
/// the run. Runs written before the digest was kept are not checked.
fn check_same_dataset(ds: &Dataset, cfg: &RunConfig) -> Result<(), TrainError> {
    if cfg.dataset_digest.is_some_and(|d| d != dataset_digest(ds)) {
        return Err(TrainError::file(
            &ds.dir,
            format!(
                "is not the dataset this run trained on ({}): resume with that --data",
                cfg.dataset
            ),
        ));
    }
    Ok(())
}

/// FNV-1a of a dataset's metadata (env, policy, seed, sizes, counts, simulator). A native
/// dataset hashes as it did before datasets recorded their simulator, so runs on it still
/// resume.
pub fn dataset_digest(ds: &Dataset) -> u64 {
    let mut meta = serde_json::to_value(&ds.meta).expect("meta serialises");
    if ds.meta.simulator == fastlewm_data::NATIVE
        && let Some(m) = meta.as_object_mut()
    {
        m.remove("simulator");
    }
    crate::run::fnv1a(meta.to_string().as_bytes())
}

fn prepare_run(out: &Path, ds: &Dataset, req: &TrainRequest) -> Result<(RunConfig, u64), TrainError> {
    let run = RunDir::new(out);
    if req.resume {
        let cfg = run.read_config()?;
        cfg.train.validate().map_err(|e| TrainError::file(&run.config(), e))?;
        check_dataset(ds, &cfg.model)?;
        check_same_dataset(ds, &cfg)?;
        if !run.split().exists() {
            // A run from before split.json: its split is the same rule's, so record it.
            crate::split::RunSplit::of(&cfg, ds).write(&run)?;
        }
        let state_path = run.resume_state();
        if never_checkpointed(out) {
            // Killed before its first checkpoint: nothing to continue from, so it starts over.
            return Ok((cfg, 0));
        }
        let text = std::fs::read_to_string(&state_path).map_err(|e| TrainError::file(&state_path, e))?;
        let state: ResumeState =
            serde_json::from_str(&text).map_err(|e| TrainError::file(&state_path, format!("invalid: {e}")))?;
        if state.step > cfg.train.total_steps {
            return Err(TrainError::file(
                &state_path,
                format!(
                    "says step {} of a run of {} steps: not this run's checkpoint",
                    state.step, cfg.train.total_steps
                ),
            ));
        }
        if state.config_digest.is_some_and(|d| d != cfg.digest()) {
            return Err(TrainError::file(
                &state_path,
                "was written by a run with another config.json: not this run's checkpoint",
            ));
        }
        return Ok((cfg, state.step));
    }
    req.train.validate()?;
    check_dataset(ds, &req.model)?;
    if out.exists()
        && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true)
        && !never_checkpointed(out)
    {
        return Err(TrainError::file(
            out,
            "run directory exists and is not empty (pass --resume to continue it)",
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| TrainError::file(out, e))?;
    let cfg = RunConfig {
        format_version: RUN_FORMAT_VERSION,
        model: req.model.clone(),
        env: ds.meta.env.clone(),
        image_size: ds.image_size(),
        action_dim: ds.action_dim(),
        action_stats: ds.action_stats()?,
        dataset: ds.dir.display().to_string(),
        dataset_digest: Some(dataset_digest(ds)),
        simulator: Some(ds.meta.simulator.clone()),
        train: req.train.clone(),
        created_by: format!("fastlewm {}", env!("CARGO_PKG_VERSION")),
    };
    run.write_config(&cfg)?;
    crate::split::RunSplit::of(&cfg, ds).write(&run)?;
    Ok((cfg, 0))
}

/// A run directory that holds only what `train` writes before its first checkpoint
/// (`config.json`, `split.json`, `metrics.csv`): an interrupted start, which a rerun or `--resume` may start
/// over without anyone deleting it by hand.
fn never_checkpointed(out: &Path) -> bool {
    let run = RunDir::new(out);
    let Ok(entries) = std::fs::read_dir(out) else {
        return false;
    };
    run.config().is_file()
        && entries.flatten().all(|e| {
            matches!(
                e.file_name().to_str(),
                Some("config.json" | "metrics.csv" | "split.json")
            )
        })
}

/// The optimizer of a run: PyTorch's AdamW defaults (betas 0.9/0.999, eps 1e-8) with the run's
/// weight decay; clipping is global, done by hand in [`train_step`].
pub fn optimizer(t: &TrainConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(t.weight_decay as f32)
        .with_epsilon(1e-8)
        .init()
}

/// What one optimizer step computed, before the update.
#[derive(Debug, Clone, Copy)]
pub struct StepLoss {
    pub total: f32,
    pub prediction: f32,
    pub sigreg: f32,
    pub grad_norm: f64,
}

/// How one optimizer step ended.
pub enum StepResult {
    Updated(Box<WorldModel>, StepLoss),
    /// The loss was not finite; nothing was updated (the model is dropped: the run stops).
    NonFinite(f32),
}

/// One optimizer step on a batch: the loss (fresh SIGReg projections from the device RNG),
/// backward, global grad-norm clipping to `grad_clip`, AdamW at `lr`. The trainer's step and
/// the one `bench train` times.
pub fn train_step(
    model: WorldModel,
    optim: &mut ModuleOptimizer,
    frames: Tensor<5, Int>,
    actions: Tensor<3>,
    lr: f64,
    grad_clip: f64,
) -> Result<StepResult, ModelError> {
    let loss = model.loss(frames, actions)?;
    let total = loss.total.clone().into_scalar::<f32>();
    if !total.is_finite() {
        return Ok(StepResult::NonFinite(total));
    }
    let mut grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let grad_norm = clip_global_norm(&model, &mut grads, grad_clip);
    let model = optim.step(lr, model, grads);
    let out = StepLoss {
        total,
        prediction: loss.prediction.into_scalar::<f32>(),
        sigreg: loss.sigreg.into_scalar::<f32>(),
        grad_norm,
    };
    Ok(StepResult::Updated(Box::new(model), out))
}

/// Writes weights, the resumable state and the step, replacing the previous checkpoint only
/// once the new one is complete.
fn checkpoint(
    run: &RunDir,
    model: &WorldModel,
    optim: &ModuleOptimizer,
    step: u64,
    config_digest: u64,
) -> Result<(), TrainError> {
    // burn's BatchNorm keeps its newest running statistics as a pending per-thread update,
    // folded in when something reads them synced, and a saved record holds the folded value:
    // a save right after a training step would miss that step's update. `valid()` folds every
    // RunningState (shared with `model`), so the checkpoint and the final weights carry the
    // statistics the uninterrupted run goes on with, and a resumed run matches it bit for bit.
    let _ = model.valid();
    let staging =
        fastlewm_files::Staging::dir(&run.resume_dir()).map_err(|e| TrainError::file(&run.resume_dir(), e))?;
    let fresh = staging.path().to_path_buf();
    model
        .clone()
        .save_file(fresh.join("model.bpk"))
        .map_err(|e| TrainError::file(&fresh.join("model.bpk"), e))?;
    optim
        .to_record()
        .save(fresh.join("optimizer.bpk"))
        .map_err(|e| TrainError::file(&fresh.join("optimizer.bpk"), e))?;
    write_atomic(
        &fresh.join("state.json"),
        serde_json::to_string(&ResumeState {
            step,
            config_digest: Some(config_digest),
        })
        .expect("json")
        .as_bytes(),
    )?;
    model.save(&run.weights())?;
    staging.commit().map_err(|e| TrainError::file(&run.resume_dir(), e))
}

/// Training clip batches the BatchNorm statistics are recomputed from.
pub const CALIBRATION_BATCHES: usize = 8;

/// The model with its BatchNorm running statistics recomputed at its current weights from
/// the first [`CALIBRATION_BATCHES`] batches of a fixed order of the training clips (each
/// with its own dropout seed, so a resumed run calibrates exactly as an uninterrupted one),
/// the model on `base`'s autodiff device.
pub fn calibrate(
    model: WorldModel,
    ds: &Dataset,
    stats: &ActionStats,
    index: &ClipIndex,
    cfg: &TrainConfig,
    base: &Device,
) -> Result<WorldModel, TrainError> {
    let device = base.clone().autodiff();
    let mut sampler = ClipSampler::new(index.clone(), cfg.batch_size, cfg.seed ^ 0xca1b);
    let n = sampler.batches_per_epoch().clamp(1, CALIBRATION_BATCHES);
    // One batch in memory at a time (paper-size batches on a GPU are large).
    let seeded = (0..n).map(|i| {
        cpu_device().seed(step_seed(cfg.seed ^ 0xca1b, i as u64));
        base.seed(step_seed(cfg.seed ^ 0xca1b, i as u64));
        batch_tensors(sampler.batch(ds, stats, i as u64), &device)
    });
    Ok(model.calibrate_batch_norm(seeded)?)
}

/// Mean validation losses over the first `batches` batches of a fixed order.
pub fn validate(
    model: &WorldModel,
    ds: &Dataset,
    stats: &ActionStats,
    index: &ClipIndex,
    cfg: &TrainConfig,
    device: &Device,
    step: u64,
) -> Result<Option<ValMetrics>, TrainError> {
    if index.is_empty() {
        return Ok(None);
    }
    let eval = model.valid();
    let mut sampler = ClipSampler::new(index.clone(), cfg.batch_size, cfg.seed ^ 0x7a1);
    let n = sampler.batches_per_epoch().min(cfg.val_batches.max(1));
    let mut acc = ValMetrics {
        step,
        batches: n,
        ..Default::default()
    };
    for i in 0..n {
        cpu_device().seed(step_seed(cfg.seed ^ 0x7a1, i as u64));
        device.seed(step_seed(cfg.seed ^ 0x7a1, i as u64));
        let (frames, actions) = batch_tensors(sampler.batch(ds, stats, i as u64), device);
        let l = eval.loss(frames, actions)?;
        acc.loss += l.total.into_scalar::<f32>() / n as f32;
        acc.prediction += l.prediction.into_scalar::<f32>() / n as f32;
        acc.sigreg += l.sigreg.into_scalar::<f32>() / n as f32;
    }
    Ok(Some(acc))
}

const METRICS_HEADER: &str = "step,epoch,split,loss,pred_loss,sigreg,lr,grad_norm,samples_per_s";

/// Opens `metrics.csv` for appending, keeping only rows up to `keep_until` (resume).
fn open_metrics(path: &Path, keep_until: u64) -> Result<std::fs::File, TrainError> {
    let kept: Vec<String> = std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter(|l| {
            l.split(',')
                .next()
                .and_then(|s| s.parse::<u64>().ok())
                .is_some_and(|s| s <= keep_until)
        })
        .map(str::to_string)
        .collect();
    let mut text = String::from(METRICS_HEADER) + "\n";
    for l in kept {
        text += &l;
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())?;
    std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| TrainError::file(path, e))
}

/// The training and validation clips of `ds` for model `m`: episodes split by `val_fraction`
/// and `seed`, then indexed into clips (training clips as `lengths` says; validation clips
/// always full length, as the release validates at its longest prefix). The one place the split
/// is made, so the trainer and anything that sizes a run (`train --epochs`) agree.
pub fn split_clips(
    ds: &Dataset,
    m: &ModelConfig,
    val_fraction: f64,
    seed: u64,
    lengths: ClipLengths,
) -> Result<(ClipIndex, ClipIndex), TrainError> {
    let (train_eps, val_eps) = split_episodes(ds.episodes(), val_fraction, seed);
    let train = match lengths {
        ClipLengths::Full => ClipIndex::new(ds, &train_eps, m.clip_frames(), m.block_steps()),
        ClipLengths::MaxAdaptive if m.kind == ModelKind::FastLewm => {
            ClipIndex::max_adaptive(ds, &train_eps, 2, m.clip_frames(), m.block_steps())
        }
        ClipLengths::MaxAdaptive => {
            return Err(TrainError::Invalid(
                "max-adaptive clip lengths apply to fast-lewm only".into(),
            ));
        }
    };
    Ok((train, ClipIndex::new(ds, &val_eps, m.clip_frames(), m.block_steps())))
}

/// Optimizer steps in `epochs` passes over the training clips at `batch` clips per step (at
/// least one step per epoch).
pub fn epoch_steps(ds: &Dataset, m: &ModelConfig, t: &TrainConfig, epochs: u64) -> Result<u64, TrainError> {
    let (train, _) = split_clips(ds, m, t.val_fraction, t.seed, t.clip_lengths)?;
    Ok(epochs
        * ClipSampler::new(train, t.batch_size.max(1), t.seed)
            .batches_per_epoch()
            .max(1) as u64)
}

/// Trains (or resumes) a run in `out` on `ds`.
pub fn train(out: &Path, ds: &Dataset, req: &TrainRequest, obs: &mut dyn Observer) -> Result<TrainOutcome, TrainError> {
    let (cfg, start) = prepare_run(out, ds, req)?;
    let run = RunDir::new(out);
    let t = &cfg.train;
    let m = &cfg.model;
    let stats = &cfg.action_stats;
    let (train_index, val_index) = split_clips(ds, m, t.val_fraction, t.seed, t.clip_lengths)?;
    if train_index.is_empty() {
        return Err(TrainError::file(
            &ds.dir,
            format!(
                "no training clip: episodes must hold {} rows",
                m.clip_frames() * m.block_steps()
            ),
        ));
    }
    let mut sampler = ClipSampler::new(train_index.clone(), t.batch_size, t.seed);
    let per_epoch = sampler.batches_per_epoch() as u64;
    let val_every = if t.val_every > 0 { t.val_every } else { per_epoch };

    // Initial weights and SIGReg projections come from the CPU's generator on every device,
    // so one seed starts the same run anywhere; dropout masks come from the device's own.
    let cpu = cpu_device();
    let base = req.device.clone();
    let device = base.clone().autodiff();
    cpu.seed(t.seed);
    let mut model = WorldModel::new(m, &cpu)?.on_device(&device)?;
    let mut optim = optimizer(t);
    if start > 0 {
        model = model
            .try_load_file(run.resume_model())
            .map_err(|e| TrainError::file(&run.resume_model(), e))?;
        let record =
            OptimizerRecord::load(run.resume_optimizer()).map_err(|e| TrainError::file(&run.resume_optimizer(), e))?;
        optim = optim.load_record(record);
    }
    let mut metrics = open_metrics(&run.metrics(), start)?;
    let end = req.stop_after.map_or(t.total_steps, |n| (start + n).min(t.total_steps));
    obs.start(start, t.total_steps);

    let mut last = StepMetrics::default();
    let mut last_val = None;
    let mut window = (Instant::now(), 0usize);
    let mut last_checkpoint = start;
    for step in start..end {
        cpu.seed(step_seed(t.seed, step));
        base.seed(step_seed(t.seed, step));
        let batch = sampler.batch(ds, stats, step);
        let b = batch.batch;
        let (frames, actions) = batch_tensors(batch, &device);
        let lr = learning_rate(t.lr, step, t.total_steps);
        let loss = match train_step(model, &mut optim, frames, actions, lr, t.grad_clip)? {
            StepResult::Updated(m, loss) => {
                model = *m;
                loss
            }
            StepResult::NonFinite(value) => {
                return Err(TrainError::NonFinite {
                    step,
                    value,
                    checkpoint: if last_checkpoint > 0 {
                        format!("{} at step {last_checkpoint}", run.weights().display())
                    } else {
                        "none yet".into()
                    },
                });
            }
        };
        window.1 += b;

        let done = step + 1;
        if done % t.log_every.max(1) == 0 || done == end {
            last = StepMetrics {
                step: done,
                epoch: step / per_epoch,
                loss: loss.total,
                prediction: loss.prediction,
                sigreg: loss.sigreg,
                lr,
                grad_norm: loss.grad_norm,
                samples_per_s: window.1 as f64 / window.0.elapsed().as_secs_f64(),
            };
            window = (Instant::now(), 0);
            writeln!(
                metrics,
                "{},{},train,{},{},{},{:e},{},{:.1}",
                last.step,
                last.epoch,
                last.loss,
                last.prediction,
                last.sigreg,
                last.lr,
                last.grad_norm,
                last.samples_per_s
            )
            .map_err(|e| TrainError::file(&run.metrics(), e))?;
            obs.step(&last);
        }
        let val_due = (done % val_every == 0 || done == t.total_steps) && !val_index.is_empty();
        let checkpoint_due = done % t.checkpoint_every.max(1) == 0 || done == end;
        if val_due || checkpoint_due {
            // What validation measures and checkpoints keep is the evaluation-mode model:
            // its BatchNorm statistics recomputed at these weights (fastlewm_model::calibrate).
            model = calibrate(model, ds, stats, &train_index, t, &base)?;
        }
        if val_due && let Some(v) = validate(&model, ds, stats, &val_index, t, &base, done)? {
            writeln!(
                metrics,
                "{},{},val,{},{},{},,,",
                v.step,
                step / per_epoch,
                v.loss,
                v.prediction,
                v.sigreg
            )
            .map_err(|e| TrainError::file(&run.metrics(), e))?;
            obs.validation(&v);
            last_val = Some(v);
        }
        if checkpoint_due {
            checkpoint(&run, &model, &optim, done, cfg.digest())?;
            last_checkpoint = done;
            obs.checkpoint(done);
        }
    }
    Ok(TrainOutcome {
        steps: end,
        last,
        val: last_val,
        train_clips: train_index.len(),
        val_clips: val_index.len(),
    })
}
