use std::path::{Path, PathBuf};

use crate::npy::{DType, NpyArray};
use crate::{ActionStats, DataError, Meta};

/// An opened, validated dataset; columns are memory-mapped.
#[derive(Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    pub meta: Meta,
    pixels: NpyArray,
    action: NpyArray,
    ep_idx: NpyArray,
    step_idx: NpyArray,
    ep_offset: NpyArray,
    ep_len: NpyArray,
    states: Vec<NpyArray>,
}

fn open_column(dir: &Path, names: &[&str]) -> Result<NpyArray, DataError> {
    for n in names {
        let p = dir.join(format!("{n}.npy"));
        if p.exists() {
            return NpyArray::open(&p);
        }
    }
    Err(DataError::new(
        dir.join(format!("{}.npy", names[0])),
        "missing column file",
    ))
}

fn expect(a: &NpyArray, dtype: DType, shape: &[Option<usize>]) -> Result<(), DataError> {
    if a.dtype != dtype {
        return Err(DataError::new(
            &a.path,
            format!("dtype {} but the dataset needs {}", a.dtype.name(), dtype.name()),
        ));
    }
    let fits = a.shape.len() == shape.len() && a.shape.iter().zip(shape).all(|(g, e)| e.is_none_or(|e| e == *g));
    if !fits {
        let want: Vec<String> = shape.iter().map(|d| d.map_or("N".into(), |d| d.to_string())).collect();
        return Err(DataError::new(
            &a.path,
            format!("shape {:?} but the dataset needs [{}]", a.shape, want.join(", ")),
        ));
    }
    Ok(())
}

impl Dataset {
    /// Opens `dir` and checks everything a reader relies on: the metadata version, each
    /// column's presence, dtype, shape and length, and that the episode index columns
    /// describe contiguous episodes. Any problem is one error naming the file.
    pub fn open(dir: &Path) -> Result<Dataset, DataError> {
        if !dir.is_dir() {
            return Err(DataError::new(dir, "dataset directory not found"));
        }
        let meta = Meta::read(dir)?;
        let (n, e, s) = (Some(meta.frames), Some(meta.episodes), Some(meta.image_size));
        let pixels = open_column(dir, &["pixels"])?;
        expect(&pixels, DType::U8, &[n, s, s, Some(3)])?;
        let action = open_column(dir, &["action"])?;
        expect(&action, DType::F32, &[n, Some(meta.action_dim)])?;
        let ep_idx = open_column(dir, &["ep_idx", "episode_idx"])?;
        expect(&ep_idx, DType::I32, &[n])?;
        let step_idx = open_column(dir, &["step_idx"])?;
        expect(&step_idx, DType::I32, &[n])?;
        let ep_offset = open_column(dir, &["ep_offset"])?;
        expect(&ep_offset, DType::I64, &[e])?;
        let ep_len = open_column(dir, &["ep_len"])?;
        expect(&ep_len, DType::I32, &[e])?;
        let mut states = Vec::new();
        for c in &meta.state_columns {
            let a = open_column(dir, &[c.name.as_str()])?;
            expect(&a, DType::F32, &[n, Some(c.width)])?;
            states.push(a);
        }
        let ds = Dataset {
            dir: dir.to_path_buf(),
            meta,
            pixels,
            action,
            ep_idx,
            step_idx,
            ep_offset,
            ep_len,
            states,
        };
        ds.check_episodes()?;
        ds.check_values()?;
        Ok(ds)
    }

    /// Every action but each episode's last (NaN by convention: no action follows the last
    /// frame) and every state value must be finite; the first that is not is named by file,
    /// row, episode and step, so no NaN reaches training, statistics or evaluation.
    fn check_values(&self) -> Result<(), DataError> {
        let (off, len) = (self.ep_offset.as_i64(), self.ep_len.as_i32());
        let bad = |a: &NpyArray, r: usize, e: usize, t: usize, v: f32| {
            DataError::new(
                &a.path,
                format!("row {r} (episode {e}, step {t}) holds {v}: actions and states must be finite"),
            )
        };
        let a = self.meta.action_dim;
        let actions = self.action.as_f32();
        for e in 0..off.len() {
            let rows = off[e] as usize..off[e] as usize + len[e] as usize;
            for (t, r) in rows.clone().enumerate() {
                if t + 1 < rows.len()
                    && let Some(&v) = actions[r * a..(r + 1) * a].iter().find(|v| !v.is_finite())
                {
                    return Err(bad(&self.action, r, e, t, v));
                }
                for (c, col) in self.meta.state_columns.iter().zip(&self.states) {
                    let w = c.width;
                    if let Some(&v) = col.as_f32()[r * w..(r + 1) * w].iter().find(|v| !v.is_finite()) {
                        return Err(bad(col, r, e, t, v));
                    }
                }
            }
        }
        Ok(())
    }

