//! A run directory: everything needed to rebuild, evaluate and resume a trained model.
//!
//! ```text
//! RUN/config.json          model config, env, normaliser stats, training settings
//! RUN/model.safetensors    latest weights (+ BatchNorm running stats)
//! RUN/metrics.csv          one row per log step (train) and per epoch (val)
//! RUN/split.json           the episodes trained on and held out
//! RUN/resume/              model.bpk + optimizer.bpk (parameter ids kept) + state.json
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use fastlewm_data::ActionStats;
use fastlewm_model::ModelConfig;

use crate::TrainError;

pub const RUN_FORMAT_VERSION: u32 = 1;

/// Training hyperparameters (docs/model.md §2.6 defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub lr: f64,
    pub weight_decay: f64,
    pub grad_clip: f64,
    pub batch_size: usize,
    /// Optimizer steps of the whole run (fixed at the start, so the schedule is known).
    pub total_steps: u64,
    pub seed: u64,
    /// Share of episodes held out for validation.
    pub val_fraction: f64,
    /// At most this many validation batches per evaluation.
    pub val_batches: usize,
    pub log_every: u64,
    pub checkpoint_every: u64,
    /// Validation every this many steps (an epoch by default).
    pub val_every: u64,
    /// How training clips are cut (runs written before this field: `full`).
    #[serde(default)]
    pub clip_lengths: ClipLengths,
}

/// Lengths of the training clips.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClipLengths {
    /// Every clip has the model's `clip_frames` (LeWM's window; the paper text's Fast-LeWM).
    #[default]
    Full,
    /// Every start gets the longest clip that fits, 2 ..= H + 1 frames, one length per batch:
    /// the Fast-LeWM release's "max_adaptive" sampler (Fast-LeWM only).
    MaxAdaptive,
}

impl std::str::FromStr for ClipLengths {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "full" => Ok(Self::Full),
            "max-adaptive" => Ok(Self::MaxAdaptive),
            other => Err(format!("unknown clip lengths `{other}` (known: full, max-adaptive)")),
        }
    }
}

impl TrainConfig {
    pub fn paper_defaults(batch_size: usize, total_steps: u64, seed: u64) -> Self {
        TrainConfig {
            lr: 5e-5,
            weight_decay: 1e-3,
            grad_clip: 1.0,
            batch_size,
            total_steps,
            seed,
            val_fraction: 0.1,
            val_batches: 8,
            log_every: 10,
            checkpoint_every: 500,
            val_every: 0,
            clip_lengths: ClipLengths::Full,
        }
    }

    /// Refuses settings no run can use, naming the setting: a batch of 0, a learning rate,
    /// weight decay or clip that is not a finite number in range, a validation share outside
    /// [0, 1), zero steps or intervals.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |what: &str, v: String, need: &str| Err(TrainError::Invalid(format!("{what} is {v}: {need}")));
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(
                "the learning rate",
                self.lr.to_string(),
                "it must be a finite number > 0",
            );
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(
                "the weight decay",
                self.weight_decay.to_string(),
                "it must be a finite number >= 0",
            );
        }
        if !(self.grad_clip.is_finite() && self.grad_clip > 0.0) {
            return bad(
                "the gradient clip",
                self.grad_clip.to_string(),
                "it must be a finite number > 0",
            );
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return bad(
                "the validation fraction",
                self.val_fraction.to_string(),
                "it must be in [0, 1)",
            );
        }
        for (what, v) in [
            ("the batch size", self.batch_size as u64),
            ("the number of steps", self.total_steps),
            ("the validation batch count", self.val_batches as u64),
            ("the log interval", self.log_every),
            ("the checkpoint interval", self.checkpoint_every),
        ] {
            if v == 0 {
                return bad(what, "0".into(), "it must be at least 1");
            }
        }
        Ok(())
    }

    /// The clip lengths each model's own recipe uses: max-adaptive for Fast-LeWM (the
    /// release's `train.py`), LeWM's fixed window otherwise.
    pub fn with_recipe_clips(mut self, model: &ModelConfig) -> Self {
        self.clip_lengths = match model.kind {
            fastlewm_model::ModelKind::FastLewm => ClipLengths::MaxAdaptive,
            fastlewm_model::ModelKind::Lewm => ClipLengths::Full,
        };
        self
    }
}

