//! `fastlewm bench train`: the trainer's own step timed on a real clip batch, JSON written,
//! bad input refused in one line.

mod common;
use common::fastlewm;

#[test]
fn bench_train_times_both_models_and_writes_json() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("train.json");
    let (code, stdout, stderr) = fastlewm(&[
        "bench",
        "train",
        "--preset",
        "tiny",
        "--batch",
        "4",
        "--steps",
        "2",
        "--repeats",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("| lewm | burn |") && stdout.contains("| fast-lewm | burn |"),
        "{stdout}"
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let results = v["results"].as_array().unwrap();
    assert_eq!(results.len(), 2, "{v}");
    for (r, model) in results.iter().zip(["lewm", "fast-lewm"]) {
        assert_eq!(r["model"], model);
        assert_eq!(r["engine"], "burn");
        let step = r["step_s_median"].as_f64().unwrap();
        assert!(step > 0.0 && step >= r["step_s_min"].as_f64().unwrap(), "{r}");
        assert!((r["clips_per_s"].as_f64().unwrap() - 4.0 / step).abs() < 1e-9, "{r}");
        // Warm-up plus one round of two steps: the loss moved, and stayed finite.
        let (first, last) = (r["loss_first"].as_f64().unwrap(), r["loss_last"].as_f64().unwrap());
        assert!(first.is_finite() && last.is_finite() && first != last, "{r}");
    }
    assert!(v["parameters"]["fast-lewm"].as_u64().unwrap() > 0);
}

#[test]
fn bench_train_rejects_bad_input_in_one_line() {
    for (args, needle) in [
        (vec!["--model", "dreamer"], "--model dreamer"),
        (vec!["--preset", "huge"], "huge"),
    ] {
        let mut all = vec!["bench", "train", "--batch", "2", "--steps", "1", "--repeats", "1"];
        all.extend(args);
        let (code, _, stderr) = fastlewm(&all);
        assert_ne!(code, 0);
        let lines: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error")).collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(lines[0].contains(needle), "{stderr}");
    }
}

#[test]
fn bench_plan_times_every_engine_and_precision_and_writes_json() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("plan.json");
    let (code, stdout, stderr) = fastlewm(&[
        "bench",
        "plan",
        "--preset",
        "tiny",
        "--repeats",
        "1",
        "--samples",
        "12",
        "--iterations",
        "2",
        "--engine",
        "fused,burn",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("measured fp32 peak"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["peak_gflops"].as_f64().unwrap() > 0.0, "{v}");
    assert!(
        ["avx512", "avx2", "portable"].contains(&v["isa"].as_str().unwrap()),
        "{v}"
    );
    let results = v["results"].as_array().unwrap();
    // Two models on two engines; LeWM needs one call per block, Fast-LeWM one in all.
    assert_eq!(results.len(), 4, "{v}");
    for r in results {
        assert!(
            r["plan_s_median"].as_f64().unwrap() >= r["dynamics_s_median"].as_f64().unwrap(),
            "{r}"
        );
        let calls = r["model_calls_per_candidate"].as_u64().unwrap();
        assert_eq!(calls, if r["model"] == "lewm" { 5 } else { 1 }, "{r}");
    }
    // bf16 is one switch, and burn has none: asking for it is an error before any timing.
    let (code, _, stderr) = fastlewm(&["bench", "plan", "--engine", "fused-bf16", "--repeats", "1"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("fused-bf16"), "{stderr}");
}
