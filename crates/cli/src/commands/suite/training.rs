//! The suite's training of one model: the recipe's steps with validation and checkpoints at the
//! learning curve's spacing, snapshots for the curve, resumable across invocations, and the
//! training seconds kept beside the run (a resumed run adds its time to the earlier part's).
//!
//! ```text
//! RUN/snapshots/step-K/   config.json, split.json, model.safetensors, seconds.json: a run
//!                         directory of the weights at step K, which `eval` takes as is
//! RUN/seconds.json        training seconds so far, over every invocation
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use fastlewm_data::Dataset;
use fastlewm_model::{ComputeDevice, ModelConfig};
use fastlewm_train::{Observer, RunDir, StepMetrics, TrainConfig, TrainOutcome, TrainRequest, ValMetrics, train};
use serde::{Deserialize, Serialize};

use super::recipe::EnvRecipe;
use crate::commands::eval::write_json;
use crate::commands::train::BarObserver;
use crate::progress::bar;

/// Seconds of training a run (or a snapshot of it) took, summed over invocations.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Seconds {
    pub step: u64,
    pub seconds: f64,
}

pub fn seconds_path(run: &Path) -> PathBuf {
    run.join("seconds.json")
}

/// `RUN/seconds.json`, or none for a run that has not recorded one.
pub fn read_seconds(run: &Path) -> Option<Seconds> {
    let text = std::fs::read_to_string(seconds_path(run)).ok()?;
    serde_json::from_str(&text).ok()
}

/// The snapshot directory of step `step`.
pub fn snapshot(run: &Path, step: u64) -> PathBuf {
    run.join("snapshots").join(format!("step-{step}"))
}

/// Draws the bar and copies the weights into a snapshot at each curve step, with the time so far.
struct SnapshotObserver<'a> {
    bar: BarObserver,
    run: &'a Path,
    steps: &'a [u64],
    /// Seconds of the earlier invocations, and when this one started.
    before: f64,
    started: Instant,
    error: Option<anyhow::Error>,
}

impl SnapshotObserver<'_> {
    fn save(&self, step: u64) -> anyhow::Result<()> {
        let dir = RunDir::new(self.run);
        let seconds = Seconds {
            step,
            seconds: self.before + self.started.elapsed().as_secs_f64(),
        };
        write_json(&seconds_path(self.run), &seconds)?;
        if !self.steps.contains(&step) {
            return Ok(());
        }
        let out = snapshot(self.run, step);
        let staging = fastlewm_files::Staging::dir(&out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
        for file in [dir.config(), dir.split(), dir.weights()] {
            let name = file.file_name().expect("a file name");
            std::fs::copy(&file, staging.path().join(name)).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        }
        write_json(&seconds_path(staging.path()), &seconds)?;
        staging.commit().map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))
    }
}

impl Observer for SnapshotObserver<'_> {
    fn start(&mut self, first: u64, total: u64) {
        self.bar.start(first, total);
    }
    fn step(&mut self, m: &StepMetrics) {
        self.bar.step(m);
    }
    fn validation(&mut self, v: &ValMetrics) {
        self.bar.validation(v);
    }
    fn checkpoint(&mut self, step: u64) {
        if self.error.is_none()
            && let Err(e) = self.save(step)
        {
            self.error = Some(e);
        }
    }
}

/// Trains `model` on `ds` into `out` with the env's recipe, continuing a run an earlier
/// invocation left there (the ledger keeps a started stage's directory when its spec is
/// unchanged).
pub fn train_model(
    out: &Path,
    ds: &Dataset,
    model: ModelConfig,
    r: &EnvRecipe,
    steps: u64,
    seed: u64,
    device: &ComputeDevice,
) -> anyhow::Result<TrainOutcome> {
    let mut t = TrainConfig::paper_defaults(r.batch, steps, seed).with_recipe_clips(&model);
    t.lr = r.lr;
    t.log_every = 5;
    let curve = steps == r.steps;
    let spacing = if curve { r.snapshot_spacing() } else { steps };
    // Snapshot steps are multiples of the spacing, so checkpoints land on them; a killed run
    // loses at most one spacing.
    t.checkpoint_every = spacing;
    t.val_every = (spacing / 2).max(1);
    let run = RunDir::new(out);
    let resume = run.resume_state().is_file();
    let before = if resume {
        read_seconds(out).map_or(0.0, |s| s.seconds)
    } else {
        0.0
    };
    let req = TrainRequest {
        model,
        train: t,
        resume,
        stop_after: None,
        device: device.device.clone(),
    };
    let snapshot_steps = if curve { r.snapshot_steps() } else { vec![] };
    let mut obs = SnapshotObserver {
        bar: BarObserver {
            pb: bar(steps, "steps"),
            val: None,
        },
        run: out,
        steps: &snapshot_steps,
        before,
        started: Instant::now(),
        error: None,
    };
    let outcome = train(out, ds, &req, &mut obs)?;
    obs.bar.pb.finish_and_clear();
    if let Some(e) = obs.error {
        return Err(e);
    }
    Ok(outcome)
}
