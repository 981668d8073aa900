//! The binary's dataset commands and their errors, run as a user would.

mod common;

use common::fastlewm;

#[test]
fn collect_info_noop_and_their_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    let (code, out, err) = fastlewm(&[
        "collect",
        "--env",
        "two-room",
        "--episodes",
        "30",
        "--image-size",
        "32",
        "--out",
        ds_s,
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("30 episodes"), "{out}");

    let (code, out, _) = fastlewm(&["dataset", "info", ds_s]);
    assert_eq!(code, 0);
    assert!(
        out.contains("episodes  30") && out.contains("pixels") && out.contains(", 32, 32, 3]"),
        "{out}"
    );
    let (code, out, _) = fastlewm(&["dataset", "noop", ds_s]);
    assert_eq!(code, 0);
    assert!(out.contains("do-nothing solves"), "{out}");

    // Collecting over an existing dataset is refused, and leaves it intact.
    let (code, _, err) = fastlewm(&["collect", "--episodes", "2", "--image-size", "32", "--out", ds_s]);
    assert_eq!(code, 1);
    assert!(err.contains("already exists"), "{err}");
    assert_eq!(fastlewm(&["dataset", "info", ds_s]).0, 0);

    let (code, _, err) = fastlewm(&["collect", "--env", "mars", "--episodes", "2", "--out", "x"]);
    assert_eq!(code, 1);
    assert!(
        err.trim()
            .starts_with("error: x: unknown environment 'mars' (known: two-room"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1);

    std::fs::remove_file(ds.join("step_idx.npy")).unwrap();
    let (code, _, err) = fastlewm(&["dataset", "info", ds_s]);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("step_idx.npy: missing column file"), "{err}");
    assert!(!err.contains("panicked"));
}

/// `--force` replaces only what fastlewm wrote, and no output lands inside an input (issue 21
/// item 10; before: `collect --force` deleted any directory, `probe --out DATA/meta.json`
/// overwrote the dataset's metadata).
#[test]
fn force_replaces_only_fastlewm_outputs_and_outputs_stay_outside_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let mine = tmp.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "not fastlewm's").unwrap();
    let mine_s = mine.to_str().unwrap();
    let collect = |out: &str| {
        fastlewm(&[
            "collect",
            "--episodes",
            "2",
            "--image-size",
            "32",
            "--out",
            out,
            "--force",
        ])
    };
    let (code, _, err) = collect(mine_s);
    assert_eq!(code, 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("not a fastlewm dataset") && err.contains("notes.txt"),
        "{err}"
    );
    assert!(mine.join("notes.txt").is_file());
    // A dataset is replaced, as is an empty directory.
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    assert_eq!(collect(ds_s).0, 0);
    assert_eq!(collect(ds_s).0, 0);
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_eq!(collect(empty.to_str().unwrap()).0, 0);

    let meta = std::fs::read(ds.join("meta.json")).unwrap();
    // The outputs are named inside the dataset (a temporary directory's random name may hold
    // any letter, so they are joined, not substituted into a template).
    let (inside_meta, inside_ol) = (ds.join("meta.json"), ds.join("ol"));
    for (command, out) in [("eval", &inside_meta), ("openloop", &inside_ol)] {
        let args = [command, "--run", "r", "--data", ds_s, "--out", out.to_str().unwrap()];
        let (code, _, err) = fastlewm(&args);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains("lies inside the input"), "{err}");
    }
    assert_eq!(std::fs::read(ds.join("meta.json")).unwrap(), meta);
}

