//! Minimal numpy `.npy` (format 1.0) reading and streaming writing for the dtypes the
//! dataset uses. Files are plain numpy: `np.load(path, mmap_mode="r")` reads them.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use crate::DataError;

const MAGIC: &[u8] = b"\x93NUMPY";
/// Every header we write is padded to this many bytes, so the shape can be rewritten in
/// place when a streamed column is finished, and data starts 64-byte aligned.
const HEADER_LEN: usize = 128;

/// The element types a dataset column may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    U8,
    I32,
    I64,
    F32,
}

impl DType {
    pub fn descr(self) -> &'static str {
        match self {
            DType::U8 => "|u1",
            DType::I32 => "<i4",
            DType::I64 => "<i8",
            DType::F32 => "<f4",
        }
    }

    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::I32 => 4,
            DType::I64 => 8,
            DType::F32 => 4,
        }
    }

    fn parse(descr: &str) -> Option<DType> {
        match descr {
            "|u1" | "<u1" | "u1" => Some(DType::U8),
            "<i4" => Some(DType::I32),
            "<i8" => Some(DType::I64),
            "<f4" => Some(DType::F32),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "uint8",
            DType::I32 => "int32",
            DType::I64 => "int64",
            DType::F32 => "float32",
        }
    }
}

fn header_text(dtype: DType, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape
    );
    let mut out = Vec::with_capacity(HEADER_LEN);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&((HEADER_LEN - 10) as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    assert!(out.len() < HEADER_LEN, "npy header too long");
    out.resize(HEADER_LEN - 1, b' ');
    out.push(b'\n');
    out
}

/// Streams rows of one column to a `.npy` file; the row count is fixed up by `finish`.
pub struct NpyWriter {
    path: PathBuf,
    file: std::io::BufWriter<File>,
    dtype: DType,
    row_shape: Vec<usize>,
    rows: usize,
}

impl NpyWriter {
    pub fn create(path: &Path, dtype: DType, row_shape: &[usize]) -> Result<Self, DataError> {
        let file = File::create(path).map_err(|e| DataError::io(path, e))?;
        let mut file = std::io::BufWriter::with_capacity(1 << 20, file);
        let mut shape = vec![0];
        shape.extend_from_slice(row_shape);
        file.write_all(&header_text(dtype, &shape))
            .map_err(|e| DataError::io(path, e))?;
        Ok(NpyWriter {
            path: path.to_path_buf(),
            file,
            dtype,
            row_shape: row_shape.to_vec(),
            rows: 0,
        })
    }

    fn row_len(&self) -> usize {
        self.row_shape.iter().product()
    }

    /// Appends whole rows given as raw little-endian bytes.
    pub fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), DataError> {
        let row_bytes = self.row_len() * self.dtype.size();
        assert!(
            row_bytes > 0 && bytes.len().is_multiple_of(row_bytes),
            "partial row written to {:?}",
            self.path
        );
        self.file.write_all(bytes).map_err(|e| DataError::io(&self.path, e))?;
        self.rows += bytes.len() / row_bytes;
        Ok(())
    }

    pub fn write_f32(&mut self, v: &[f32]) -> Result<(), DataError> {
        assert_eq!(self.dtype, DType::F32);
        self.write_bytes(bytemuck::cast_slice(v))
    }

    pub fn write_i32(&mut self, v: &[i32]) -> Result<(), DataError> {
        assert_eq!(self.dtype, DType::I32);
        self.write_bytes(bytemuck::cast_slice(v))
    }

    pub fn write_i64(&mut self, v: &[i64]) -> Result<(), DataError> {
        assert_eq!(self.dtype, DType::I64);
        self.write_bytes(bytemuck::cast_slice(v))
    }

    /// Rewrites the header with the final row count and flushes to disk.
    pub fn finish(&mut self) -> Result<usize, DataError> {
        let path = &self.path;
        self.file.flush().map_err(|e| DataError::io(path, e))?;
        let mut shape = vec![self.rows];
        shape.extend_from_slice(&self.row_shape);
        let file = self.file.get_mut();
        file.seek(SeekFrom::Start(0)).map_err(|e| DataError::io(path, e))?;
        file.write_all(&header_text(self.dtype, &shape))
            .map_err(|e| DataError::io(path, e))?;
        file.sync_all().map_err(|e| DataError::io(path, e))?;
        Ok(self.rows)
    }
}

/// A memory-mapped `.npy` column with its parsed header.
pub struct NpyArray {
    pub path: PathBuf,
    pub dtype: DType,
    pub shape: Vec<usize>,
    map: Mmap,
    offset: usize,
}

impl std::fmt::Debug for NpyArray {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "NpyArray({}, {}, {:?})",
            self.path.display(),
            self.dtype.name(),
            self.shape
        )
    }
}

