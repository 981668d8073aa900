//! PyTorch `torch.save` files. Reading goes through burn's `pytorch-reader` (no Python, no
//! code run): state dicts, Lightning checkpoints and whole pickled modules (`torch.save(model)`,
//! read as the tensors its `state_dict()` would hold) in every container torch has written.
//! Measured on the Fast-LeWM release's three formats (docs/lewm-interop.md) it reads what the
//! hand-written reader it replaced read. Writing emits the zip layout of torch >= 1.6
//! with a plain `OrderedDict` of tensors, which `torch.load(..., weights_only=True)` accepts.

use std::path::Path;

use pytorch_reader::{DType, PytorchReader};
use safetensors::Dtype;

use crate::InteropError;
use crate::tensors::{HostTensor, TensorMap, Values, decode};

/// The element types [`decode`] reads (floats become f32, integers i64), by safetensors' names.
/// The reader hands back native-endian bytes: little-endian on every target we build for.
fn element_type(d: DType) -> Option<Dtype> {
    Some(match d {
        DType::F64 => Dtype::F64,
        DType::F32 => Dtype::F32,
        DType::F16 => Dtype::F16,
        DType::BF16 => Dtype::BF16,
        DType::I64 => Dtype::I64,
        DType::I32 => Dtype::I32,
        _ => return None,
    })
}

/// The tensors of a `torch.save` file: a state dict, a dict wrapping one under `state_dict`
/// (Lightning) or `model` (LeWM's `load_weights.py`), or a whole module. Nested dicts come
/// back with dotted keys, so a wrapper is removed as a key prefix; non-tensor entries are
/// skipped.
pub fn read_pt(path: &Path) -> Result<TensorMap, InteropError> {
    let err = |m: String| InteropError::file(path, m);
    let reader = PytorchReader::new(path).map_err(|e| err(format!("not a readable torch.save file: {e}")))?;
    let mut tensors: Vec<(String, pytorch_reader::Tensor)> = reader.into_tensors().into_iter().collect();
    if tensors.is_empty() {
        return Err(err("holds no tensors: not a state dict, checkpoint or module".into()));
    }
    if tensors.iter().any(|(k, _)| k.starts_with("state_dict.")) {
        tensors = tensors
            .into_iter()
            .filter_map(|(k, t)| k.strip_prefix("state_dict.").map(|k| (k.to_string(), t)))
            .collect();
    }
    let mut out = TensorMap::new();
    for (key, t) in tensors {
        let unread = || {
            err(format!(
                "{key} has element type {:?}, which fastlewm does not read",
                t.dtype()
            ))
        };
        let dtype = element_type(t.dtype()).ok_or_else(unread)?;
        let bytes = t.read().map_err(|e| err(e.to_string()))?;
        let values = decode(dtype, &bytes).ok_or_else(unread)?;
        out.insert(
            key,
            HostTensor {
                shape: t.shape().to_vec(),
                values,
            },
        );
    }
    Ok(out)
}

/// Pickle opcodes the writer emits.
mod op {
    pub const PROTO: u8 = 0x80;
    pub const GLOBAL: u8 = b'c';
    pub const EMPTY_TUPLE: u8 = b')';
    pub const REDUCE: u8 = b'R';
    pub const MARK: u8 = b'(';
    pub const TUPLE: u8 = b't';
    pub const BINUNICODE: u8 = b'X';
    pub const BININT: u8 = b'J';
    pub const NEWFALSE: u8 = 0x89;
    pub const BINPERSID: u8 = b'Q';
    pub const SETITEMS: u8 = b'u';
    pub const STOP: u8 = b'.';
}

