//! Reading a PyTorch `torch.save` file (the zip format of torch >= 1.6) holding a state dict,
//! without Python: the zip's `data.pkl` is run through a small pickle interpreter that knows
//! only what a state dict needs (dicts, tuples, strings, numbers, `OrderedDict`,
//! `_rebuild_tensor_v2`, `_rebuild_parameter` and persistent storage ids); each tensor's
//! bytes come from the zip entry `data/<key>`. Writing emits the same layout, which
//! `torch.load` reads back as an `OrderedDict` of tensors.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use safetensors::Dtype;

use crate::InteropError;
use crate::tensors::{HostTensor, TensorMap, Values, decode};

/// A pickled value, as far as a state dict needs one.
#[derive(Clone, Debug)]
enum Pv {
    None,
    /// A bool or float: never part of a tensor's description.
    Scalar,
    Int(i64),
    Str(String),
    Tuple(Vec<Pv>),
    List(Vec<Pv>),
    Dict(Vec<(Pv, Pv)>),
    Global(String),
    Storage {
        dtype: Dtype,
        key: String,
    },
    Tensor(Box<TensorRef>),
    /// A float (kept: module attributes such as a LayerNorm's eps are floats).
    Float(f64),
    /// An instance of a class resolved by name only (`torch.save(model)` pickles modules so):
    /// its class path and the state `BUILD` gave it (`Pv::None` until then).
    Object {
        class: String,
        state: Box<Pv>,
    },
    /// An object we do not interpret (its contents are never tensors of the state dict).
    Opaque,
    Mark,
}

#[derive(Clone, Debug)]
struct TensorRef {
    dtype: Dtype,
    key: String,
    offset: usize,
    shape: Vec<usize>,
    stride: Vec<usize>,
}

fn storage_dtype(class: &str) -> Option<Dtype> {
    Some(match class.rsplit('.').next()? {
        "FloatStorage" => Dtype::F32,
        "DoubleStorage" => Dtype::F64,
        "HalfStorage" => Dtype::F16,
        "BFloat16Storage" => Dtype::BF16,
        "LongStorage" => Dtype::I64,
        "IntStorage" => Dtype::I32,
        _ => return None,
    })
}

fn dtype_size(d: Dtype) -> usize {
    match d {
        Dtype::F64 | Dtype::I64 => 8,
        Dtype::F32 | Dtype::I32 => 4,
        _ => 2,
    }
}

/// The pickle machine: a stack, a memo and the few opcodes `torch.save` emits.
struct Unpickler<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Pv>,
    memo: HashMap<u32, Pv>,
}

