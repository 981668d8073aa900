//! `eval --shard K/N` and `fastlewm merge`: shards run separately merge into the report of the
//! unsharded evaluation, episode for episode; bad shards and mismatched files are refused.

mod common;

use common::fastlewm;

fn eval(run: &str, data: &str, out: &str, extra: &[&str]) {
    let mut args = vec![
        "eval",
        "--run",
        run,
        "--data",
        data,
        "--episodes",
        "5",
        "--samples",
        "10",
        "--iterations",
        "2",
        "--elites",
        "2",
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = fastlewm(&args);
    assert_eq!(code, 0, "{args:?}: {err}");
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn shards_merge_into_the_whole_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |name: &str| tmp.path().join(name).to_str().unwrap().to_string();
    let (data, run) = (p("data"), p("run"));
    let (code, _, err) = fastlewm(&[
        "collect",
        "--env",
        "two-room",
        "--episodes",
        "12",
        "--seed",
        "1",
        "--out",
        &data,
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = fastlewm(&[
        "train",
        "--data",
        &data,
        "--model",
        "fast-lewm",
        "--preset",
        "tiny",
        "--steps",
        "2",
        "--batch-size",
        "8",
        "--out",
        &run,
    ]);
    assert_eq!(code, 0, "{err}");
    eval(&run, &data, &p("whole.json"), &[]);
    eval(&run, &data, &p("s2.json"), &["--shard", "2/2"]);
    eval(&run, &data, &p("s1.json"), &["--shard", "1/2"]);
    let s1 = json(&tmp.path().join("s1.json"));
    assert_eq!(
        (s1["episodes"].as_u64(), s1["protocol_episodes"].as_u64()),
        (Some(3), Some(5))
    );
    assert_eq!(s1["shard"], serde_json::json!({"index": 1, "count": 2}));
    let (code, stdout, err) = fastlewm(&["merge", &p("s2.json"), &p("s1.json"), "--out", &p("merged.json")]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("| two-room | fast-lewm | full | cem |"), "{stdout}");
    let (whole, merged) = (
        json(&tmp.path().join("whole.json")),
        json(&tmp.path().join("merged.json")),
    );
    assert_eq!(merged["per_episode"], whole["per_episode"]);
    for key in [
        "episodes",
        "successes",
        "success_rate",
        "noop_success_rate",
        "random_success_rate",
        "success_interval",
        "noop_interval",
        "random_interval",
        "seed",
    ] {
        assert_eq!(merged[key], whole[key], "{key}");
    }
    assert!(merged.get("shard").is_none());
    // Refusals: a missing shard, a report that is no shard, an input as output, a bad --shard.
    let (code, _, err) = fastlewm(&["merge", &p("s1.json")]);
    assert_eq!((code, err.trim()), (1, "error: shard 2/2 is missing"));
    let (code, _, err) = fastlewm(&["merge", &p("whole.json"), &p("s1.json")]);
    assert_eq!(code, 1);
    assert!(err.contains("whole.json: not a shard's report"), "{err}");
    let (code, _, err) = fastlewm(&["merge", &p("s1.json"), &p("s2.json"), "--out", &p("s1.json")]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(json(&tmp.path().join("s1.json")), s1, "an input was overwritten");
    std::fs::write(tmp.path().join("junk.json"), "{").unwrap();
    let (code, _, err) = fastlewm(&["merge", &p("junk.json"), &p("s1.json")]);
    assert_eq!(code, 1);
    assert!(err.contains("junk.json: not JSON"), "{err}");
    let (code, _, err) = fastlewm(&["eval", "--run", &run, "--data", &data, "--shard", "3/2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("expected K/N with 1 <= K <= N"), "{err}");
    let (code, _, err) = fastlewm(&[
        "eval",
        "--run",
        &run,
        "--data",
        &data,
        "--episodes",
        "2",
        "--shard",
        "3/3",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("holds none"), "{err}");
}
