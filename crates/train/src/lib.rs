//! Training the world models (docs/model.md §2.6): AdamW with decoupled weight decay, global
//! grad-norm clipping, per-step warmup + cosine, an episode-level validation split, run
//! directories with atomic checkpoints, and resume that continues exactly.

mod clip;
mod error;
pub mod run;
pub mod schedule;
mod split;
mod trainer;

pub use clip::{clip_global_norm, global_norm};
pub use error::TrainError;
pub use run::{ClipLengths, RunConfig, RunDir, TrainConfig};
pub use split::{Collection, RunSplit, start_episodes};
pub use trainer::{
    CALIBRATION_BATCHES, Observer, Silent, StepLoss, StepMetrics, StepResult, TrainOutcome, TrainRequest, ValMetrics,
    batch_tensors, calibrate, cpu_device, epoch_steps, optimizer, split_clips, train, train_step, validate,
};