impl<'a> Unpickler<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|e| *e <= self.data.len());
        let end = end.ok_or("data.pkl ends inside an opcode")?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn line(&mut self) -> Result<String, String> {
        let rest = &self.data[self.pos..];
        let n = rest
            .iter()
            .position(|b| *b == b'\n')
            .ok_or("unterminated line in data.pkl")?;
        let s = String::from_utf8_lossy(&rest[..n]).into_owned();
        self.pos += n + 1;
        Ok(s)
    }
    fn pop(&mut self) -> Result<Pv, String> {
        self.stack.pop().ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn pop_mark(&mut self) -> Result<Vec<Pv>, String> {
        let at = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Pv::Mark))
            .ok_or("pickle MARK missing")?;
        let items = self.stack.split_off(at + 1);
        self.stack.pop();
        Ok(items)
    }
    fn top(&mut self) -> Result<&mut Pv, String> {
        self.stack
            .last_mut()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn str(&mut self, n: usize) -> Result<Pv, String> {
        Ok(Pv::Str(String::from_utf8_lossy(self.take(n)?).into_owned()))
    }

    fn run(mut self) -> Result<Pv, String> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => {
                    self.u8()?;
                } // PROTO
                0x95 => {
                    self.take(8)?;
                } // FRAME
                b'.' => return self.pop(),
                b'(' => self.stack.push(Pv::Mark),
                b'N' => self.stack.push(Pv::None),
                0x88 | 0x89 => self.stack.push(Pv::Scalar),
                b'K' => {
                    let v = self.u8()? as i64;
                    self.stack.push(Pv::Int(v))
                }
                b'M' => {
                    let b = self.take(2)?;
                    self.stack.push(Pv::Int(u16::from_le_bytes([b[0], b[1]]) as i64))
                }
                b'J' => {
                    let v = self.u32()? as i32 as i64;
                    self.stack.push(Pv::Int(v))
                }
                0x8a => {
                    // LONG1: little-endian two's complement of n bytes.
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    if n > 8 {
                        return Err("integer wider than 64 bits in data.pkl".into());
                    }
                    let mut v: i64 = 0;
                    for (i, byte) in b.iter().enumerate() {
                        v |= (*byte as i64) << (8 * i);
                    }
                    if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                        v -= 1i64 << (8 * n);
                    }
                    self.stack.push(Pv::Int(v))
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.stack.push(Pv::Float(f64::from_be_bytes(b.try_into().unwrap())))
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let s = self.str(n)?;
                    self.stack.push(s)
                }
                0x8c | b'U' => {
                    let n = self.u8()? as usize;
                    let s = self.str(n)?;
                    self.stack.push(s)
                }
                b'T' => {
                    let n = self.u32()? as usize;
                    let s = self.str(n)?;
                    self.stack.push(s)
                }
                b'C' => {
                    let n = self.u8()? as usize;
                    self.take(n)?;
                    self.stack.push(Pv::Opaque)
                }
                b'B' => {
                    let n = self.u32()? as usize;
                    self.take(n)?;
                    self.stack.push(Pv::Opaque)
                }
                b'}' => self.stack.push(Pv::Dict(Vec::new())),
                b']' => self.stack.push(Pv::List(Vec::new())),
                b')' => self.stack.push(Pv::Tuple(Vec::new())),
                b't' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Pv::Tuple(items))
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err("pickle stack underflow".into());
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.stack.push(Pv::Tuple(items))
                }
                b'q' => {
                    let i = self.u8()? as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(i, v);
                }
                b'r' => {
                    let i = self.u32()?;
                    let v = self.top()?.clone();
                    self.memo.insert(i, v);
                }
                0x94 => {
                    let i = self.memo.len() as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(i, v);
                }
                b'h' | b'j' => {
                    let i = if op == b'h' { self.u8()? as u32 } else { self.u32()? };
                    let v = self.memo.get(&i).cloned().ok_or("pickle memo miss")?;
                    self.stack.push(v)
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    self.stack.push(Pv::Global(format!("{module}.{name}")))
                }
                0x93 => {
                    // STACK_GLOBAL
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Pv::Str(m), Pv::Str(n)) => self.stack.push(Pv::Global(format!("{m}.{n}"))),
                        _ => return Err("STACK_GLOBAL without strings".into()),
                    }
                }
                b'Q' => {
                    let pid = self.pop()?;
                    self.stack.push(persistent_storage(pid)?)
                }
                b'R' => {
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    self.stack.push(reduce(callable, args)?)
                }
                0x81 => {
                    // NEWOBJ: cls.__new__(cls, *args); its state comes with BUILD.
                    self.pop()?;
                    let cls = self.pop()?;
                    self.stack.push(object_of(cls))
                }
                b'b' => {
                    // BUILD: an object's state (a module's `__dict__`); other values keep theirs.
                    let state = self.pop()?;
                    if let Pv::Object { state: s, .. } = self.top()? {
                        *s = Box::new(state);
                    }
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    if let Pv::Dict(d) = self.top()? {
                        d.push((k, v))
                    }
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    if let Pv::Dict(d) = self.top()? {
                        let mut it = items.into_iter();
                        while let (Some(k), Some(v)) = (it.next(), it.next()) {
                            d.push((k, v));
                        }
                    }
                }
                b'a' => {
                    let v = self.pop()?;
                    if let Pv::List(l) = self.top()? {
                        l.push(v)
                    }
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    if let Pv::List(l) = self.top()? {
                        l.extend(items)
                    }
                }
                b'0' => {
                    self.pop()?;
                }
                other => return Err(format!("unsupported pickle opcode 0x{other:02x} in data.pkl")),
            }
        }
    }
}

/// `('storage', torch.FloatStorage, key, location, numel)` -> a storage reference.
fn persistent_storage(pid: Pv) -> Result<Pv, String> {
    let Pv::Tuple(items) = pid else {
        return Err("persistent id is not a tuple".into());
    };
    match items.as_slice() {
        [Pv::Str(tag), Pv::Global(class), Pv::Str(key), ..] if tag == "storage" => {
            let dtype = storage_dtype(class).ok_or_else(|| format!("unsupported storage type {class}"))?;
            Ok(Pv::Storage {
                dtype,
                key: key.clone(),
            })
        }
        _ => Err("persistent id is not a torch storage".into()),
    }
}

