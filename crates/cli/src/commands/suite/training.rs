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

/// The step of the checkpoint a run in `out` would resume from, if it has one.
fn checkpoint_step(run: &RunDir) -> Option<u64> {
    let text = std::fs::read_to_string(run.resume_state()).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["step"].as_u64()
}

/// Trains `model` on `ds` into `out` with the env's recipe, continuing a run an earlier
/// invocation left there (the ledger keeps a started stage's directory when its spec is
/// unchanged). A left-over run it cannot continue exactly (no complete checkpoint, or a
/// learning-curve snapshot missing before its checkpoint) starts over: `out` is the suite's own
/// stage directory. `curve`: whether the run keeps the learning curve's snapshots.
pub fn train_model(
    out: &Path,
    ds: &Dataset,
    model: ModelConfig,
    r: &EnvRecipe,
    (steps, curve): (u64, bool),
    seed: u64,
    device: &ComputeDevice,
) -> anyhow::Result<TrainOutcome> {
    let mut t = TrainConfig::paper_defaults(r.batch, steps, seed).with_recipe_clips(&model);
    t.lr = r.lr;
    t.log_every = 5;
    let spacing = if curve { r.snapshot_spacing() } else { steps };
    // Snapshot steps are multiples of the spacing, so checkpoints land on them; a killed run
    // loses at most one spacing.
    t.checkpoint_every = spacing;
    t.val_every = (spacing / 2).max(1);
    let snapshot_steps = if curve { r.snapshot_steps() } else { vec![] };
    let run = RunDir::new(out);
    let resumable = checkpoint_step(&run).filter(|&at| {
        snapshot_steps
            .iter()
            .filter(|&&s| s <= at)
            .all(|&s| snapshot(out, s).join("model.safetensors").is_file())
    });
    if resumable.is_none() && out.exists() {
        println!(
            "      {}: no checkpoint to continue exactly from, starting over",
            out.display()
        );
        std::fs::remove_dir_all(out).map_err(|e| anyhow::anyhow!("{}: {e}", out.display()))?;
    }
    let before = match (resumable, read_seconds(out)) {
        (None, _) => 0.0,
        (Some(at), Some(s)) if s.step == at => s.seconds,
        (Some(at), s) => {
            eprintln!(
                "warning: {}: records no training time up to step {at}; the reported time leaves it out",
                seconds_path(out).display()
            );
            s.map_or(0.0, |s| s.seconds)
        }
    };
    let req = TrainRequest {
        model,
        train: t,
        resume: resumable.is_some(),
        stop_after: None,
        device: device.device.clone(),
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use fastlewm_data::{CollectConfig, collect};

    /// A left-over run the trainer cannot continue exactly (its learning-curve snapshot lost
    /// after the checkpoint past it, or no checkpoint at all) starts over and ends complete,
    /// instead of failing on every later invocation.
    #[test]
    fn a_run_left_without_its_snapshot_or_checkpoint_starts_over() {
        let tmp = tempfile::tempdir().unwrap();
        let data = tmp.path().join("data");
        let cfg = CollectConfig {
            env: "two-room".into(),
            policy: "expert".into(),
            episodes: 12,
            image_size: 64,
            seed: 3,
            max_steps: None,
            full_length: false,
            out: data.clone(),
            overwrite: false,
        };
        collect(&cfg, |_, _| {}).unwrap();
        let ds = Dataset::open(&data).unwrap();
        let r = EnvRecipe {
            episodes: 12,
            image_size: 64,
            full_length: false,
            preset: "tiny".into(),
            steps: 4,
            ablation_steps: 4,
            batch: 2,
            lr: 1e-3,
            curve_points: 1,
        };
        let model = ModelConfig::preset("tiny", fastlewm_model::ModelKind::Lewm, 2).unwrap();
        let device = crate::engine::open_device(fastlewm_model::device::DeviceChoice::Cpu).unwrap();
        let run = tmp.path().join("run");
        let go = || train_model(&run, &ds, model.clone(), &r, (4, true), 0, &device).unwrap();
        assert_eq!(go().steps, 4);
        let snap = snapshot(&run, 2).join("model.safetensors");
        let complete = || snap.is_file() && read_seconds(&run).is_some_and(|s| s.step == 4);
        assert!(complete());
        // The snapshot lost after the step-4 checkpoint: a resume would never rewrite it.
        std::fs::remove_dir_all(snapshot(&run, 2)).unwrap();
        assert_eq!(go().steps, 4);
        assert!(complete(), "snapshot not rewritten");
        // No complete checkpoint (killed inside the first one): starts over, no error.
        std::fs::remove_dir_all(RunDir::new(&run).resume_dir()).unwrap();
        assert_eq!(go().steps, 4);
        assert!(complete() && RunDir::new(&run).resume_state().is_file());
    }
}