fn push_str(out: &mut Vec<u8>, s: &str) {
    out.push(op::BINUNICODE);
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn push_int_tuple(out: &mut Vec<u8>, v: &[usize]) {
    out.push(op::MARK);
    for x in v {
        out.push(op::BININT);
        out.extend_from_slice(&(*x as i32).to_le_bytes());
    }
    out.push(op::TUPLE);
}

fn push_ordered_dict(out: &mut Vec<u8>) {
    out.push(op::GLOBAL);
    out.extend_from_slice(b"collections\nOrderedDict\n");
    out.push(op::EMPTY_TUPLE);
    out.push(op::REDUCE);
}

/// `data.pkl` of an `OrderedDict` whose i-th tensor lives in storage `data/i`.
fn state_dict_pickle(map: &TensorMap) -> Vec<u8> {
    let mut out = vec![op::PROTO, 2];
    push_ordered_dict(&mut out);
    out.push(op::MARK);
    for (i, (key, t)) in map.iter().enumerate() {
        push_str(&mut out, key);
        out.push(op::GLOBAL);
        out.extend_from_slice(b"torch._utils\n_rebuild_tensor_v2\n");
        out.push(op::MARK);
        // Persistent id: ('storage', torch.<Type>Storage, key, 'cpu', numel).
        out.push(op::MARK);
        push_str(&mut out, "storage");
        out.push(op::GLOBAL);
        let class = match t.values {
            Values::F32(_) => "FloatStorage",
            Values::I64(_) => "LongStorage",
        };
        out.extend_from_slice(format!("torch\n{class}\n").as_bytes());
        push_str(&mut out, &i.to_string());
        push_str(&mut out, "cpu");
        out.push(op::BININT);
        out.extend_from_slice(&(t.shape.iter().product::<usize>() as i32).to_le_bytes());
        out.push(op::TUPLE);
        out.push(op::BINPERSID);
        out.push(op::BININT);
        out.extend_from_slice(&0i32.to_le_bytes());
        push_int_tuple(&mut out, &t.shape);
        let mut stride = vec![1usize; t.shape.len()];
        for d in (0..t.shape.len().saturating_sub(1)).rev() {
            stride[d] = stride[d + 1] * t.shape[d + 1];
        }
        push_int_tuple(&mut out, &stride);
        out.push(op::NEWFALSE);
        push_ordered_dict(&mut out);
        out.push(op::TUPLE);
        out.push(op::REDUCE);
    }
    out.push(op::SETITEMS);
    out.push(op::STOP);
    out
}

/// Writes `map` as a `torch.save` zip (archive name `weights`), through a temporary name.
pub fn write_pt(path: &Path, map: &TensorMap) -> Result<(), InteropError> {
    use std::io::Write;
    let err = |e: &dyn std::fmt::Display| InteropError::file(path, e);
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut buf);
        let stored = zip::write::FileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file(true);
        let mut entry = |name: &str, bytes: &[u8]| -> zip::result::ZipResult<()> {
            zip.start_file(format!("weights/{name}"), stored)?;
            zip.write_all(bytes)?;
            Ok(())
        };
        entry("data.pkl", &state_dict_pickle(map)).map_err(|e| err(&e))?;
        entry("byteorder", b"little").map_err(|e| err(&e))?;
        for (i, t) in map.values().enumerate() {
            let bytes: Vec<u8> = match &t.values {
                Values::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                Values::I64(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            };
            entry(&format!("data/{i}"), &bytes).map_err(|e| err(&e))?;
        }
        entry("version", b"3\n").map_err(|e| err(&e))?;
        zip.finish().map_err(|e| err(&e))?;
    }
    crate::tensors::write_atomic(path, &buf.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_state_dicts_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut map = TensorMap::new();
        map.insert(
            "a.weight".into(),
            HostTensor::f32(vec![2, 3], vec![1., 2., 3., 4., 5., 6.]),
        );
        map.insert("b".into(), HostTensor::f32(vec![1], vec![-0.25]));
        map.insert(
            "bn.num_batches_tracked".into(),
            HostTensor {
                shape: vec![],
                values: Values::I64(vec![300]),
            },
        );
        let path = dir.path().join("w.pt");
        write_pt(&path, &map).unwrap();
        assert_eq!(read_pt(&path).unwrap(), map);
    }

    #[test]
    fn non_torch_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.pt");
        std::fs::write(&path, b"not a zip").unwrap();
        let e = read_pt(&path).unwrap_err().to_string();
        assert!(e.contains("w.pt") && e.contains("torch.save"), "{e}");
    }
}
