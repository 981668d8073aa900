//! `_fastlewm.Dataset`: a dataset directory opened and validated by the Rust reader, and the
//! training clips sampled from it. The Python class memory-maps the column files themselves
//! (python/fastlewm/dataset.py), so columns reach numpy without a copy.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::prelude::*;

use fastlewm_data::{ActionStats, ClipIndex, ClipSampler, Dataset as Data, eval_pairs, split_episodes};

use crate::errors::{core_error, require_dir, value_error};

#[pyclass(frozen, module = "fastlewm._fastlewm")]
pub struct Dataset {
    data: Arc<Data>,
    stats: ActionStats,
}

#[pymethods]
impl Dataset {
    /// Opens `dir` and checks every column's presence, dtype, shape and length.
    #[new]
    fn open(py: Python<'_>, dir: PathBuf) -> PyResult<Dataset> {
        require_dir(&dir, "dataset")?;
        let data = py.detach(|| Data::open(&dir)).map_err(core_error)?;
        let stats = data.action_stats().map_err(core_error)?;
        Ok(Dataset {
            data: Arc::new(data),
            stats,
        })
    }

    #[getter]
    fn dir(&self) -> PathBuf {
        self.data.dir.clone()
    }
    /// `meta.json` as a JSON string.
    #[getter]
    fn meta_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.data.meta).map_err(core_error)
    }
    /// Every column: `(name, path of its .npy file)`.
    #[getter]
    fn column_files(&self) -> Vec<(String, PathBuf)> {
        self.data
            .columns()
            .into_iter()
            .map(|(name, _, _)| {
                let path = self.data.dir.join(format!("{name}.npy"));
                (name, path)
            })
            .collect()
    }
    fn __len__(&self) -> usize {
        self.data.len()
    }
    #[getter]
    fn episodes(&self) -> usize {
        self.data.episodes()
    }
    #[getter]
    fn image_size(&self) -> usize {
        self.data.image_size()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.data.action_dim()
    }
    /// The action normaliser's `(mean, std)`, over rows without NaN (LeWM's).
    #[getter]
    fn action_stats<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>) {
        (
            PyArray1::from_vec(py, self.stats.mean.clone()),
            PyArray1::from_vec(py, self.stats.std.clone()),
        )
    }
    /// Rows `(start, stop)` of episode `e`.
    fn episode_rows(&self, e: usize) -> PyResult<(usize, usize)> {
        if e >= self.data.episodes() {
            return Err(value_error(format!(
                "episode {e} of a dataset with {} episodes",
                self.data.episodes()
            )));
        }
        let r = self.data.episode_rows(e);
        Ok((r.start, r.end))
    }
    /// The env state of row `r` (the state columns side by side).
    fn state<'py>(&self, py: Python<'py>, r: usize) -> PyResult<Bound<'py, PyArray1<f32>>> {
        if r >= self.data.len() {
            return Err(value_error(format!(
                "row {r} of a dataset with {} rows",
                self.data.len()
            )));
        }
        Ok(PyArray1::from_vec(py, self.data.state(r)))
    }
    /// LeWM's evaluation pairs: `n` `(start row, goal row)` drawn with `seed`.
    #[pyo3(signature = (n=50, seed=42))]
    fn eval_pairs(&self, n: usize, seed: u64) -> PyResult<Vec<(usize, usize)>> {
        let pairs = eval_pairs(&self.data, n, seed).map_err(value_error)?;
        Ok(pairs.into_iter().map(|p| (p.start, p.goal)).collect())
    }
    /// The episode-level `(train, validation)` split `train` uses.
    #[pyo3(signature = (val_fraction=0.1, seed=0))]
    fn split(&self, val_fraction: f64, seed: u64) -> PyResult<(Vec<usize>, Vec<usize>)> {
        if !(0.0..1.0).contains(&val_fraction) {
            return Err(value_error(format!(
                "a validation fraction of {val_fraction}: it must be in [0, 1)"
            )));
        }
        Ok(split_episodes(self.data.episodes(), val_fraction, seed))
    }
    /// A seeded sampler of training clips of `num_steps` frames (all episodes unless
    /// `episodes` lists some).
    #[pyo3(signature = (num_steps, batch_size, *, seed=0, frameskip=5, episodes=None))]
    fn clips(
        &self,
        num_steps: usize,
        batch_size: usize,
        seed: u64,
        frameskip: usize,
        episodes: Option<Vec<usize>>,
    ) -> PyResult<Clips> {
        if num_steps == 0 || batch_size == 0 || frameskip == 0 || num_steps > u8::MAX as usize {
            return Err(value_error(format!(
                "clips of {num_steps} frames, batches of {batch_size}, frameskip {frameskip}: each must be at least 1 (frames at most 255)"
            )));
        }
        let n = self.data.episodes();
        let episodes = episodes.unwrap_or_else(|| (0..n).collect());
        if let Some(e) = episodes.iter().find(|&&e| e >= n) {
            return Err(value_error(format!("episode {e} of a dataset with {n} episodes")));
        }
        let index = ClipIndex::new(&self.data, &episodes, num_steps, frameskip);
        if index.is_empty() {
            return Err(value_error(format!(
                "{}: no episode is long enough for a clip of {num_steps} frames at frameskip {frameskip}",
                self.data.dir.display()
            )));
        }
        Ok(Clips {
            data: self.data.clone(),
            stats: self.stats.clone(),
            sampler: ClipSampler::new(index, batch_size, seed),
        })
    }
}

/// A clip batch's frames and action blocks, as numpy arrays.
type ClipArrays<'py> = (Bound<'py, PyArrayDyn<u8>>, Bound<'py, PyArrayDyn<f32>>);

/// Batches of training clips: frames `[B, T, S, S, 3]` uint8 and z-scored action blocks
/// `[B, T, frameskip * A]`; batch `step` is a pure function of the seed and `step`.
#[pyclass(module = "fastlewm._fastlewm")]
pub struct Clips {
    data: Arc<Data>,
    stats: ActionStats,
    sampler: ClipSampler,
}

#[pymethods]
impl Clips {
    fn __len__(&self) -> usize {
        self.sampler.index.len()
    }
    #[getter]
    fn batches_per_epoch(&self) -> usize {
        self.sampler.batches_per_epoch()
    }
    /// `(frames, actions)` of batch number `step`.
    fn batch<'py>(&mut self, py: Python<'py>, step: u64) -> PyResult<ClipArrays<'py>> {
        let (data, stats, sampler) = (&self.data, &self.stats, &mut self.sampler);
        let b = py.detach(|| sampler.batch(data, stats, step));
        let s = b.image_size;
        let frames = PyArray1::from_vec(py, b.frames).reshape(vec![b.batch, b.steps, s, s, 3])?;
        let actions = PyArray1::from_vec(py, b.actions).reshape(vec![b.batch, b.steps, b.block_dim])?;
        Ok((frames, actions))
    }
}
