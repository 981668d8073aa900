//! stable-worldmodel HDF5 datasets (docs/model.md §3.1) <-> our datasets, streaming.
//!
//! An SWM file holds one row per env step as top-level datasets: `pixels` (N, S, S, 3) uint8
//! (Blosc-lz4, byte shuffle, chunks of 100 rows), `action` (N, A) with NaN on each episode's
//! last row, `ep_idx` (PushT: `episode_idx`), `step_idx`, `ep_offset` (E), `ep_len` (E), and the
//! env's state columns (`proprio`, `state`, `qpos`, ...: any other numeric (N,) or (N, k)
//! dataset). Import reads one block of pixel chunks at a time (memory: one block plus one
//! episode) into a [`DatasetWriter`], which only gets its final name when complete. Export
//! writes the same layout through a temporary file name.

use std::path::{Path, PathBuf};

use h5::filters::BloscShuffle;
use h5::types::{TypeDescriptor, VarLenUnicode};
use hdf5_metno as h5;
use ndarray::{ArrayView1, ArrayView2, ArrayView4, s};

use fastlewm_data::npy::NpyArray;
use fastlewm_data::{Dataset, DatasetSpec, DatasetWriter, Episode, Meta};

use crate::InteropError;
use crate::resize::resize_frames;

/// Rows per pixel chunk, as SWM writes them.
pub const PIXEL_CHUNK_ROWS: usize = 100;
/// Blosc compression level SWM uses.
const CLEVEL: u8 = 5;

/// Blosc on one thread: its worker pool spins while waiting, and on a busy 2-core machine an
/// import with 2 threads took 3-5x longer than with 1 (docs/lewm-interop.md).
fn blosc_threads() {
    h5::filters::blosc_set_nthreads(1);
}

/// A state column of the file: name, width, and whether it is stored 1-D (N,).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateColumn {
    pub name: String,
    pub width: usize,
    pub one_dim: bool,
}

/// An opened SWM file whose layout has been checked; no pixel has been read yet.
pub struct H5Source {
    path: PathBuf,
    file: h5::File,
    pub rows: usize,
    pub image_size: usize,
    pub action_dim: usize,
    pub episode_column: String,
    pub state_columns: Vec<StateColumn>,
    /// Datasets not imported, with the reason.
    pub skipped: Vec<String>,
    /// The root attribute `env`, if the file has one (files we export do).
    pub env: Option<String>,
    pub ep_offset: Vec<i64>,
    pub ep_len: Vec<i64>,
    chunk_rows: usize,
}

fn is_int(t: &TypeDescriptor) -> bool {
    matches!(t, TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_))
}

fn is_numeric(t: &TypeDescriptor) -> bool {
    is_int(t) || matches!(t, TypeDescriptor::Float(_))
}

/// What [`H5Source::import`] needs beyond the file.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    pub env: String,
    /// Resize frames to this side (None: keep the file's).
    pub image_size: Option<usize>,
    pub force: bool,
}

