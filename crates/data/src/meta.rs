use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::DataError;

/// Version of the on-disk layout; opening a dataset of another version is an error.
pub const FORMAT_VERSION: u32 = 1;
pub const META_FILE: &str = "meta.json";

/// The columns every dataset has; no state column may take their names.
const CORE_COLUMNS: [&str; 7] = [
    "pixels",
    "action",
    "ep_idx",
    "episode_idx",
    "step_idx",
    "ep_offset",
    "ep_len",
];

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
    /// The physics that produced it: `native`, `mujoco-3.17.0` (docs/mujoco.md), or
    /// [`IMPORTED`]. Datasets written before it was recorded were all native.
    #[serde(default = "native")]
    pub simulator: String,
}

/// What a dataset of fastlewm's own physics records as its simulator.
pub use fastlewm_env::NATIVE;

/// What an imported dataset (another tool's HDF5) records as its simulator.
pub const IMPORTED: &str = "imported";

fn native() -> String {
    NATIVE.to_string()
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
        let meta: Meta =
            serde_json::from_value(value).map_err(|e| DataError::new(&path, format!("invalid metadata: {e}")))?;
        meta.validate().map_err(|m| DataError::new(&path, m))?;
        Ok(meta)
    }

    /// What the rest of fastlewm relies on, checked once at open so that no later index can
    /// be out of range: a known env, positive sizes, the env's action dim, and state columns
    /// that are plain file names inside the dataset.
    pub fn validate(&self) -> Result<(), String> {
        let env = fastlewm_env::env_spec(&self.env).map_err(|e| e.to_string())?;
        if self.image_size == 0 || self.action_dim == 0 {
            return Err(format!(
                "image size {} and action dim {} must both be at least 1",
                self.image_size, self.action_dim
            ));
        }
        if self.action_dim != env.action_dim {
            return Err(format!(
                "action dim {}, but {} takes {}-d actions",
                self.action_dim, self.env, env.action_dim
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for c in &self.state_columns {
            let plain = !c.name.is_empty()
                && !c.name.starts_with('.')
                && c.name
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || "_-.".contains(ch));
            if !plain {
                return Err(format!(
                    "state column name {:?} is not a plain file name (letters, digits, _ - .)",
                    c.name
                ));
            }
            if CORE_COLUMNS.contains(&c.name.as_str()) || !seen.insert(c.name.as_str()) {
                return Err(format!("state column {:?} is named twice", c.name));
            }
            if c.width == 0 {
                return Err(format!("state column {:?} has width 0", c.name));
            }
        }
        Ok(())
    }

    /// Whether the state columns are the env's state (its columns, in order), which setting an
    /// env to a dataset row needs (evaluation, the do-nothing share); an imported dataset may
    /// carry other per-row columns and still train.
    pub fn check_env_states(&self) -> Result<(), String> {
        let env = fastlewm_env::make_env(&self.env).map_err(|e| e.to_string())?;
        self.check_simulator(env.simulator())?;
        let want: Vec<(&str, usize)> = env.state_columns().iter().map(|c| (c.name, c.width)).collect();
        let have: Vec<(&str, usize)> = self.state_columns.iter().map(|c| (c.name.as_str(), c.width)).collect();
        if have != want {
            return Err(format!(
                "state columns {have:?}, but setting {} to a row needs its state columns {want:?}",
                self.env
            ));
        }
        Ok(())
    }

    /// Refuses to replay the dataset's states on other physics than produced them (a native
    /// Cube state is not a MuJoCo one; a MuJoCo Reacher's trajectories are not the closed
    /// form's). Imported data names no fastlewm simulator and is not refused here.
    pub fn check_simulator(&self, running: &str) -> Result<(), String> {
        if self.simulator != IMPORTED && self.simulator != running {
            return Err(format!(
                "produced on simulator '{}', but this process runs {} on '{running}' (FASTLEWM_SIMULATOR=native|mujoco chooses; docs/mujoco.md)",
                self.simulator, self.env
            ));
        }
        Ok(())
    }

    pub fn write(&self, dir: &Path) -> Result<(), DataError> {
        let path = dir.join(META_FILE);
        let text = serde_json::to_string_pretty(self).expect("meta serialises");
        fastlewm_files::write_file(&path, (text + "\n").as_bytes()).map_err(|e| DataError::io(&path, e))
    }
}
