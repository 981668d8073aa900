use std::path::PathBuf;

use fastlewm_data::Dataset;
use fastlewm_model::{ModelConfig, ModelKind, Variant};
use fastlewm_train::{Observer, StepMetrics, TrainConfig, TrainOutcome, TrainRequest, ValMetrics, train};
use indicatif::ProgressBar;

use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Dataset directory (from `fastlewm collect`).
    #[arg(long)]
    pub data: PathBuf,
    /// `lewm` or `fast-lewm`.
    #[arg(long, default_value = "fast-lewm")]
    pub model: String,
    /// `full`, `terminal-only`, `no-state-token` (fast-lewm) or `long-action` (lewm).
    #[arg(long, default_value = "full")]
    pub variant: String,
    /// Size preset: `tiny`, `small` (CPU) or `paper`.
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Run directory to create (or continue with --resume).
    #[arg(long)]
    pub out: PathBuf,
    /// Passes over the training clips (ignored when --steps is given).
    #[arg(long, default_value_t = 10)]
    pub epochs: u64,
    /// Optimizer steps in total (overrides --epochs).
    #[arg(long)]
    pub steps: Option<u64>,
    #[arg(long, default_value_t = 128)]
    pub batch_size: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 5e-5)]
    pub lr: f64,
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    #[arg(long, default_value_t = 10)]
    pub log_every: u64,
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: u64,
    /// Validate every N steps (default: once per epoch).
    #[arg(long, default_value_t = 0)]
    pub val_every: u64,
    /// Training clip lengths: `max-adaptive` (every start its longest clip, 2 ..= H + 1
    /// frames, one length per batch: the Fast-LeWM release's default) or `full` (LeWM's and
    /// the default for lewm).
    #[arg(long)]
    pub clip_lengths: Option<String>,
    /// Continue the run in --out from its last checkpoint (on any device).
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    pub device: crate::engine::DeviceArg,
}

/// The size of a short run: clips per batch, steps, learning rate, seed.
#[derive(Clone, Copy, Debug)]
pub struct ShortRun {
    pub batch: usize,
    pub steps: u64,
    pub lr: f64,
    pub seed: u64,
}

/// The short fresh runs of `demo` and `suite`: the paper's optimizer settings (docs/model.md §2.6) at learning rate `lr`,
/// a bar, one validation and one checkpoint at the end.
pub fn short_run(
    out: &std::path::Path,
    ds: &Dataset,
    model: ModelConfig,
    ShortRun { batch, steps, lr, seed }: ShortRun,
    device: &fastlewm_model::ComputeDevice,
) -> anyhow::Result<TrainOutcome> {
    let mut t = TrainConfig::paper_defaults(batch, steps, seed).with_recipe_clips(&model);
    t.lr = lr;
    t.log_every = 5;
    t.checkpoint_every = steps;
    t.val_every = steps;
    let req = TrainRequest {
        model,
        train: t,
        resume: false,
        stop_after: None,
        device: device.device.clone(),
    };
    let mut obs = BarObserver {
        pb: bar(steps, "steps"),
        val: None,
    };
    let outcome = train(out, ds, &req, &mut obs)?;
    obs.pb.finish_and_clear();
    write_loss_png(out, &loss_title(ds, &req.model));
    Ok(outcome)
}

/// The loss figure's title: env, model and variant.
fn loss_title(ds: &Dataset, model: &ModelConfig) -> String {
    let (kind, variant) = model.names();
    format!("{} {kind} {variant}: training loss", ds.meta.env)
}

/// Draws `RUN/loss.png` from `RUN/metrics.csv` (fastlewm-analysis); a failure only warns, in
/// one line naming the file, and never fails the training.
pub fn write_loss_png(run: &std::path::Path, title: &str) {
    let (csv, png) = (run.join("metrics.csv"), run.join("loss.png"));
    let drawn = std::fs::read_to_string(&csv)
        .map_err(|e| format!("{}: {e}", csv.display()))
        .and_then(|text| fastlewm_analysis::write_loss_curve(&png, &text, title));
    if let Err(e) = drawn {
        eprintln!("warning: no loss figure {}: {e}", png.display());
    }
}

/// Draws the training bar: loss, prediction loss, SIGReg, lr, samples/s.
pub struct BarObserver {
    pub pb: ProgressBar,
    pub val: Option<ValMetrics>,
}

impl Observer for BarObserver {
    fn start(&mut self, first: u64, total: u64) {
        self.pb.set_length(total);
        self.pb.set_position(first);
    }
    fn step(&mut self, m: &StepMetrics) {
        self.pb.set_position(m.step);
        let val = self.val.map_or(String::new(), |v| format!(" val {:.4}", v.prediction));
        self.pb.set_message(format!(
            "loss {:.4} pred {:.4} sigreg {:.3} lr {:.2e} {:.0} samples/s{val}",
            m.loss, m.prediction, m.sigreg, m.lr, m.samples_per_s
        ));
    }
    fn validation(&mut self, v: &ValMetrics) {
        self.val = Some(*v);
    }
}

/// The model config a `train` invocation asks for.
pub fn model_config(model: &str, variant: &str, preset: &str, action_dim: usize) -> anyhow::Result<ModelConfig> {
    let kind: ModelKind = model.parse()?;
    let variant: Variant = variant.parse()?;
    Ok(ModelConfig::preset(preset, kind, action_dim)?.with_variant(variant)?)
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.data)?;
    let device = a.device.open()?;
    let model = model_config(&a.model, &a.variant, &a.preset, ds.action_dim())?;
    let mut train_cfg = TrainConfig::paper_defaults(a.batch_size, 0, a.seed).with_recipe_clips(&model);
    if let Some(lengths) = a.clip_lengths {
        train_cfg.clip_lengths = lengths
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--clip-lengths: {e}"))?;
    }
    train_cfg.val_fraction = a.val_fraction;
    train_cfg.lr = a.lr;
    train_cfg.log_every = a.log_every;
    train_cfg.checkpoint_every = a.checkpoint_every;
    train_cfg.val_every = a.val_every;
    // Every flag checked before the epoch count reads the dataset with them.
    train_cfg.total_steps = a.steps.unwrap_or(1);
    train_cfg.validate()?;
    let total = match a.steps {
        Some(s) => s,
        None => fastlewm_train::epoch_steps(&ds, &model, &train_cfg, a.epochs)?,
    };
    anyhow::ensure!(total > 0, "{}: nothing to train on (0 steps)", a.data.display());
    train_cfg.total_steps = total;
    let req = TrainRequest {
        model,
        train: train_cfg,
        resume: a.resume,
        stop_after: None,
        device: device.device.clone(),
    };
    let mut obs = BarObserver {
        pb: bar(total, "steps"),
        val: None,
    };
    let out = train(&a.out, &ds, &req, &mut obs)?;
    obs.pb.finish_and_clear();
    write_loss_png(&a.out, &loss_title(&ds, &req.model));
    let val = out.val.map_or("n/a".to_string(), |v| format!("{:.5}", v.prediction));
    println!(
        "trained {} for {} steps ({} train / {} val clips): loss {:.5}, pred {:.5}, val pred {val}, {:.0} samples/s -> {}",
        a.model,
        out.steps,
        out.train_clips,
        out.val_clips,
        out.last.loss,
        out.last.prediction,
        out.last.samples_per_s,
        a.out.display()
    );
    Ok(())
}