fn ints(v: &Pv) -> Option<Vec<usize>> {
    match v {
        Pv::Tuple(items) => items
            .iter()
            .map(|i| match i {
                Pv::Int(n) if *n >= 0 => Some(*n as usize),
                _ => None,
            })
            .collect(),
        _ => None,
    }
}

fn reduce(callable: Pv, args: Pv) -> Result<Pv, String> {
    let Pv::Global(name) = &callable else {
        return Ok(Pv::Opaque);
    };
    let args = match args {
        Pv::Tuple(a) => a,
        _ => return Ok(Pv::Opaque),
    };
    match name.as_str() {
        "collections.OrderedDict" => Ok(Pv::Dict(Vec::new())),
        "builtins.set" => Ok(args.into_iter().next().unwrap_or(Pv::List(Vec::new()))),
        "torch._utils._rebuild_tensor_v2" | "torch._utils._rebuild_tensor" => match args.as_slice() {
            [Pv::Storage { dtype, key }, Pv::Int(offset), size, stride, ..] => {
                let shape = ints(size).ok_or("tensor size is not a tuple of ints")?;
                let stride = ints(stride).ok_or("tensor stride is not a tuple of ints")?;
                Ok(Pv::Tensor(Box::new(TensorRef {
                    dtype: *dtype,
                    key: key.clone(),
                    offset: *offset as usize,
                    shape,
                    stride,
                })))
            }
            _ => Err("malformed _rebuild_tensor_v2 arguments".into()),
        },
        "torch._utils._rebuild_parameter" | "torch._utils._rebuild_parameter_with_state" => args
            .into_iter()
            .next()
            .ok_or_else(|| "empty _rebuild_parameter".to_string()),
        // copyreg's reconstructor (protocol < 2 objects): (cls, base, state).
        "copyreg._reconstructor" => Ok(args.into_iter().next().map_or(Pv::Opaque, object_of)),
        _ => Ok(object_of(callable)),
    }
}

/// A fresh instance of the class `cls` names (its state set by a later BUILD).
fn object_of(cls: Pv) -> Pv {
    match cls {
        Pv::Global(class) => Pv::Object {
            class,
            state: Box::new(Pv::None),
        },
        _ => Pv::Opaque,
    }
}

/// The value under `key` of a pickled dict.
fn dict_get<'a>(d: &'a Pv, key: &str) -> Option<&'a Pv> {
    match d {
        Pv::Dict(items) => items
            .iter()
            .find(|(k, _)| matches!(k, Pv::Str(s) if s == key))
            .map(|(_, v)| v),
        _ => None,
    }
}

/// What `module.state_dict()` would hold, from a pickled `nn.Module` object: its
/// `_parameters` and persistent `_buffers` under their dotted paths, then its `_modules`'.
fn module_tensors(module: &Pv, prefix: &str, out: &mut Vec<(String, TensorRef)>) {
    let Pv::Object { state, .. } = module else { return };
    let transient: Vec<String> = match dict_get(state, "_non_persistent_buffers_set") {
        Some(Pv::List(names)) => names
            .iter()
            .filter_map(|n| match n {
                Pv::Str(s) => Some(s.clone()),
                _ => None,
            })
            .collect(),
        _ => Vec::new(),
    };
    for part in ["_parameters", "_buffers"] {
        if let Some(Pv::Dict(items)) = dict_get(state, part) {
            for (k, v) in items {
                if let (Pv::Str(name), Pv::Tensor(t)) = (k, v)
                    && !(part == "_buffers" && transient.contains(name))
                {
                    out.push((format!("{prefix}{name}"), (**t).clone()));
                }
            }
        }
    }
    if let Some(Pv::Dict(children)) = dict_get(state, "_modules") {
        for (k, child) in children {
            if let Pv::Str(name) = k {
                module_tensors(child, &format!("{prefix}{name}."), out);
            }
        }
    }
}

