//! Helpers the checkpoint-parity tests share: fixture arrays, differences, the Python that
//! regenerates fixtures.

#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use burn::prelude::*;

use fastlewm_data::npy::NpyArray;

pub fn npy(dir: &Path, name: &str) -> NpyArray {
    NpyArray::open(&dir.join(format!("{name}.npy"))).unwrap()
}

pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

pub fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// Max of |got - want| / max(1, |want|): how costs are compared.
pub fn max_rel(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
        .fold(0.0, f32::max)
}

/// The reference Python that runs `check` (fastlewm-testkit: skips with a notice, fails
/// under CI when there is none).
pub fn python_with(check: &str, what: &str) -> Option<String> {
    fastlewm_testkit::reference_python(check, what).map(|p| p.to_string_lossy().into_owned())
}

/// Runs `scripts/<script>` with `args` under `py`; panics with its output if it fails and
/// returns its stdout.
pub fn run_script(py: &str, script: &str, args: &[&std::ffi::OsStr]) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts").join(script);
    let out = Command::new(py).arg(&path).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{script}: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}