impl H5Source {
    /// Opens `path` and checks every column the dataset format needs: presence, dtype, shape,
    /// and that `ep_offset`/`ep_len` describe contiguous episodes covering all rows.
    pub fn open(path: &Path) -> Result<Self, InteropError> {
        let err = |m: String| InteropError::file(path, m);
        if !path.is_file() {
            return Err(err("no such file".into()));
        }
        let file = h5::File::open(path).map_err(|e| err(format!("not a readable HDF5 file (truncated?): {e}")))?;
        let names = file.member_names().map_err(|e| err(e.to_string()))?;
        let column = |name: &str| -> Result<(h5::Dataset, Vec<usize>, TypeDescriptor), InteropError> {
            let ds = file
                .dataset(name)
                .map_err(|_| err(format!("missing column `{name}` (the file has: {})", names.join(", "))))?;
            let dtype = ds
                .dtype()
                .and_then(|t| t.to_descriptor())
                .map_err(|e| err(format!("column `{name}`: {e}")))?;
            let shape = ds.shape();
            Ok((ds, shape, dtype))
        };
        let (pixels, shape, dtype) = column("pixels")?;
        if shape.len() != 4 || shape[3] != 3 || shape[1] != shape[2] || shape[1] == 0 {
            return Err(err(format!(
                "column `pixels` has shape {shape:?}, expected (N, S, S, 3)"
            )));
        }
        if !matches!(dtype, TypeDescriptor::Unsigned(h5::types::IntSize::U1)) {
            return Err(err(format!("column `pixels` is {dtype}, expected uint8")));
        }
        let (rows, image_size) = (shape[0], shape[1]);
        let chunk_rows = pixels.chunk().map_or(PIXEL_CHUNK_ROWS, |c| c[0].max(1));
        let (_, shape, dtype) = column("action")?;
        if shape.len() != 2 || shape[0] != rows || !matches!(dtype, TypeDescriptor::Float(_)) {
            return Err(err(format!(
                "column `action` is {dtype} {shape:?}, expected float ({rows}, A)"
            )));
        }
        let action_dim = shape[1];
        let episode_column = ["ep_idx", "episode_idx"]
            .into_iter()
            .find(|n| names.iter().any(|m| m == n))
            .ok_or_else(|| {
                err(format!(
                    "missing column `ep_idx` or `episode_idx` (the file has: {})",
                    names.join(", ")
                ))
            })?
            .to_string();
        for (name, len) in [
            (episode_column.as_str(), Some(rows)),
            ("step_idx", Some(rows)),
            ("ep_offset", None),
            ("ep_len", None),
        ] {
            let (_, shape, dtype) = column(name)?;
            // Episodes hold a row each at least: more episodes than rows is a corrupt header
            // (and would be read whole).
            let fits = shape.len() == 1 && len.map_or(shape[0] <= rows, |n| shape[0] == n) && is_int(&dtype);
            if !fits {
                let want = len.map_or("E".to_string(), |n| n.to_string());
                return Err(err(format!(
                    "column `{name}` is {dtype} {shape:?}, expected integer ({want})"
                )));
            }
        }
        let read_ints = |name: &str| -> Result<Vec<i64>, InteropError> {
            let ds = file.dataset(name).map_err(|e| err(e.to_string()))?;
            let need = ds.size() as u64 * 8;
            if let Some(have) = fastlewm_data::memory::available_memory()
                && need > have
            {
                return Err(err(format!(
                    "column `{name}` claims {} values ({}), more than the {} available: a corrupt header?",
                    ds.size(),
                    fastlewm_data::memory::gib(need),
                    fastlewm_data::memory::gib(have)
                )));
            }
            ds.read_raw::<i64>().map_err(|e| err(format!("column `{name}`: {e}")))
        };
        let (ep_offset, ep_len) = (read_ints("ep_offset")?, read_ints("ep_len")?);
        if ep_offset.len() != ep_len.len() {
            return Err(err(format!(
                "`ep_offset` has {} episodes but `ep_len` has {}",
                ep_offset.len(),
                ep_len.len()
            )));
        }
        let mut next = 0i64;
        for (e, (o, l)) in ep_offset.iter().zip(&ep_len).enumerate() {
            if *o != next || *l < 1 {
                return Err(err(format!(
                    "episode {e}: ep_offset {o} and ep_len {l} do not continue the previous episode at row {next}"
                )));
            }
            next += l;
        }
        if next as usize != rows {
            return Err(err(format!("`ep_len` sums to {next}, not the {rows} rows of `pixels`")));
        }
        let mut state_columns = Vec::new();
        let mut skipped = Vec::new();
        let fixed = [
            "pixels",
            "action",
            "ep_idx",
            "episode_idx",
            "step_idx",
            "ep_offset",
            "ep_len",
        ];
        for name in names.iter().filter(|n| !fixed.contains(&n.as_str())) {
            let Ok((_, shape, dtype)) = column(name) else {
                skipped.push(format!("{name} (not a dataset)"));
                continue;
            };
            match shape.as_slice() {
                [n] if *n == rows && is_numeric(&dtype) => state_columns.push(StateColumn {
                    name: name.clone(),
                    width: 1,
                    one_dim: true,
                }),
                [n, w] if *n == rows && *w > 0 && is_numeric(&dtype) => state_columns.push(StateColumn {
                    name: name.clone(),
                    width: *w,
                    one_dim: false,
                }),
                _ => skipped.push(format!("{name} ({dtype} {shape:?}: not a per-row numeric column)")),
            }
        }
        // What one import block holds (frames, actions, states, indices, a resized copy), from
        // the header's sizes: a corrupt header must be an error here, not an aborted allocation.
        let block = chunk_rows
            .saturating_mul(PIXEL_CHUNK_ROWS.div_ceil(chunk_rows))
            .min(rows) as u128;
        let widths: u128 = state_columns.iter().map(|c| c.width as u128).sum();
        let row_bytes = 2 * (image_size as u128).pow(2) * 3 + 4 * (action_dim as u128 + widths) + 16;
        let need = block.saturating_mul(row_bytes);
        if let Some(have) = fastlewm_data::memory::available_memory()
            && need > have as u128
        {
            return Err(err(format!(
                "{block} rows of {image_size} px frames, {action_dim}-d actions and {widths} state values \
                 would need {}, more than the {} available: a corrupt header?",
                fastlewm_data::memory::gib(need.min(u64::MAX as u128) as u64),
                fastlewm_data::memory::gib(have)
            )));
        }
        let env = file
            .attr("env")
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .ok()
            .map(|s| s.as_str().to_string());
        Ok(H5Source {
            path: path.to_path_buf(),
            file,
            rows,
            image_size,
            action_dim,
            episode_column,
            state_columns,
            skipped,
            env,
            ep_offset,
            ep_len,
            chunk_rows,
        })
    }

