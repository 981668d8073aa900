use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::DataError;

/// Version of the on-disk layout; opening a dataset of another version is an error.
pub const FORMAT_VERSION: u32 = 1;
pub const META_FILE: &str = "meta.json";

/// One state column of the dataset (e.g. `proprio`, width 2).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StateColumnMeta {
    pub name: String,
    pub width: usize,
}

/// `meta.json`: what the columns hold and how they were produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    pub format_version: u32,
    pub env: String,
    /// Frames are `image_size` x `image_size` RGB.
    pub image_size: usize,
    pub action_dim: usize,
    pub policy: String,
    pub seed: u64,
    pub episodes: usize,
    pub frames: usize,
    /// Actions per episode at most (an episode has at most this many + 1 frames).
    pub max_episode_steps: usize,
    pub state_columns: Vec<StateColumnMeta>,
    /// The program that wrote it, e.g. `fastlewm 0.1.0`.
    pub created_by: String,
}

impl Meta {
    pub fn read(dir: &Path) -> Result<Meta, DataError> {
        let path = dir.join(META_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| DataError::io(&path, e))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| DataError::new(&path, format!("not valid JSON: {e}")))?;
        match value.get("format_version").and_then(|v| v.as_u64()) {
            Some(v) if v == FORMAT_VERSION as u64 => {}
            Some(v) => {
                return Err(DataError::new(
                    &path,
                    format!("dataset format version {v}, this fastlewm reads version {FORMAT_VERSION}"),
                ));
            }
            None => {
                return Err(DataError::new(
                    &path,
                    "no 'format_version' field: not a fastlewm dataset",
                ));
            }
        }
        serde_json::from_value(value).map_err(|e| DataError::new(&path, format!("invalid metadata: {e}")))
    }

    pub fn write(&self, dir: &Path) -> Result<(), DataError> {
        let path = dir.join(META_FILE);
        let text = serde_json::to_string_pretty(self).expect("meta serialises");
        std::fs::write(&path, text + "\n").map_err(|e| DataError::io(&path, e))
    }
}
