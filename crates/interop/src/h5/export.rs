//! Our datasets -> stable-worldmodel HDF5 files (written in-process: the file is ours).

use std::path::Path;

use h5::filters::BloscShuffle;
use h5::types::VarLenUnicode;
use hdf5_metno as h5;
use ndarray::{ArrayView1, ArrayView2, ArrayView4, s};

use fastlewm_data::Dataset;
use fastlewm_data::npy::NpyArray;

use super::{CLEVEL, PIXEL_CHUNK_ROWS, blosc_threads};
use crate::InteropError;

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
