use std::path::Path;

use crate::meta::StateColumnMeta;
use crate::npy::{DType, NpyWriter};
use crate::{DataError, FORMAT_VERSION, Meta};

/// One recorded episode, rows in time order (row t = frame o_t and the action taken from it;
/// the last row's action is NaN).
#[derive(Debug, Clone, Default)]
pub struct Episode {
    /// `[len, S, S, 3]` uint8.
    pub pixels: Vec<u8>,
    /// `[len, A]`.
    pub actions: Vec<f32>,
    /// `[len, state_dim]`, the state columns side by side.
    pub states: Vec<f32>,
    pub len: usize,
}

/// Writes a dataset into a hidden staging directory beside `out` (fastlewm-files), renamed to
/// `out` by [`DatasetWriter::finish`] after every file is synced: an interrupted or failed
/// collect never leaves a half dataset, under the final name or hidden.
pub struct DatasetWriter {
    /// Taken by `finish`; dropping it unfinished removes the staging.
    staging: Option<fastlewm_files::Staging>,
    meta: Meta,
    pixels: NpyWriter,
    action: NpyWriter,
    ep_idx: NpyWriter,
    step_idx: NpyWriter,
    states: Vec<NpyWriter>,
    ep_offset: Vec<i64>,
    ep_len: Vec<i32>,
}

/// What the writer needs to know before the first episode.
#[derive(Debug, Clone)]
pub struct DatasetSpec {
    pub env: String,
    pub image_size: usize,
    pub action_dim: usize,
    pub state_columns: Vec<(String, usize)>,
    pub policy: String,
    pub seed: u64,
    pub max_episode_steps: usize,
    /// The physics that produced it ([`Env::simulator`](fastlewm_env::Env::simulator), or
    /// [`IMPORTED`](crate::IMPORTED) for another tool's data).
    pub simulator: String,
}

impl DatasetWriter {
    pub fn create(out: &Path, spec: DatasetSpec, overwrite: bool) -> Result<Self, DataError> {
        crate::replace::check_replaceable(out, crate::replace::Output::Dataset, overwrite)?;
        if out.file_name().is_none() {
            return Err(DataError::new(out, "not a directory name"));
        }
        let staging = fastlewm_files::Staging::dir(out).map_err(|e| DataError::io(out, e))?;
        let tmp = staging.path().to_path_buf();
        let s = spec.image_size;
        let col = |n: &str, dt, shape: &[usize]| NpyWriter::create(&tmp.join(format!("{n}.npy")), dt, shape);
        let pixels = col("pixels", DType::U8, &[s, s, 3])?;
        let action = col("action", DType::F32, &[spec.action_dim])?;
        let ep_idx = col("ep_idx", DType::I32, &[])?;
        let step_idx = col("step_idx", DType::I32, &[])?;
        let states = spec
            .state_columns
            .iter()
            .map(|(n, w)| col(n, DType::F32, &[*w]))
            .collect::<Result<_, _>>()?;
        let meta = Meta {
            format_version: FORMAT_VERSION,
            env: spec.env,
            image_size: s,
            action_dim: spec.action_dim,
            policy: spec.policy,
            seed: spec.seed,
            episodes: 0,
            frames: 0,
            max_episode_steps: spec.max_episode_steps,
            state_columns: spec
                .state_columns
                .iter()
                .map(|(n, w)| StateColumnMeta {
                    name: n.clone(),
                    width: *w,
                })
                .collect(),
            created_by: format!("fastlewm {}", env!("CARGO_PKG_VERSION")),
            simulator: spec.simulator,
        };
        Ok(DatasetWriter {
            staging: Some(staging),
            meta,
            pixels,
            action,
            ep_idx,
            step_idx,
            states,
            ep_offset: Vec::new(),
            ep_len: Vec::new(),
        })
    }

    pub fn meta(&self) -> &Meta {
        &self.meta
    }

    pub fn append(&mut self, ep: &Episode) -> Result<(), DataError> {
        let m = &self.meta;
        let state_dim: usize = m.state_columns.iter().map(|c| c.width).sum();
        assert_eq!(
            ep.pixels.len(),
            ep.len * m.image_size * m.image_size * 3,
            "episode pixels"
        );
        assert_eq!(ep.actions.len(), ep.len * m.action_dim, "episode actions");
        assert_eq!(ep.states.len(), ep.len * state_dim, "episode states");
        let e = self.ep_len.len() as i32;
        self.ep_offset.push(m.frames as i64);
        self.ep_len.push(ep.len as i32);
        self.pixels.write_bytes(&ep.pixels)?;
        self.action.write_f32(&ep.actions)?;
        self.ep_idx.write_i32(&vec![e; ep.len])?;
        self.step_idx.write_i32(&(0..ep.len as i32).collect::<Vec<_>>())?;
        let mut start = 0;
        for (c, w) in self.meta.state_columns.iter().zip(self.states.iter_mut()) {
            let col: Vec<f32> = (0..ep.len)
                .flat_map(|t| ep.states[t * state_dim + start..][..c.width].to_vec())
                .collect();
            w.write_f32(&col)?;
            start += c.width;
        }
        self.meta.frames += ep.len;
        self.meta.episodes += 1;
        Ok(())
    }

    /// Finishes every column, writes `meta.json` and moves the dataset to its final name.
    pub fn finish(mut self) -> Result<Meta, DataError> {
        let staging = self.staging.take().expect("finish runs once");
        let tmp = staging.path().to_path_buf();
        for w in [&mut self.pixels, &mut self.action, &mut self.ep_idx, &mut self.step_idx] {
            w.finish()?;
        }
        for w in self.states.iter_mut() {
            w.finish()?;
        }
        let mut off = NpyWriter::create(&tmp.join("ep_offset.npy"), DType::I64, &[])?;
        off.write_i64(&self.ep_offset)?;
        off.finish()?;
        let mut len = NpyWriter::create(&tmp.join("ep_len.npy"), DType::I32, &[])?;
        len.write_i32(&self.ep_len)?;
        len.finish()?;
        self.meta.write(&tmp)?;
        let out = staging.target().to_path_buf();
        staging.commit().map_err(|e| DataError::io(&out, e))?;
        Ok(self.meta.clone())
    }
}
