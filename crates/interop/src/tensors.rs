//! Named host tensors, the common currency of checkpoint conversion: what a `.pt` or
//! `.safetensors` file holds, before any key is renamed or any weight transposed.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::InteropError;

/// Element values. Floats of any width are widened or narrowed to f32 on read (our models are
/// f32); integers (BatchNorm's `num_batches_tracked`) stay i64.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

/// One tensor: row-major values and shape.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub values: Values,
}

/// A whole state dict, by key.
pub type TensorMap = BTreeMap<String, HostTensor>;

impl HostTensor {
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        HostTensor {
            shape,
            values: Values::F32(data),
        }
    }

    /// The f32 values, or `None` for an integer tensor.
    pub fn as_f32(&self) -> Option<&[f32]> {
        match &self.values {
            Values::F32(v) => Some(v),
            Values::I64(_) => None,
        }
    }

    fn dtype_and_bytes(&self) -> (Dtype, Vec<u8>) {
        match &self.values {
            Values::F32(v) => (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            Values::I64(v) => (Dtype::I64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        }
    }
}

/// Decodes little-endian `bytes` of `dtype` into values; `None` for a dtype we do not read.
pub fn decode(dtype: Dtype, bytes: &[u8]) -> Option<Values> {
    let f32s = |width: usize, f: &dyn Fn(&[u8]) -> f32| Values::F32(bytes.chunks_exact(width).map(f).collect());
    Some(match dtype {
        Dtype::F32 => f32s(4, &|b| f32::from_le_bytes(b.try_into().unwrap())),
        Dtype::F64 => f32s(8, &|b| f64::from_le_bytes(b.try_into().unwrap()) as f32),
        Dtype::F16 => f32s(2, &|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))),
        Dtype::BF16 => f32s(2, &|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16)),
        Dtype::I64 => Values::I64(
            bytes
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
                .collect(),
        ),
        Dtype::I32 => Values::I64(
            bytes
                .chunks_exact(4)
                .map(|b| i32::from_le_bytes(b.try_into().unwrap()) as i64)
                .collect(),
        ),
        _ => return None,
    })
}

/// IEEE half to single precision.
fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match (exp, frac) {
        (0, 0) => sign,
        (0, _) => {
            // Subnormal: normalise the fraction.
            let shift = frac.leading_zeros() - 21;
            sign | ((127 - 15 + 1 - shift) << 23) | ((frac << shift) & 0x3ff) << 13
        }
        (0x1f, _) => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

/// All tensors of a safetensors file.
pub fn read_safetensors(path: &Path) -> Result<TensorMap, InteropError> {
    let bytes = std::fs::read(path).map_err(|e| InteropError::file(path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| InteropError::file(path, format!("not a safetensors file: {e}")))?;
    let mut out = TensorMap::new();
    for (name, view) in st.iter() {
        let values = decode(view.dtype(), view.data())
            .ok_or_else(|| InteropError::file(path, format!("{name}: unsupported dtype {:?}", view.dtype())))?;
        out.insert(
            name.to_string(),
            HostTensor {
                shape: view.shape().to_vec(),
                values,
            },
        );
    }
    Ok(out)
}

/// The safetensors encoding of `map`.
pub fn safetensors_bytes(map: &TensorMap) -> Vec<u8> {
    let encoded: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = map
        .iter()
        .map(|(k, t)| {
            let (dtype, bytes) = t.dtype_and_bytes();
            (k.clone(), dtype, t.shape.clone(), bytes)
        })
        .collect();
    let views = encoded.iter().map(|(k, dtype, shape, bytes)| {
        (
            k.as_str(),
            TensorView::new(*dtype, shape.clone(), bytes).expect("shape matches the byte count"),
        )
    });
    safetensors::serialize(views, None).expect("in-memory safetensors serialisation")
}

/// Writes `map` as safetensors through a temporary name.
pub fn write_safetensors(path: &Path, map: &TensorMap) -> Result<(), InteropError> {
    write_atomic(path, &safetensors_bytes(map))
}

/// Writes `bytes` to `path` whole or not at all (fastlewm-files).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InteropError> {
    fastlewm_files::write_file(path, bytes).map_err(|e| InteropError::file(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_decodes() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert!(f16_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn safetensors_round_trip_keeps_dtypes() {
        let dir = tempfile::tempdir().unwrap();
        let mut map = TensorMap::new();
        map.insert(
            "w".into(),
            HostTensor::f32(vec![2, 3], vec![0.5, 1.0, -2.0, 3.0, 4.0, 5.0]),
        );
        map.insert(
            "n".into(),
            HostTensor {
                shape: vec![],
                values: Values::I64(vec![7]),
            },
        );
        let path = dir.path().join("x.safetensors");
        write_safetensors(&path, &map).unwrap();
        assert_eq!(read_safetensors(&path).unwrap(), map);
    }
}
