//! Datasets on disk and everything that reads them for training and evaluation.
//!
//! A dataset is a directory of numpy `.npy` columns (one row per env step, docs/model.md §3.1) plus
//! a `meta.json`. Columns are memory-mapped on read, so datasets larger than memory work.

mod clips;
mod collect;
mod dataset;
mod error;
pub mod memory;
mod meta;
mod normalise;
pub mod npy;
mod protocol;
pub mod replace;
mod summary;
pub mod writer;

pub use clips::{ClipBatch, ClipIndex, ClipSampler, FRAMESKIP, split_episodes};
pub use collect::{CollectConfig, collect};
pub use dataset::Dataset;
pub use error::DataError;
pub use meta::{FORMAT_VERSION, IMPORTED, Meta, NATIVE};
pub use normalise::ActionStats;
pub use protocol::{
    EvalPair, GOAL_OFFSET, Starts, eval_pairs, eval_pairs_of, noop_share, valid_start_rows, valid_start_rows_of,
};
pub use summary::Summary;
pub use writer::{DatasetSpec, DatasetWriter, Episode};