impl NpyArray {
    /// Opens and validates a `.npy` file: magic, version, header, dtype, C order, and that
    /// the file holds exactly the bytes its shape promises (catches truncation).
    pub fn open(path: &Path) -> Result<Self, DataError> {
        let file = File::open(path).map_err(|e| DataError::io(path, e))?;
        // SAFETY: the dataset files are treated as read-only while open; a concurrent writer
        // would be a misuse the format cannot defend against.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| DataError::io(path, e))?;
        let bad = |msg: &str| DataError::new(path, format!("not a valid .npy file: {msg}"));
        if map.len() < 10 || &map[..6] != MAGIC {
            return Err(bad("missing numpy magic"));
        }
        let (major, header_len, start) = match map[6] {
            1 => (1, u16::from_le_bytes([map[8], map[9]]) as usize, 10),
            2 | 3 => {
                if map.len() < 12 {
                    return Err(bad("truncated header"));
                }
                (
                    map[6],
                    u32::from_le_bytes([map[8], map[9], map[10], map[11]]) as usize,
                    12,
                )
            }
            v => return Err(bad(&format!("unsupported format version {v}"))),
        };
        let _ = major;
        let offset = start + header_len;
        if map.len() < offset {
            return Err(bad("truncated header"));
        }
        let header = std::str::from_utf8(&map[start..offset]).map_err(|_| bad("header is not text"))?;
        let descr = dict_value(header, "descr").ok_or_else(|| bad("header has no 'descr'"))?;
        let descr = descr.trim_matches(|c| c == '\'' || c == '"');
        let dtype = DType::parse(descr).ok_or_else(|| DataError::new(path, format!("unsupported dtype '{descr}'")))?;
        let fortran = dict_value(header, "fortran_order").ok_or_else(|| bad("header has no 'fortran_order'"))?;
        if fortran.trim() != "False" {
            return Err(DataError::new(path, "Fortran-ordered arrays are not supported"));
        }
        let shape_text = dict_value(header, "shape").ok_or_else(|| bad("header has no 'shape'"))?;
        let shape = parse_shape(shape_text).ok_or_else(|| bad("unreadable shape"))?;
        let expected = shape.iter().product::<usize>() * dtype.size();
        let got = map.len() - offset;
        if got != expected {
            return Err(DataError::new(
                path,
                format!("holds {got} data bytes but its shape {shape:?} needs {expected} (truncated or corrupt)"),
            ));
        }
        if !offset.is_multiple_of(dtype.size()) {
            return Err(bad("data is not aligned to its element size"));
        }
        Ok(NpyArray {
            path: path.to_path_buf(),
            dtype,
            shape,
            map,
            offset,
        })
    }

    /// Number of rows (first dimension).
    pub fn rows(&self) -> usize {
        self.shape.first().copied().unwrap_or(0)
    }

    /// Elements per row.
    pub fn row_len(&self) -> usize {
        self.shape.iter().skip(1).product()
    }

    pub fn bytes(&self) -> &[u8] {
        &self.map[self.offset..]
    }

    pub fn as_u8(&self) -> &[u8] {
        assert_eq!(self.dtype, DType::U8);
        self.bytes()
    }

    pub fn as_f32(&self) -> &[f32] {
        assert_eq!(self.dtype, DType::F32);
        bytemuck::cast_slice(self.bytes())
    }

    pub fn as_i32(&self) -> &[i32] {
        assert_eq!(self.dtype, DType::I32);
        bytemuck::cast_slice(self.bytes())
    }

    pub fn as_i64(&self) -> &[i64] {
        assert_eq!(self.dtype, DType::I64);
        bytemuck::cast_slice(self.bytes())
    }
}

/// The text after `'key':` up to the next top-level comma (a shape tuple keeps its commas).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_single = format!("'{key}'");
    let pat_double = format!("\"{key}\"");
    let at = header.find(&pat_single).or_else(|| header.find(&pat_double))? + key.len() + 2;
    let rest = header[at..].trim_start().strip_prefix(':')?.trim_start();
    let mut depth = 0;
    for (i, c) in rest.char_indices() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    return Some(&rest[..=i]);
                }
            }
            ',' | '}' if depth == 0 => return Some(rest[..i].trim()),
            _ => {}
        }
    }
    None
}

fn parse_shape(text: &str) -> Option<Vec<usize>> {
    let inner = text.trim().strip_prefix('(')?.strip_suffix(')')?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&path, DType::F32, &[2]).unwrap();
        w.write_f32(&[1.0, 2.0, 3.0, f32::NAN]).unwrap();
        assert_eq!(w.finish().unwrap(), 2);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 128 + 16);
        let header = std::str::from_utf8(&bytes[10..128]).unwrap();
        assert!(
            header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }"),
            "{header}"
        );
        let a = NpyArray::open(&path).unwrap();
        assert_eq!(a.shape, vec![2, 2]);
        assert_eq!(&a.as_f32()[..3], &[1.0, 2.0, 3.0]);
        assert!(a.as_f32()[3].is_nan());
    }

    #[test]
    fn one_dimensional_shape_has_trailing_comma() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.npy");
        let mut w = NpyWriter::create(&path, DType::I64, &[]).unwrap();
        w.write_i64(&[5, 6, 7]).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(std::str::from_utf8(&bytes[10..128]).unwrap().contains("'shape': (3,)"));
        assert_eq!(NpyArray::open(&path).unwrap().as_i64(), &[5, 6, 7]);
    }

    #[test]
    fn truncated_and_garbage_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.npy");
        let mut w = NpyWriter::create(&path, DType::I32, &[]).unwrap();
        w.write_i32(&[1, 2, 3, 4]).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let err = NpyArray::open(&path).unwrap_err().to_string();
        assert!(err.contains("c.npy") && err.contains("truncated"), "{err}");
        std::fs::write(&path, b"hello world, not numpy").unwrap();
        assert!(NpyArray::open(&path).unwrap_err().to_string().contains("magic"));
        std::fs::write(&path, b"").unwrap();
        assert!(NpyArray::open(&path).is_err());
    }

    #[test]
    fn parses_headers_numpy_writes() {
        assert_eq!(parse_shape("(100, 64, 64, 3)"), Some(vec![100, 64, 64, 3]));
        assert_eq!(parse_shape("(7,)"), Some(vec![7]));
        assert_eq!(parse_shape("()"), Some(vec![]));
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 2), }";
        assert_eq!(dict_value(h, "shape"), Some("(3, 2)"));
        assert_eq!(dict_value(h, "descr"), Some("'<f4'"));
    }
}