    pub fn episodes(&self) -> usize {
        self.ep_len.len()
    }

    fn read_err(&self, column: &str, a: usize, b: usize, e: impl std::fmt::Display) -> InteropError {
        InteropError::file(&self.path, format!("column `{column}` rows {a}..{b}: {e}"))
    }

    /// Copies every row into a new dataset at `out`, calling `progress(rows_done)` after each
    /// block. Rows are checked against `ep_offset`/`ep_len` on the way (one episode id per
    /// episode, step index counting from 0).
    pub fn import(
        &self,
        out: &Path,
        opts: &ImportOptions,
        progress: &mut dyn FnMut(usize),
    ) -> Result<Meta, InteropError> {
        let size = opts.image_size.unwrap_or(self.image_size);
        if size == 0 {
            return Err(InteropError::file(out, "--image-size must be positive"));
        }
        let spec = DatasetSpec {
            env: opts.env.clone(),
            image_size: size,
            action_dim: self.action_dim,
            state_columns: self.state_columns.iter().map(|c| (c.name.clone(), c.width)).collect(),
            policy: format!("stable-worldmodel import of {}", self.path.display()),
            seed: 0,
            max_episode_steps: self.ep_len.iter().max().map_or(0, |l| *l as usize - 1),
        };
        let mut writer = DatasetWriter::create(out, spec, opts.force)?;
        blosc_threads();
        let (src, a_dim) = (self.image_size, self.action_dim);
        let state_width: usize = self.state_columns.iter().map(|c| c.width).sum();
        let dataset = |name: &str| {
            self.file
                .dataset(name)
                .map_err(|e| self.read_err(name, 0, self.rows, e))
        };
        let pixels = dataset("pixels")?;
        let action = dataset("action")?;
        let ep_col = dataset(&self.episode_column)?;
        let step_col = dataset("step_idx")?;
        let states = self
            .state_columns
            .iter()
            .map(|c| dataset(&c.name))
            .collect::<Result<Vec<_>, _>>()?;
        let block = self.chunk_rows * PIXEL_CHUNK_ROWS.div_ceil(self.chunk_rows);
        let mut episode = Episode::default();
        let (mut e, mut t) = (0usize, 0i64);
        // The file's id of the current episode: ids need not be 0..E (a split of a larger set
        // may keep its ids); they must be constant over each ep_offset/ep_len episode, and are
        // renumbered 0..E here.
        let mut id = 0i64;
        for a in (0..self.rows).step_by(block) {
            let b = (a + block).min(self.rows);
            let frames = pixels
                .read_slice::<u8, _, ndarray::Ix4>(s![a..b, .., .., ..])
                .map_err(|err| self.read_err("pixels", a, b, err))?
                .into_raw_vec_and_offset()
                .0;
            let frames = if size == src {
                frames
            } else {
                resize_frames(&frames, b - a, src, size)
            };
            let actions = action
                .read_slice_2d::<f32, _>(s![a..b, ..])
                .map_err(|err| self.read_err("action", a, b, err))?
                .into_raw_vec_and_offset()
                .0;
            let ints = |ds: &h5::Dataset, name: &str| {
                ds.read_slice_1d::<i64, _>(s![a..b])
                    .map(|v| v.to_vec())
                    .map_err(|err| self.read_err(name, a, b, err))
            };
            let (ep_idx, step_idx) = (ints(&ep_col, &self.episode_column)?, ints(&step_col, "step_idx")?);
            let mut state_block = Vec::with_capacity(states.len());
            for (c, ds) in self.state_columns.iter().zip(&states) {
                let v = if c.one_dim {
                    ds.read_slice_1d::<f32, _>(s![a..b]).map(|v| v.to_vec())
                } else {
                    ds.read_slice_2d::<f32, _>(s![a..b, ..])
                        .map(|v| v.into_raw_vec_and_offset().0)
                };
                state_block.push(v.map_err(|err| self.read_err(&c.name, a, b, err))?);
            }
            let fb = size * size * 3;
            for r in a..b {
                let i = r - a;
                if t == 0 {
                    id = ep_idx[i];
                }
                if ep_idx[i] != id || step_idx[i] != t {
                    return Err(InteropError::file(
                        &self.path,
                        format!(
                            "row {r}: `{}` {} / `step_idx` {} but ep_offset/ep_len put it at step {t} of episode {e} (id {id})",
                            self.episode_column, ep_idx[i], step_idx[i]
                        ),
                    ));
                }
                episode.pixels.extend_from_slice(&frames[i * fb..(i + 1) * fb]);
                episode.actions.extend_from_slice(&actions[i * a_dim..(i + 1) * a_dim]);
                for (c, v) in self.state_columns.iter().zip(&state_block) {
                    episode.states.extend_from_slice(&v[i * c.width..(i + 1) * c.width]);
                }
                episode.len += 1;
                t += 1;
                if t == self.ep_len[e] {
                    debug_assert_eq!(episode.states.len(), episode.len * state_width);
                    writer.append(&episode)?;
                    // Keep the buffers' capacity for the next episode.
                    episode.pixels.clear();
                    episode.actions.clear();
                    episode.states.clear();
                    episode.len = 0;
                    (e, t) = (e + 1, 0);
                }
            }
            progress(b);
        }
        Ok(writer.finish()?)
    }
}