/// `RUN/config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub format_version: u32,
    pub model: ModelConfig,
    pub env: String,
    pub image_size: usize,
    pub action_dim: usize,
    /// Statistics the actions were z-scored with; planning de-normalises with them.
    pub action_stats: ActionStats,
    pub dataset: String,
    /// Fingerprint of the dataset's metadata, so a resume on other data is refused (absent in
    /// imported runs and runs written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_digest: Option<u64>,
    /// The simulator its dataset came from (absent in imported runs and older runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulator: Option<String>,
    pub train: TrainConfig,
    pub created_by: String,
}

impl RunConfig {
    /// FNV-1a of the config's JSON: what a checkpoint names its run by.
    pub fn digest(&self) -> u64 {
        fnv1a(serde_json::to_string(self).expect("a run config serialises").as_bytes())
    }
}

/// 64-bit FNV-1a: a fingerprint (not a security hash) of configs and metadata.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Paths inside a run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: &Path) -> Self {
        RunDir {
            root: root.to_path_buf(),
        }
    }
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    pub fn weights(&self) -> PathBuf {
        self.root.join("model.safetensors")
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }
    /// `split.json`: the episodes trained on and held out (crate::split).
    pub fn split(&self) -> PathBuf {
        self.root.join("split.json")
    }
    pub fn resume_dir(&self) -> PathBuf {
        self.root.join("resume")
    }
    pub fn resume_model(&self) -> PathBuf {
        self.resume_dir().join("model.bpk")
    }
    pub fn resume_optimizer(&self) -> PathBuf {
        self.resume_dir().join("optimizer.bpk")
    }
    pub fn resume_state(&self) -> PathBuf {
        self.resume_dir().join("state.json")
    }

    pub fn read_config(&self) -> Result<RunConfig, TrainError> {
        let path = self.config();
        let text = std::fs::read_to_string(&path).map_err(|e| TrainError::file(&path, e))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| TrainError::file(&path, format!("not valid JSON: {e}")))?;
        match value.get("format_version").and_then(|v| v.as_u64()) {
            Some(v) if v == RUN_FORMAT_VERSION as u64 => {}
            Some(v) => {
                return Err(TrainError::file(
                    &path,
                    format!("run format version {v}, expected {RUN_FORMAT_VERSION}"),
                ));
            }
            None => return Err(TrainError::file(&path, "no 'format_version': not a fastlewm run")),
        }
        if value.pointer("/model/fast/state_hidden").is_some()
            && value.pointer("/model/kind") == Some(&"fast-lewm".into())
        {
            return Err(TrainError::file(
                &path,
                "a Fast-LeWM run of the paper-text network of fastlewm before 0.2 (state token, parallel \
                 predictor); this fastlewm builds the authors' released architecture: retrain the run",
            ));
        }
        serde_json::from_value(value).map_err(|e| TrainError::file(&path, format!("invalid run config: {e}")))
    }

    pub fn write_config(&self, c: &RunConfig) -> Result<(), TrainError> {
        write_atomic(
            &self.config(),
            serde_json::to_string_pretty(c).expect("config serialises").as_bytes(),
        )
    }
}

/// Writes `bytes` to `path` whole or not at all (fastlewm-files).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    fastlewm_files::write_file(path, bytes).map_err(|e| TrainError::file(path, e))
}

/// `RUN/resume/state.json`: where the run stands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResumeState {
    /// Optimizer steps completed.
    pub step: u64,
    /// [`RunConfig::digest`] of the run that wrote it, so a `resume/` copied from another run
    /// is refused (absent in runs written before it was kept).
    #[serde(default)]
    pub config_digest: Option<u64>,
}
