//! The binary built with `--features mujoco` (docs/mujoco.md): Cube and Reacher are collected
//! on MuJoCo by default, datasets say so, and a dataset is refused on other physics in one
//! line. Needs the exported scenes (`bash scripts/mujoco-scenes`); CI runs it in its MuJoCo stage.
#![cfg(feature = "mujoco")]

mod common;

use std::process::Command;

use common::fastlewm;

#[test]
fn mujoco_datasets_record_their_simulator_and_refuse_other_physics() {
    let tmp = tempfile::tempdir().unwrap();
    for (env, columns) in [("cube", "\"qpos\""), ("reacher", "\"qpos\"")] {
        let ds = tmp.path().join(env);
        let ds_s = ds.to_str().unwrap();
        let (code, out, err) = fastlewm(&[
            "collect",
            "--env",
            env,
            "--episodes",
            "2",
            "--image-size",
            "32",
            "--out",
            ds_s,
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("2 episodes"), "{out}");
        let meta = std::fs::read_to_string(ds.join("meta.json")).unwrap();
        assert!(
            meta.contains("\"simulator\": \"mujoco-3.17.0\"") && meta.contains(columns),
            "{meta}"
        );
        let (code, out, _) = fastlewm(&["dataset", "info", ds_s]);
        assert_eq!(code, 0);
        assert!(out.contains(&format!("env       {env} on mujoco-3.17.0")), "{out}");
        let (code, out, err) = fastlewm(&["dataset", "noop", ds_s]);
        assert!(code == 0 || err.contains("long enough"), "{out}{err}");

        // The same dataset on the native physics is refused, naming both simulators.
        let bin = std::env::var_os("FASTLEWM_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_fastlewm").into());
        let out = Command::new(bin)
            .args(["dataset", "noop", ds_s])
            .env("FASTLEWM_SIMULATOR", "native")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains("'mujoco-3.17.0'") && err.contains("'native'") && err.trim().lines().count() == 1,
            "{err}"
        );
    }
    // A bad choice is one line and a non-zero exit, before anything is written.
    let out = Command::new(env!("CARGO_BIN_EXE_fastlewm"))
        .args(["collect", "--env", "cube", "--episodes", "1", "--out"])
        .arg(tmp.path().join("never"))
        .env("FASTLEWM_SIMULATOR", "bullet")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0));
    assert!(
        err.contains("FASTLEWM_SIMULATOR=bullet") && err.trim().lines().count() == 1,
        "{err}"
    );
    assert!(!tmp.path().join("never").exists());
}