/// A dataset's metadata is checked once at open, so no later index is out of range (issue 21
/// items 3 and 5; before: an unknown env or `state_columns: []` read fine and panicked later,
/// a column name could point outside the dataset).
#[test]
fn bad_metadata_is_refused_at_open_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    assert_eq!(
        fastlewm(&["collect", "--episodes", "2", "--image-size", "32", "--out", ds_s]).0,
        0
    );
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("meta.json")).unwrap()).unwrap();
    let cases: [(&str, serde_json::Value, &str); 5] = [
        ("/env", "mars".into(), "unknown environment"),
        ("/action_dim", 0.into(), "must both be at least 1"),
        ("/action_dim", 3.into(), "two-room takes 2-d actions"),
        (
            "/state_columns/0/name",
            "../../etc/passwd".into(),
            "not a plain file name",
        ),
        ("/state_columns/0/name", "pixels".into(), "named twice"),
    ];
    for (pointer, value, want) in cases {
        let mut m = meta.clone();
        *m.pointer_mut(pointer).unwrap() = value;
        std::fs::write(ds.join("meta.json"), m.to_string()).unwrap();
        let (code, _, err) = fastlewm(&["dataset", "info", ds_s]);
        assert_eq!(code, 1, "{pointer}: {err}");
        assert_eq!(err.lines().count(), 1, "{pointer}: {err}");
        assert!(err.contains("meta.json") && err.contains(want), "{pointer}: {err}");
    }
    // No state columns: the dataset opens (it could train) but cannot set the env to a row.
    let mut m = meta.clone();
    m["state_columns"] = serde_json::json!([]);
    std::fs::write(ds.join("meta.json"), m.to_string()).unwrap();
    assert_eq!(fastlewm(&["dataset", "info", ds_s]).0, 0);
    let (code, _, err) = fastlewm(&["dataset", "noop", ds_s]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("needs its state columns"), "{err}");
}

/// Hidden entries (`.NAME.tmp-PID` staging) left in `dir`.
fn hidden(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn interrupted_collect_leaves_nothing_and_stale_staging_is_swept() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ds");
    // Staging of a process that is gone (a child that has exited), as a SIGKILL would leave it.
    let mut gone = std::process::Command::new("true").spawn().unwrap();
    let dead = gone.id();
    gone.wait().unwrap();
    let stale = tmp.path().join(format!(".ds.tmp-{dead}"));
    std::fs::create_dir(&stale).unwrap();
    std::fs::write(stale.join("pixels.npy"), b"partial").unwrap();
    // Unrelated hidden files are not fastlewm's: they stay.
    std::fs::write(tmp.path().join(".keep"), b"mine").unwrap();
    for signal in ["INT", "TERM"] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_fastlewm"))
            .args([
                "collect",
                "--env",
                "pusht",
                "--episodes",
                "400",
                "--image-size",
                "64",
                "--out",
            ])
            .arg(&out)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until it is writing its staging directory, then interrupt it.
        let staging = tmp.path().join(format!(".ds.tmp-{}", child.id()));
        let t0 = std::time::Instant::now();
        while !staging.join("pixels.npy").exists() {
            assert!(t0.elapsed().as_secs() < 60, "collect never started writing");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
        let kill = std::process::Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(130), "SIG{signal}: {status:?}");
        assert!(!out.exists(), "SIG{signal} left a dataset");
        assert_eq!(
            hidden(tmp.path()),
            vec![".keep".to_string()],
            "SIG{signal} left staging"
        );
    }
}

/// Overwrites float `index` of an `.npy` column (v1/v2 header) with `value`.
fn poke_f32(path: &std::path::Path, index: usize, value: f32) {
    let mut b = std::fs::read(path).unwrap();
    let header = if b[6] == 1 {
        10 + u16::from_le_bytes([b[8], b[9]]) as usize
    } else {
        12 + u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize
    };
    b[header + 4 * index..header + 4 * index + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(path, b).unwrap();
}

#[test]
fn non_finite_actions_or_states_are_refused_naming_the_row() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    let collect = ["collect", "--episodes", "2", "--image-size", "16", "--out", ds_s];
    assert_eq!(fastlewm(&collect).0, 0);
    // Row 3 is inside episode 0: its action (x) and its proprio (y) must be finite.
    for (file, index, value, want) in [
        ("action.npy", 6, f32::NAN, "row 3 (episode 0, step 3) holds NaN"),
        ("proprio.npy", 7, f32::INFINITY, "row 3 (episode 0, step 3) holds inf"),
    ] {
        let path = ds.join(file);
        let original = std::fs::read(&path).unwrap();
        poke_f32(&path, index, value);
        for cmd in [&["dataset", "info", ds_s][..], &["dataset", "noop", ds_s][..]] {
            let (code, _, err) = fastlewm(cmd);
            assert_eq!(code, 1, "{file}: {err}");
            assert_eq!(err.lines().count(), 1, "{err}");
            assert!(err.contains(file) && err.contains(want), "{err}");
        }
        std::fs::write(&path, original).unwrap();
    }
    // The NaN action of each episode's last row is the format's convention, not an error.
    assert_eq!(fastlewm(&["dataset", "info", ds_s]).0, 0);
}
