//! stable-worldmodel HDF5 datasets (docs/model.md §3.1) <-> our datasets, streaming.
//!
//! An SWM file holds one row per env step as top-level datasets: `pixels` (N, S, S, 3) uint8
//! (Blosc-lz4, byte shuffle, chunks of 100 rows), `action` (N, A) with NaN on each episode's
//! last row, `ep_idx` (PushT: `episode_idx`), `step_idx`, `ep_offset` (E), `ep_len` (E), and the
//! env's state columns (`proprio`, `state`, `qpos`, ...: any other numeric (N,) or (N, k)
//! dataset). Import reads one block of pixel chunks at a time (memory: one block plus one
//! episode) into a [`DatasetWriter`], which only gets its final name when complete. Export
//! writes the same layout through a temporary file name.
//!
//! Reading order: `read` (every libhdf5 call on a file we did not write: layout checks and
//! block reads) -> `worker` (runs `read` in a reader process, so libhdf5 crashing on a corrupt
//! file is an error) -> this file (the import: resizing, episode checks, writing) -> `export`.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use hdf5_metno as h5;

use fastlewm_data::{DatasetSpec, DatasetWriter, Episode, Meta};

use crate::InteropError;
use crate::resize::resize_frames;

mod export;
mod read;
mod worker;

pub use export::export_h5;
pub use read::Layout;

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

/// An opened SWM file whose layout has been checked; no pixel has been read yet. The file is
/// read by a reader process of its own (`worker.rs`), so a corrupt file that crashes libhdf5
/// is an error here, not a crash.
pub struct H5Source {
    path: PathBuf,
    reader: RefCell<worker::Worker>,
    /// The file's checked layout (sizes, columns, episodes).
    pub layout: Layout,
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
    /// compression filters, and that `ep_offset`/`ep_len` describe contiguous episodes covering
    /// all rows.
    pub fn open(path: &Path) -> Result<Self, InteropError> {
        if !path.is_file() {
            return Err(InteropError::file(path, "no such file"));
        }
        let (reader, layout) = worker::Worker::spawn(path)?;
        Ok(H5Source {
            path: path.to_path_buf(),
            reader: RefCell::new(reader),
            layout,
        })
    }

    /// The reader process's id (to watch it, or to test what its death does).
    pub fn reader_pid(&self) -> u32 {
        self.reader.borrow().pid()
    }

    pub fn episodes(&self) -> usize {
        self.layout.ep_len.len()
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
        let size = opts.image_size.unwrap_or(self.layout.image_size);
        if size == 0 {
            return Err(InteropError::file(out, "--image-size must be positive"));
        }
        let spec = DatasetSpec {
            env: opts.env.clone(),
            image_size: size,
            action_dim: self.layout.action_dim,
            state_columns: self
                .layout
                .state_columns
                .iter()
                .map(|c| (c.name.clone(), c.width))
                .collect(),
            policy: format!("stable-worldmodel import of {}", self.path.display()),
            seed: 0,
            max_episode_steps: self.layout.ep_len.iter().max().map_or(0, |l| *l as usize - 1),
            simulator: fastlewm_data::IMPORTED.to_string(),
        };
        let mut writer = DatasetWriter::create(out, spec, opts.force)?;
        let (src, a_dim) = (self.layout.image_size, self.layout.action_dim);
        let state_width: usize = self.layout.state_columns.iter().map(|c| c.width).sum();
        let block = self.layout.chunk_rows * PIXEL_CHUNK_ROWS.div_ceil(self.layout.chunk_rows);
        let mut episode = Episode::default();
        let (mut e, mut t) = (0usize, 0i64);
        // The file's id of the current episode: ids need not be 0..E (a split of a larger set
        // may keep its ids); they must be constant over each ep_offset/ep_len episode, and are
        // renumbered 0..E here.
        let mut id = 0i64;
        for a in (0..self.layout.rows).step_by(block) {
            let b = (a + block).min(self.layout.rows);
            let read::Block {
                frames,
                actions,
                ep_idx,
                step_idx,
                states: state_block,
            } = self.reader.borrow_mut().block(a, b)?;
            let frames = if size == src {
                frames
            } else {
                resize_frames(&frames, b - a, src, size)
            };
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
                            self.layout.episode_column, ep_idx[i], step_idx[i]
                        ),
                    ));
                }
                episode.pixels.extend_from_slice(&frames[i * fb..(i + 1) * fb]);
                episode.actions.extend_from_slice(&actions[i * a_dim..(i + 1) * a_dim]);
                for (c, v) in self.layout.state_columns.iter().zip(&state_block) {
                    episode.states.extend_from_slice(&v[i * c.width..(i + 1) * c.width]);
                }
                episode.len += 1;
                t += 1;
                if t == self.layout.ep_len[e] {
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