fn column(dir: &Path, name: &str) -> Result<NpyArray, InteropError> {
    Ok(NpyArray::open(&dir.join(format!("{name}.npy")))?)
}

/// Writes `ds` as an SWM file at `out` (staged, fastlewm-files): pixels Blosc-lz4 (clevel 5, byte
/// shuffle) in chunks of 100 rows, the other columns uncompressed, plus a root attribute `env`.
/// `progress(rows_done)` is called after each pixel chunk.
pub fn export_h5(ds: &Dataset, out: &Path, force: bool, progress: &mut dyn FnMut(usize)) -> Result<(), InteropError> {
    if out.exists() && !force {
        return Err(InteropError::file(out, "already exists (pass --force to replace it)"));
    }
    // --force replaces an HDF5 file only (its signature), never another file or a directory.
    if out.exists() {
        let mut head = [0u8; 8];
        let is_h5 = std::fs::File::open(out)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
            .is_ok()
            && head == *b"\x89HDF\r\n\x1a\n";
        if !is_h5 {
            return Err(InteropError::file(
                out,
                "is not an HDF5 file: --force replaces only an HDF5 file, choose another --out",
            ));
        }
    }
    let (n, s) = (ds.len(), ds.image_size());
    if n == 0 {
        return Err(InteropError::file(&ds.dir, "dataset has no rows"));
    }
    // Staged beside `out` (fastlewm-files): removed on error, drop or interrupt.
    let staging = fastlewm_files::Staging::file(out).map_err(|e| InteropError::file(out, e))?;
    let tmp = staging.path().to_path_buf();
    let err = |e: h5::Error| InteropError::file(&tmp, e);
    blosc_threads();
    let result = (|| -> Result<(), InteropError> {
        let file = h5::File::create(&tmp).map_err(err)?;
        let env: VarLenUnicode = ds
            .meta
            .env
            .parse()
            .map_err(|e| InteropError::file(&tmp, format!("{e:?}")))?;
        file.new_attr::<VarLenUnicode>()
            .create("env")
            .and_then(|a| a.write_scalar(&env))
            .map_err(err)?;
        let chunk = PIXEL_CHUNK_ROWS.min(n);
        let pixels = file
            .new_dataset::<u8>()
            .shape((n, s, s, 3))
            .chunk((chunk, s, s, 3))
            .blosc_lz4(CLEVEL, BloscShuffle::Byte)
            .create("pixels")
            .map_err(err)?;
        let all = column(&ds.dir, "pixels")?;
        let fb = s * s * 3;
        for a in (0..n).step_by(chunk) {
            let b = (a + chunk).min(n);
            let view = ArrayView4::from_shape((b - a, s, s, 3), &all.as_u8()[a * fb..b * fb]).expect("frame bytes");
            pixels.write_slice(view, s![a..b, .., .., ..]).map_err(err)?;
            progress(b);
        }
        let a = ds.action_dim();
        let actions = ArrayView2::from_shape((n, a), ds.actions()).expect("action rows");
        file.new_dataset_builder()
            .with_data(actions)
            .create("action")
            .map_err(err)?;
        let ints32 = [
            ("ep_idx", ds.ep_idx()),
            ("step_idx", ds.step_idx()),
            ("ep_len", ds.ep_len()),
        ];
        for (name, v) in ints32 {
            file.new_dataset_builder()
                .with_data(ArrayView1::from(v))
                .create(name)
                .map_err(err)?;
        }
        file.new_dataset_builder()
            .with_data(ArrayView1::from(ds.ep_offset()))
            .create("ep_offset")
            .map_err(err)?;
        for c in &ds.meta.state_columns {
            let col = column(&ds.dir, &c.name)?;
            let view = ArrayView2::from_shape((n, c.width), col.as_f32()).expect("state rows");
            file.new_dataset_builder()
                .with_data(view)
                .create(c.name.as_str())
                .map_err(err)?;
        }
        file.close().map_err(err)
    })();
    if let Err(e) = result {
        drop(staging);
        return Err(e);
    }
    staging.commit().map_err(|e| InteropError::file(out, e))
}
