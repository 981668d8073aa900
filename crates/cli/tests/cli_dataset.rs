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
