//! The LeWM interop commands as a user runs them: import a LeWM checkpoint or a Fast-LeWM
//! release one, plan and open-loop with it, export it back, refuse a broken one; HDF5
//! export/import (with `--features hdf5`).

mod common;

use std::path::{Path, PathBuf};

use common::fastlewm;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../interop/tests/fixtures")
}

/// A 32 px Two-Room dataset (the fixture checkpoint's frame size).
fn collect(dir: &Path) {
    let (code, _, err) = fastlewm(&[
        "collect",
        "--episodes",
        "6",
        "--image-size",
        "32",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn imported_lewm_checkpoint_plans_and_exports_back() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, run, exp) = (tmp.path().join("ds"), tmp.path().join("run"), tmp.path().join("exp"));
    collect(&data);
    let lewm = fixtures().join("lewm_small");
    let import = |weights: &Path, out: &Path| {
        fastlewm(&[
            "import-lewm",
            "--weights",
            weights.to_str().unwrap(),
            "--config",
            lewm.join("config.json").to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let (code, out, err) = import(&lewm.join("weights.pt"), &run);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("env two-room"), "{out}");

    let (code, out, err) = fastlewm(&[
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--episodes",
        "1",
        "--samples",
        "10",
        "--iterations",
        "2",
        "--elites",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| two-room | lewm | full |"), "{out}");
    let ol = tmp.path().join("ol");
    let (code, _, err) = fastlewm(&[
        "openloop",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--starts",
        "4",
        "--out",
        ol.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(ol.join("openloop.json").is_file());

    // bench times the imported checkpoint's plans.
    let (code, out, err) = fastlewm(&[
        "bench",
        "plan",
        "--run",
        run.to_str().unwrap(),
        "--samples",
        "10",
        "--iterations",
        "2",
        "--repeats",
        "1",
        "--engine",
        "fused",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| lewm | fastlewm |"), "{out}");

    let (code, _, err) = fastlewm(&["export-lewm", run.to_str().unwrap(), "--out", exp.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for f in ["weights.pt", "model.safetensors", "config.json", "action_stats.json"] {
        assert!(exp.join(f).is_file(), "{f}");
    }
    // The export imports again (safetensors this time).
    let (code, _, err) = import(&exp.join("model.safetensors"), &tmp.path().join("run2"));
    assert_eq!(code, 0, "{err}");

    // A checkpoint with a renamed key: one line naming both names, nothing written.
    let mut map = fastlewm_interop::read_lewm_weights(&lewm.join("weights.pt")).unwrap();
    let t = map.remove("projector.net.1.running_var").unwrap();
    map.insert("projector.net.1.running_variance".into(), t);
    let bad = tmp.path().join("bad.safetensors");
    fastlewm_interop::tensors::write_safetensors(&bad, &map).unwrap();
    let bad_run = tmp.path().join("bad_run");
    let (code, _, err) = import(&bad, &bad_run);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("missing projector.net.1.running_var;")
            && err.contains("unexpected projector.net.1.running_variance"),
        "{err}"
    );
    assert!(!bad_run.exists());
}

#[test]
fn released_fast_lewm_checkpoint_plans_and_exports_back() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, run, exp) = (tmp.path().join("ds"), tmp.path().join("run"), tmp.path().join("exp"));
    collect(&data);
    let release = fixtures().join("release_small");
    // The whole-module pickle, as the authors publish `Fast-lewm_<env>_object.ckpt`.
    let (code, out, err) = fastlewm(&[
        "import-lewm",
        "--weights",
        release.join("Fast-lewm_object.ckpt").to_str().unwrap(),
        "--config",
        release.join("config.json").to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("Fast-LeWM (full)") && out.contains("env two-room"),
        "{out}"
    );
    // Planning with the release's self-consistency split.
    let (code, out, err) = fastlewm(&[
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--episodes",
        "1",
        "--samples",
        "10",
        "--iterations",
        "2",
        "--elites",
        "2",
        "--beta",
        "1",
        "--consistency-blocks",
        "2,3",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("| two-room | fast-lewm | full |"), "{out}");
    let (code, _, err) = fastlewm(&["export-lewm", run.to_str().unwrap(), "--out", exp.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // The export is the release's state dict and constructor arguments: it imports again.
    let (code, out, err) = fastlewm(&[
        "import-lewm",
        "--weights",
        exp.join("weights.pt").to_str().unwrap(),
        "--config",
        exp.join("config.json").to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        tmp.path().join("run2").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("Fast-LeWM (full)"), "{out}");
}

#[cfg(feature = "hdf5")]
#[test]
fn datasets_go_to_hdf5_and_back() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, file, back) = (tmp.path().join("ds"), tmp.path().join("ds.h5"), tmp.path().join("back"));
    collect(&data);
    let (code, out, err) = fastlewm(&[
        "dataset",
        "export-h5",
        data.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rows/s"), "{out}");
    let (code, out, err) = fastlewm(&[
        "dataset",
        "import-h5",
        file.to_str().unwrap(),
        "--out",
        back.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("rows/s") && out.contains("MB/s"), "{out}");
    // Same summary but for the path and the policy line (which names the HDF5 source).
    let info = |d: &Path| fastlewm(&["dataset", "info", d.to_str().unwrap()]).1;
    let (a, b) = (info(&data), info(&back));
    assert!(
        b.lines()
            .nth(1)
            .unwrap()
            .starts_with("env       two-room on imported (policy stable-worldmodel import"),
        "{b}"
    );
    assert_eq!(
        a.lines().skip(2).collect::<Vec<_>>(),
        b.lines().skip(2).collect::<Vec<_>>()
    );
    // The committed h5py file names its env nowhere: the flag supplies it.
    let swm = fixtures().join("swm_small.h5");
    let swm_out = tmp.path().join("swm");
    let (code, _, err) = fastlewm(&[
        "dataset",
        "import-h5",
        swm.to_str().unwrap(),
        "--out",
        swm_out.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("pass --env"), "{err}");
    let (code, out, err) = fastlewm(&[
        "dataset",
        "import-h5",
        swm.to_str().unwrap(),
        "--env",
        "pusht",
        "--image-size",
        "32",
        "--out",
        swm_out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("not imported: goal"), "{out}");
}

#[cfg(not(feature = "hdf5"))]
#[test]
fn hdf5_commands_say_how_to_get_them() {
    let (code, _, err) = fastlewm(&["dataset", "import-h5", "x.h5", "--out", "y"]);
    assert_eq!(code, 1);
    assert!(err.contains("--features hdf5") && err.contains("libhdf5-dev"), "{err}");
}
