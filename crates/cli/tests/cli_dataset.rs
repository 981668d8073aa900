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
