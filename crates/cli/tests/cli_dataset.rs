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
    for args in [
        vec!["eval", "--run", "r", "--data", ds_s, "--out", "X/meta.json"],
        vec!["openloop", "--run", "r", "--data", ds_s, "--out", "X/ol"],
    ] {
        let args: Vec<String> = args.iter().map(|a| a.replace('X', ds_s)).collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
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