    fn check_episodes(&self) -> Result<(), DataError> {
        let (off, len) = (self.ep_offset.as_i64(), self.ep_len.as_i32());
        let mut next = 0i64;
        for e in 0..off.len() {
            if off[e] != next || len[e] < 1 {
                return Err(DataError::new(
                    &self.ep_offset.path,
                    format!(
                        "episode {e}: offset {} and length {} do not continue the previous episode",
                        off[e], len[e]
                    ),
                ));
            }
            next += len[e] as i64;
        }
        if next as usize != self.len() {
            return Err(DataError::new(
                &self.ep_len.path,
                format!("episode lengths sum to {next}, not {} rows", self.len()),
            ));
        }
        let (ep, step) = (self.ep_idx.as_i32(), self.step_idx.as_i32());
        for e in 0..off.len() {
            for t in 0..len[e] as usize {
                let r = off[e] as usize + t;
                if ep[r] != e as i32 {
                    return Err(DataError::new(
                        &self.ep_idx.path,
                        format!("row {r} says episode {}, expected {e}", ep[r]),
                    ));
                }
                if step[r] != t as i32 {
                    return Err(DataError::new(
                        &self.step_idx.path,
                        format!("row {r} says step {}, expected {t}", step[r]),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Number of rows (env steps over all episodes).
    pub fn len(&self) -> usize {
        self.meta.frames
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn episodes(&self) -> usize {
        self.meta.episodes
    }

    pub fn image_size(&self) -> usize {
        self.meta.image_size
    }

    pub fn action_dim(&self) -> usize {
        self.meta.action_dim
    }

    /// Bytes of one frame (`S * S * 3`).
    pub fn frame_bytes(&self) -> usize {
        self.image_size() * self.image_size() * 3
    }

    /// The frame of row `r`, `[S, S, 3]` uint8.
    pub fn frame(&self, r: usize) -> &[u8] {
        let b = self.frame_bytes();
        &self.pixels.as_u8()[r * b..(r + 1) * b]
    }

    /// All actions, `[N, A]`, NaN on each episode's last row.
    pub fn actions(&self) -> &[f32] {
        self.action.as_f32()
    }

    pub fn action(&self, r: usize) -> &[f32] {
        let a = self.action_dim();
        &self.actions()[r * a..(r + 1) * a]
    }

    pub fn ep_idx(&self) -> &[i32] {
        self.ep_idx.as_i32()
    }

    pub fn step_idx(&self) -> &[i32] {
        self.step_idx.as_i32()
    }

    pub fn ep_offset(&self) -> &[i64] {
        self.ep_offset.as_i64()
    }

    pub fn ep_len(&self) -> &[i32] {
        self.ep_len.as_i32()
    }

    /// Rows of episode `e`.
    pub fn episode_rows(&self, e: usize) -> std::ops::Range<usize> {
        let o = self.ep_offset()[e] as usize;
        o..o + self.ep_len()[e] as usize
    }

    /// The env state of row `r`: the state columns side by side, in metadata order.
    pub fn state(&self, r: usize) -> Vec<f32> {
        let mut out = Vec::new();
        for (c, a) in self.meta.state_columns.iter().zip(&self.states) {
            out.extend_from_slice(&a.as_f32()[r * c.width..(r + 1) * c.width]);
        }
        out
    }

    /// Columns and their shapes, for summaries.
    pub fn columns(&self) -> Vec<(String, &'static str, Vec<usize>)> {
        let mut cols = vec![
            &self.pixels,
            &self.action,
            &self.ep_idx,
            &self.step_idx,
            &self.ep_offset,
            &self.ep_len,
        ];
        cols.extend(self.states.iter());
        cols.iter()
            .map(|a| {
                let name = a
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                (name, a.dtype.name(), a.shape.clone())
            })
            .collect()
    }

    /// Action mean/std over rows without NaN (LeWM's normaliser).
    pub fn action_stats(&self) -> Result<ActionStats, DataError> {
        ActionStats::from_actions(self.actions(), self.action_dim())
            .ok_or_else(|| DataError::new(&self.action.path, "no finite action rows to compute statistics from"))
    }

    /// Size of all column files on disk, in bytes.
    pub fn disk_bytes(&self) -> u64 {
        std::fs::read_dir(&self.dir)
            .map(|d| d.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum())
            .unwrap_or(0)
    }
}