/// Gathers a strided view of `storage` (element offsets) into a row-major tensor.
fn gather(storage: &Values, t: &TensorRef) -> Result<Values, String> {
    let n: usize = t.shape.iter().product();
    let mut idx = vec![0usize; t.shape.len()];
    let mut offsets = Vec::with_capacity(n);
    for _ in 0..n {
        offsets.push(t.offset + idx.iter().zip(&t.stride).map(|(i, s)| i * s).sum::<usize>());
        for d in (0..idx.len()).rev() {
            idx[d] += 1;
            if idx[d] < t.shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    let len = match storage {
        Values::F32(v) => v.len(),
        Values::I64(v) => v.len(),
    };
    if offsets.iter().any(|o| *o >= len) {
        return Err(format!("tensor view reaches past its storage data/{}", t.key));
    }
    Ok(match storage {
        Values::F32(v) => Values::F32(offsets.iter().map(|o| v[*o]).collect()),
        Values::I64(v) => Values::I64(offsets.iter().map(|o| v[*o]).collect()),
    })
}

/// The tensors of a state dict saved with `torch.save`, or of a whole module saved so
/// (`torch.save(model)`: classes are resolved by name only, never run; the tensors are what its
/// `state_dict()` would hold). A dict wrapping the state dict under `state_dict` or `model`
/// (Lightning, LeWM's `load_weights.py` convention) is unwrapped; non-tensor entries are skipped.
pub fn read_pt(path: &Path) -> Result<TensorMap, InteropError> {
    let err = |m: String| InteropError::file(path, m);
    let file = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|e| {
        err(format!(
            "not a torch.save zip archive ({e}); re-save it with torch >= 1.6"
        ))
    })?;
    let names: Vec<String> = zip.file_names().map(str::to_string).collect();
    let pkl = names
        .iter()
        .find(|n| n.ends_with("data.pkl"))
        .ok_or_else(|| err("no data.pkl in the archive: not a torch.save file".into()))?
        .clone();
    let prefix = pkl.trim_end_matches("data.pkl").to_string();
    let mut read = |name: &str| -> Result<Vec<u8>, InteropError> {
        let mut f = zip
            .by_name(name)
            .map_err(|e| err(format!("archive entry {name}: {e}")))?;
        let mut buf = Vec::with_capacity(f.size() as usize);
        f.read_to_end(&mut buf)
            .map_err(|e| err(format!("archive entry {name}: {e}")))?;
        Ok(buf)
    };
    let pickle = read(&pkl)?;
    let root = Unpickler {
        data: &pickle,
        pos: 0,
        stack: Vec::new(),
        memo: HashMap::new(),
    }
    .run()
    .map_err(|m| err(m.to_string()))?;
    let entries = match &root {
        Pv::Object { .. } => {
            let mut out = Vec::new();
            module_tensors(&root, "", &mut out);
            (!out.is_empty()).then_some(out)
        }
        _ => state_dict_entries(root),
    }
    .ok_or_else(|| err("data.pkl holds neither a dict of tensors nor a pickled module".into()))?;
    let mut storages: HashMap<String, Values> = HashMap::new();
    let mut out = TensorMap::new();
    for (key, t) in entries {
        if !storages.contains_key(&t.key) {
            let bytes = read(&format!("{prefix}data/{}", t.key))?;
            if bytes.len() % dtype_size(t.dtype) != 0 {
                return Err(err(format!("storage data/{} has a partial element", t.key)));
            }
            let values = decode(t.dtype, &bytes).expect("storage dtypes are all decodable");
            storages.insert(t.key.clone(), values);
        }
        let values = gather(&storages[&t.key], &t).map_err(|m| err(format!("{key}: {m}")))?;
        out.insert(key, HostTensor { shape: t.shape, values });
    }
    Ok(out)
}

/// (key, tensor) of the state dict inside `root`.
fn state_dict_entries(root: Pv) -> Option<Vec<(String, TensorRef)>> {
    let Pv::Dict(items) = root else { return None };
    let tensors: Vec<(String, TensorRef)> = items
        .iter()
        .filter_map(|(k, v)| match (k, v) {
            (Pv::Str(k), Pv::Tensor(t)) => Some((k.clone(), (**t).clone())),
            _ => None,
        })
        .collect();
    if !tensors.is_empty() {
        return Some(tensors);
    }
    for wrapper in ["state_dict", "model"] {
        if let Some((_, inner)) = items.iter().find(|(k, _)| matches!(k, Pv::Str(s) if s == wrapper)) {
            return state_dict_entries(inner.clone());
        }
    }
    None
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
