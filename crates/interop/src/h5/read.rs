//! Everything that calls the HDF5 library on a file we did not write: opening it, checking its
//! layout, and reading blocks of rows. It runs in the reader process (`worker.rs`), so errors
//! are plain messages, which the importing process prefixes with the file's path.

use std::path::Path;

use h5::types::{TypeDescriptor, VarLenUnicode};
use hdf5_metno as h5;
use ndarray::s;

use super::{PIXEL_CHUNK_ROWS, StateColumn};

/// The checked layout of an SWM file: what the importer needs to know before reading a pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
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
    /// Rows per chunk of `pixels`.
    pub chunk_rows: usize,
}

/// Rows `a..b` of every imported column, as stored (frames not yet resized).
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Block {
    pub frames: Vec<u8>,
    pub actions: Vec<f32>,
    pub ep_idx: Vec<i64>,
    pub step_idx: Vec<i64>,
    /// One vector per state column, row-major.
    pub states: Vec<Vec<f32>>,
}

fn is_int(t: &TypeDescriptor) -> bool {
    matches!(t, TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_))
}

fn is_numeric(t: &TypeDescriptor) -> bool {
    is_int(t) || matches!(t, TypeDescriptor::Float(_))
}

/// Opens `path` and checks every column the dataset format needs: presence, dtype, shape,
/// compression filters, and that `ep_offset`/`ep_len` describe contiguous episodes covering
/// all rows.
pub(super) fn open(path: &Path) -> Result<(h5::File, Layout), String> {
    let file = h5::File::open(path).map_err(|e| format!("not a readable HDF5 file (truncated?): {e}"))?;
    let names = file.member_names().map_err(|e| e.to_string())?;
    let column = |name: &str| -> Result<(h5::Dataset, Vec<usize>, TypeDescriptor), String> {
        let ds = file
            .dataset(name)
            .map_err(|_| format!("missing column `{name}` (the file has: {})", names.join(", ")))?;
        let dtype = ds
            .dtype()
            .and_then(|t| t.to_descriptor())
            .map_err(|e| format!("column `{name}`: {e}"))?;
        // The filter pipeline's parameters are parsed (and a bad one refused) before any
        // chunk is decoded: a corrupt blosc compressor code makes hdf5-metno's blosc filter
        // dereference a null name (found by fastlewm-fuzz, regressions/hdf5/segv-58f2c1a3fa1bde3c).
        ds.dcpl()
            .and_then(|p| p.get_filters())
            .map_err(|e| format!("column `{name}`: corrupt or unsupported compression: {e}"))?;
        let shape = ds.shape();
        Ok((ds, shape, dtype))
    };
    let (pixels, shape, dtype) = column("pixels")?;
    if shape.len() != 4 || shape[3] != 3 || shape[1] != shape[2] || shape[1] == 0 {
        return Err(format!("column `pixels` has shape {shape:?}, expected (N, S, S, 3)"));
    }
    if !matches!(dtype, TypeDescriptor::Unsigned(h5::types::IntSize::U1)) {
        return Err(format!("column `pixels` is {dtype}, expected uint8"));
    }
    let (rows, image_size) = (shape[0], shape[1]);
    let chunk_rows = pixels.chunk().map_or(PIXEL_CHUNK_ROWS, |c| c[0].max(1));
    let (_, shape, dtype) = column("action")?;
    if shape.len() != 2 || shape[0] != rows || !matches!(dtype, TypeDescriptor::Float(_)) {
        return Err(format!(
            "column `action` is {dtype} {shape:?}, expected float ({rows}, A)"
        ));
    }
    let action_dim = shape[1];
    let episode_column = ["ep_idx", "episode_idx"]
        .into_iter()
        .find(|n| names.iter().any(|m| m == n))
        .ok_or_else(|| {
            format!(
                "missing column `ep_idx` or `episode_idx` (the file has: {})",
                names.join(", ")
            )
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
            return Err(format!(
                "column `{name}` is {dtype} {shape:?}, expected integer ({want})"
            ));
        }
    }
    let read_ints = |name: &str| -> Result<Vec<i64>, String> {
        let ds = file.dataset(name).map_err(|e| e.to_string())?;
        let need = ds.size() as u64 * 8;
        if let Some(have) = fastlewm_data::memory::available_memory()
            && need > have
        {
            return Err(format!(
                "column `{name}` claims {} values ({}), more than the {} available: a corrupt header?",
                ds.size(),
                fastlewm_data::memory::gib(need),
                fastlewm_data::memory::gib(have)
            ));
        }
        ds.read_raw::<i64>().map_err(|e| format!("column `{name}`: {e}"))
    };
    let (ep_offset, ep_len) = (read_ints("ep_offset")?, read_ints("ep_len")?);
    if ep_offset.len() != ep_len.len() {
        return Err(format!(
            "`ep_offset` has {} episodes but `ep_len` has {}",
            ep_offset.len(),
            ep_len.len()
        ));
    }
    let mut next = 0i64;
    for (e, (o, l)) in ep_offset.iter().zip(&ep_len).enumerate() {
        if *o != next || *l < 1 {
            return Err(format!(
                "episode {e}: ep_offset {o} and ep_len {l} do not continue the previous episode at row {next}"
            ));
        }
        next += l;
    }
    if next as usize != rows {
        return Err(format!("`ep_len` sums to {next}, not the {rows} rows of `pixels`"));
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
        return Err(format!(
            "{block} rows of {image_size} px frames, {action_dim}-d actions and {widths} state values \
             would need {}, more than the {} available: a corrupt header?",
            fastlewm_data::memory::gib(need.min(u64::MAX as u128) as u64),
            fastlewm_data::memory::gib(have)
        ));
    }
    let env = file
        .attr("env")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .ok()
        .map(|s| s.as_str().to_string());
    let layout = Layout {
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
    };
    Ok((file, layout))
}

/// Reads rows `a..b` of every column the import copies.
pub(super) fn block(file: &h5::File, layout: &Layout, a: usize, b: usize) -> Result<Block, String> {
    let read_err = |column: &str, e: h5::Error| format!("column `{column}` rows {a}..{b}: {e}");
    let dataset = |name: &str| file.dataset(name).map_err(|e| read_err(name, e));
    let frames = dataset("pixels")?
        .read_slice::<u8, _, ndarray::Ix4>(s![a..b, .., .., ..])
        .map_err(|e| read_err("pixels", e))?
        .into_raw_vec_and_offset()
        .0;
    let actions = dataset("action")?
        .read_slice_2d::<f32, _>(s![a..b, ..])
        .map_err(|e| read_err("action", e))?
        .into_raw_vec_and_offset()
        .0;
    let ints = |name: &str| {
        dataset(name)?
            .read_slice_1d::<i64, _>(s![a..b])
            .map(|v| v.to_vec())
            .map_err(|e| read_err(name, e))
    };
    let (ep_idx, step_idx) = (ints(&layout.episode_column)?, ints("step_idx")?);
    let mut states = Vec::with_capacity(layout.state_columns.len());
    for c in &layout.state_columns {
        let ds = dataset(&c.name)?;
        let v = if c.one_dim {
            ds.read_slice_1d::<f32, _>(s![a..b]).map(|v| v.to_vec())
        } else {
            ds.read_slice_2d::<f32, _>(s![a..b, ..])
                .map(|v| v.into_raw_vec_and_offset().0)
        };
        states.push(v.map_err(|e| read_err(&c.name, e))?);
    }
    Ok(Block {
        frames,
        actions,
        ep_idx,
        step_idx,
        states,
    })
}
