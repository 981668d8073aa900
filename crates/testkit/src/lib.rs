//! What the tests that compare against the original Python tools share.
//!
//! Those tests (checkpoint parity with PyTorch, replays in stable-worldmodel and dm_control,
//! h5py read-back) need a Python with packages that a plain machine lacks. On a developer's
//! machine they skip with a printed notice; under CI (`CI` set, as `.ci/run` does after
//! `scripts/python-env`) a missing tool is a failure, so nothing is reported green that did
//! not run.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The workspace root (two levels above this crate).
pub fn project_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The project's venv, created by `scripts/python-env` from `scripts/python-requirements.txt`.
pub fn venv_python() -> PathBuf {
    project_root().join(".cache/torch-venv/bin/python")
}

/// Whether this run is CI's: there a missing reference tool fails the test.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// Whether `python` runs `check` (e.g. `"import torch"`) without error. Run from `/`, so a
/// folder named like a package in the working directory cannot stand in for it.
pub fn runs(python: &Path, check: &str) -> bool {
    Command::new(python)
        .args(["-c", check])
        .current_dir("/")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The first of `FASTLEWM_PYTHON`, the project venv and `python3` that runs `check`.
///
/// None (after printing why the caller skips) when there is none; under CI it panics instead,
/// naming `what` the test needed.
pub fn reference_python(check: &str, what: &str) -> Option<PathBuf> {
    let mut candidates = Vec::new();
    if let Ok(p) = std::env::var("FASTLEWM_PYTHON") {
        candidates.push(PathBuf::from(p));
    }
    candidates.push(venv_python());
    candidates.push(PathBuf::from("python3"));
    if let Some(found) = candidates.into_iter().find(|p| runs(p, check)) {
        return Some(found);
    }
    let why = format!("no Python with {what} (`{check}` fails; `bash scripts/python-env` installs it)");
    assert!(!in_ci(), "CI: {why}");
    eprintln!("note: {why}: skipped");
    None
}

/// Runs `script` with `args` under `python`, feeding `stdin`; panics with its output if it
/// fails, else returns its stdout.
pub fn run_python(python: &Path, script: &Path, args: &[&std::ffi::OsStr], stdin: &[u8]) -> String {
    let mut child = Command::new(python)
        .arg(script)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", python.display()));
    child.stdin.take().unwrap().write_all(stdin).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}: {}{}",
        script.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
