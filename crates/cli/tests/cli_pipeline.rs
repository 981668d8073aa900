//! The pipeline commands as a user runs them: demo --quick end to end, train/eval errors.

mod common;

use common::fastlewm;

/// `fastlewm eval` on one episode with a tiny CEM budget, plus `extra` flags.
fn quick_eval(run: &std::path::Path, data: &std::path::Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec!["eval", "--run", run.to_str().unwrap(), "--data", data.to_str().unwrap()];
    args.extend([
        "--episodes",
        "1",
        "--samples",
        "10",
        "--iterations",
        "2",
        "--elites",
        "2",
    ]);
    args.extend_from_slice(extra);
    fastlewm(&args)
}

#[test]
fn quick_demo_runs_end_to_end_and_writes_its_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demo");
    let (code, stdout, stderr) = fastlewm(&["demo", "--quick", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    for stage in ["[1/4]", "[2/4]", "[3/4]", "[4/4]", "speed-up"] {
        assert!(stdout.contains(stage), "{stage} missing from\n{stdout}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let reports = summary.as_array().unwrap();
    assert_eq!(reports.len(), 2);
    assert_eq!(reports[0]["model"], "lewm");
    assert_eq!(reports[1]["model"], "fast-lewm");
    for r in reports {
        for key in [
            "success_rate",
            "noop_success_rate",
            "random_success_rate",
            "episodes",
            "per_episode",
        ] {
            assert!(r.get(key).is_some(), "{key}");
        }
        let t = &r["timing"];
        assert!(t["cem_s"].as_f64().unwrap() >= t["dynamics_s"].as_f64().unwrap());
        assert!(t["plans"].as_u64().unwrap() >= 2);
    }
    assert_eq!(reports[0]["timing"]["model_calls_per_candidate"], 5);
    assert_eq!(reports[1]["timing"]["model_calls_per_candidate"], 1);
    assert!(
        std::fs::read_to_string(out.join("summary.md"))
            .unwrap()
            .contains("| fast-lewm |")
    );
    assert!(out.join("lewm/model.safetensors").is_file() && out.join("data/meta.json").is_file());
    // Only the final directory remains: the temporary work directory was renamed.
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);

    // The trained run evaluates on its own with the eval command, and writes its JSON.
    let json = tmp.path().join("e.json");
    let run = out.join("fast-lewm");
    let data = out.join("data");
    let (code, stdout, stderr) = quick_eval(&run, &data, &["--beta", "1", "--out", json.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("| two-room | fast-lewm | full | cem | 1 | all (40 ep.) |"),
        "{stdout}"
    );
    assert!(json.is_file());
    // Held-out starts come from the run's validation episodes (4 of the 40), and --video films
    // the episodes it is asked for, the outcome in the name.
    let videos = tmp.path().join("videos");
    let (code, stdout, stderr) = quick_eval(
        &run,
        &data,
        &[
            "--starts",
            "held-out",
            "--video",
            videos.to_str().unwrap(),
            "--video-episodes",
            "1",
        ],
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("| held-out (4 ep.) |"), "{stdout}");
    let names: Vec<String> = std::fs::read_dir(&videos)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(
        names.len() == 1 && (names[0] == "episode-000-success.gif" || names[0] == "episode-000-failure.gif"),
        "{names:?}"
    );
    let gif = std::fs::read(videos.join(&names[0])).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    // An unknown start set is refused in one line.
    let (code, _, stderr) = quick_eval(&run, &data, &["--starts", "test"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("unknown start set 'test'"), "{stderr}");
    // The other optimisers behind the same seam, recorded in the report with their settings;
    // a receding horizon of 2 blocks replans more often (25 env steps per plan before).
    for (planner, key, extra) in [
        ("icem", "noise_exponent", ["--noise-exponent", "1"]),
        ("mppi", "temperature", ["--temperature", "0.2"]),
    ] {
        let (code, stdout, stderr) = quick_eval(
            &run,
            &data,
            &[
                &[
                    "--planner",
                    planner,
                    "--receding-horizon",
                    "2",
                    "--out",
                    json.to_str().unwrap(),
                ],
                &extra[..],
            ]
            .concat(),
        );
        assert_eq!(code, 0, "{planner}: {stderr}");
        assert!(
            stdout.contains(&format!("| two-room | fast-lewm | full | {planner} |")),
            "{stdout}"
        );
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(
            (r["planner"].as_str(), r["receding_horizon"].as_u64()),
            (Some(planner), Some(2))
        );
        assert!(r["planner_settings"][key].is_number(), "{r}");
        assert!(r["timing"]["candidates_per_plan"].as_f64().unwrap() > 0.0);
        let plans = r["timing"]["plans"].as_u64().unwrap();
        let steps = r["per_episode"][0]["steps_used"].as_u64().unwrap();
        assert!(plans >= steps.div_ceil(10), "{plans} plans for {steps} steps");
    }
    // Gradient planning: Adam through burn's gradients beside the fused engine's costs.
    let (run_s, data_s, json_s) = (run.to_str().unwrap(), data.to_str().unwrap(), json.to_str().unwrap());
    let grad = [
        "eval",
        "--run",
        run_s,
        "--data",
        data_s,
        "--episodes",
        "1",
        "--planner",
        "grad",
    ];
    let (code, stdout, stderr) =
        fastlewm(&[&grad[..], &["--grad-starts", "4", "--steps", "3", "--out", json_s]].concat());
    assert_eq!(code, 0, "grad: {stderr}");
    assert!(stdout.contains("| two-room | fast-lewm | full | grad |"), "{stdout}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // 4 starts scored at the start and after each of 3 steps.
    assert_eq!(r["timing"]["candidates_per_plan"].as_f64(), Some(16.0), "{r}");
    let (code, _, stderr) = fastlewm(&[&grad[..], &["--beta", "1"]].concat());
    assert_eq!(code, 1);
    assert!(stderr.contains("self-consistency weight must be 0"), "{stderr}");
    let (code, _, stderr) = quick_eval(&run, &data, &["--temperature", "0.2"]);
    assert_eq!(code, 1);
    assert!(
        stderr.contains("--temperature is not a setting of --planner cem"),
        "{stderr}"
    );
    // Probes and open-loop curves of the trained runs.
    let (code, stdout, stderr) = fastlewm(&[
        "probe",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--max-rows",
        "200",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("| agent location |"), "{stdout}");
    let ol = tmp.path().join("ol");
    let (code, stdout, stderr) = fastlewm(&[
        "openloop",
        "--run",
        out.join("lewm").to_str().unwrap(),
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        ol.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("least squares"), "{stdout}");
    for f in ["openloop.json", "openloop.csv", "openloop.png", "openloop.svg"] {
        assert!(ol.join(f).is_file(), "{f}");
    }
    // Decoder strips of both runs' open-loop predictions.
    let dec = tmp.path().join("dec");
    let (code, stdout, stderr) = fastlewm(&[
        "decode",
        "--run",
        out.join("lewm").to_str().unwrap(),
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--steps",
        "3",
        "--frames",
        "64",
        "--episodes",
        "1",
        "--out",
        dec.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("pixel MSE"), "{stdout}");
    let strips: Vec<_> = std::fs::read_dir(&dec)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("strip-episode-") && n.ends_with(".png"))
        .collect();
    assert_eq!(strips.len(), 1, "{strips:?}");
    let decoded: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dec.join("decode.json")).unwrap()).unwrap();
    assert_eq!(decoded.as_array().unwrap().len(), 2);
    let (code, _, stderr) = fastlewm(&[
        "decode",
        "--run",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--horizons",
        "7",
    ]);
    assert_ne!(code, 0);
    assert!(stderr.contains("--horizons"), "{stderr}");
    // A run on data of another frame size: one line naming both sizes (probe, openloop, eval).
    let ds32 = tmp.path().join("ds32");
    let ds32_s = ds32.to_str().unwrap();
    assert_eq!(
        fastlewm(&["collect", "--episodes", "3", "--image-size", "32", "--out", ds32_s]).0,
        0
    );
    for cmd in ["probe", "openloop", "eval"] {
        let (code, _, stderr) = fastlewm(&[cmd, "--run", run.to_str().unwrap(), "--data", ds32_s]);
        assert_eq!(code, 1, "{cmd}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{cmd}: {stderr}");
        assert!(
            stderr.contains("frames are 32 px but the run") && stderr.contains("encodes 64 px"),
            "{cmd}: {stderr}"
        );
    }
    // Several seeds: one report each, success averaged with its spread.
    let seeds_json = tmp.path().join("seeds.json");
    let (code, stdout, stderr) = quick_eval(
        &run,
        &data,
        &["--seeds", "42,43", "--out", seeds_json.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("success over seeds [42, 43]:"), "{stdout}");
    let per_seed: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&seeds_json).unwrap()).unwrap();
    assert_eq!(per_seed.as_array().unwrap().len(), 2);
    assert_ne!(
        per_seed[0]["per_episode"], per_seed[1]["per_episode"],
        "seeds drew the same pairs"
    );
    // Plan timing of the trained runs themselves.
    let (code, stdout, stderr) = fastlewm(&[
        "bench",
        "plan",
        "--run",
        out.join("lewm").to_str().unwrap(),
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
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("| lewm | fastlewm |") && stdout.contains("| fast-lewm | fastlewm |"),
        "{stdout}"
    );
    // bf16 dynamics: the fused engine's opt-in precision; burn has none.
    let (code, _, stderr) = quick_eval(&run, &data, &["--engine", "burn", "--precision", "bf16"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("--precision bf16"), "{stderr}");
    let (code, stdout, stderr) = quick_eval(&run, &data, &["--precision", "bf16"]);
    if code == 0 {
        assert!(stdout.contains("| two-room | fast-lewm | full |"), "{stdout}");
    } else {
        assert!(stderr.contains("AMX"), "a CPU without AMX must say so: {stderr}");
    }
    // A CEM budget that cannot run is one line, not a panic.
    let (run_s, data_s) = (run.to_str().unwrap(), data.to_str().unwrap());
    let (code, _, stderr) = fastlewm(&[
        "eval",
        "--run",
        run_s,
        "--data",
        data_s,
        "--episodes",
        "1",
        "--samples",
        "10",
        "--elites",
        "400",
    ]);
    assert_eq!(code, 1, "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(errors[0].contains("elites must not exceed samples"), "{stderr}");
    // The burn fallback plans through the same interface.
    let lewm = out.join("lewm");
    let (code, stdout, stderr) = quick_eval(&lewm, &data, &["--engine", "burn"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("| two-room | lewm | full | cem | 0 |"), "{stdout}");
}

#[test]
fn train_and_eval_reject_bad_input_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds32");
    let ds_s = ds.to_str().unwrap();
    assert_eq!(
        fastlewm(&["collect", "--episodes", "3", "--image-size", "32", "--out", ds_s]).0,
        0
    );
    let run = tmp.path().join("run");
    let (code, _, err) = fastlewm(&[
        "train",
        "--data",
        ds_s,
        "--preset",
        "tiny",
        "--out",
        run.to_str().unwrap(),
        "--steps",
        "1",
    ]);
    assert_eq!(code, 1);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("meta.json") && err.contains("32 px"), "{err}");
    let (code, _, err) = fastlewm(&["train", "--data", ds_s, "--preset", "huge", "--out", "x"]);
    assert_eq!(code, 1);
    assert!(err.contains("unknown preset `huge`"), "{err}");
    let (code, _, err) = fastlewm(&[
        "train",
        "--data",
        ds_s,
        "--model",
        "lewm",
        "--variant",
        "terminal-only",
        "--out",
        "x",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("fast-lewm only"), "{err}");
    let (code, _, err) = fastlewm(&["eval", "--run", "nowhere", "--data", ds_s]);
    assert_eq!(code, 1);
    assert!(err.contains("nowhere/config.json"), "{err}");
    let (code, out, _) = fastlewm(&[
        "model-info",
        "--model",
        "lewm",
        "--preset",
        "paper",
        "--action-dim",
        "2",
    ]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["total"], 18_034_478);
}

/// Flags no run can use: each one line naming the setting, exit 1, nothing written (issue 21
/// items 3, 5, 6; before: a panic that left `config.json`, or exit 0).
#[test]
fn unusable_settings_fail_in_one_line_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    assert_eq!(fastlewm(&["collect", "--episodes", "3", "--out", ds_s]).0, 0);
    let out = tmp.path().join("out");
    let out_s = out.to_str().unwrap();
    let train = |flags: &[&str]| {
        let mut args = vec!["train", "--data", ds_s, "--preset", "tiny", "--out", out_s];
        args.extend_from_slice(flags);
        fastlewm(&args)
    };
    let cases: [(&[&str], &str); 6] = [
        (&["--steps", "1", "--batch-size", "0"], "the batch size is 0"),
        (&["--steps", "1", "--lr", "nan"], "the learning rate is NaN"),
        (&["--steps", "1", "--lr=-1"], "the learning rate is -1"),
        (&["--steps", "1", "--val-fraction", "1"], "the validation fraction is 1"),
        (&["--steps", "0"], "the number of steps is 0"),
        (
            &["--steps", "1", "--checkpoint-every", "0"],
            "the checkpoint interval is 0",
        ),
    ];
    for (flags, want) in cases {
        let (code, _, err) = train(flags);
        assert_eq!(code, 1, "{flags:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{flags:?}: {err}");
        assert!(err.contains(want), "{flags:?}: {err}");
        assert!(!out.exists(), "{flags:?} wrote {}", out.display());
    }
    for (flags, want) in [
        (["--image-size", "100000"], "frames of 100000 px (30000.0 MB each)"),
        (["--image-size", "4"], "outside the 8 to 1024 px"),
        (["--max-steps", "3"], "episodes need at least 26"),
    ] {
        let mut args = vec!["collect", "--episodes", "2", "--out", out_s];
        args.extend_from_slice(&flags);
        let (code, _, err) = fastlewm(&args);
        assert_eq!(code, 1, "{flags:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{flags:?}: {err}");
        assert!(err.contains(want), "{flags:?}: {err}");
        assert!(!out.exists());
    }
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    let (code, _, err) = fastlewm(&[
        "train",
        "--data",
        ds_s,
        "--preset",
        "tiny",
        "--out",
        run_s,
        "--steps",
        "1",
        "--batch-size",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    let cases: [(&[&str], &str); 4] = [
        (&["--episodes", "0"], "0 evaluation episodes"),
        (&["--beta", "nan"], "the self-consistency weight is NaN"),
        (&["--beta=-1"], "the self-consistency weight is -1"),
        // Refused up front with the size it would need, not by the allocator.
        (
            &["--samples", "1000000000"],
            "1000000000 candidates per iteration would need about",
        ),
    ];
    for (flags, want) in cases {
        let mut args = vec!["eval", "--run", run_s, "--data", ds_s, "--elites", "2"];
        if !flags.contains(&"--samples") {
            args.extend_from_slice(&["--samples", "10"]);
        }
        args.extend_from_slice(flags);
        let json = tmp.path().join("eval.json");
        args.extend_from_slice(&["--out", json.to_str().unwrap()]);
        let (code, _, err) = fastlewm(&args);
        assert_eq!(code, 1, "{flags:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{flags:?}: {err}");
        assert!(err.contains(want), "{flags:?}: {err}");
        assert!(!json.exists());
    }
}

/// Weights holding a NaN are refused at load, naming the tensor (issue 21 item 5; before:
/// `eval` planned with NaN latents and reported 0% with exit 0).
#[test]
fn damaged_weights_are_refused_at_load() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let ds_s = ds.to_str().unwrap();
    assert_eq!(fastlewm(&["collect", "--episodes", "3", "--out", ds_s]).0, 0);
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    let (code, _, err) = fastlewm(&[
        "train",
        "--data",
        ds_s,
        "--preset",
        "tiny",
        "--out",
        run_s,
        "--steps",
        "1",
        "--batch-size",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    // Training draws its loss curve into the run (issue 25 item 7).
    let (w, h, _) = fastlewm_analysis::canvas::read_png(&run.join("loss.png")).unwrap();
    assert_eq!((w, h), (1200, 900));
    // One NaN written over the first value of one tensor, as a bit flip would.
    let path = run.join("model.safetensors");
    let mut bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let (name, info) = header
        .as_object()
        .unwrap()
        .iter()
        .find(|(k, v)| *k != "__metadata__" && v["dtype"] == "F32")
        .unwrap();
    let at = 8 + n + info["data_offsets"][0].as_u64().unwrap() as usize;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&path, bytes).unwrap();
    let (code, _, err) = fastlewm(&[
        "eval",
        "--run",
        run_s,
        "--data",
        ds_s,
        "--episodes",
        "1",
        "--samples",
        "10",
        "--elites",
        "2",
    ]);
    assert_eq!(code, 1, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("holds a NaN or an infinity"), "{name}: {err}");
}
