//! Runs the `fastlewm` binary as a user would: (exit code, stdout, stderr).

use std::process::Command;

/// The binary under test: `FASTLEWM_BIN` when set (a test binary carried to another machine
/// with its `fastlewm`, scripts/gpu-check.sh), else the one cargo built beside the tests.
pub fn fastlewm(args: &[&str]) -> (i32, String, String) {
    let bin = std::env::var_os("FASTLEWM_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_fastlewm").into());
    let out = Command::new(bin).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
