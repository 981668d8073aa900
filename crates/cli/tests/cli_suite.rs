//! The suite end to end (quick), and its resumability through the command line.

mod common;

use common::fastlewm;

fn suite(out: &std::path::Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec![
        "suite",
        "--quick",
        "--envs",
        "two-room,reacher",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    fastlewm(&args)
}

#[test]
fn quick_suite_runs_end_to_end_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("suite");
    let (code, stdout, stderr) = suite(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("26 stages (26 to run, 0 finished)"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## Main results",
        "| Fast-LeWM + self-consistency |",
        "| do-nothing |",
        "## Ablation",
        "| Long-Action LeWM |",
        "| no state token |",
        "## Efficiency",
        "## Open-loop latent error",
        "## Relations",
        "## Time per stage",
        "(87)", // the paper's LeWM Two-Room figure beside ours
        "| Fast-LeWM vs LeWM, McNemar p | ",
    ] {
        assert!(report.contains(section), "{section} missing from\n{report}");
    }
    let tables: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    assert_eq!(tables["main"].as_array().unwrap().len(), 5);
    // Each success cell carries its Wilson interval, and each env its paired test.
    let lewm = &tables["main"][0]["per_env"][0][1];
    let (lower, upper) = (
        lewm["interval"]["lower"].as_f64().unwrap(),
        lewm["interval"]["upper"].as_f64().unwrap(),
    );
    assert!(lower <= lewm["mean"].as_f64().unwrap() / 100.0 && upper >= lewm["mean"].as_f64().unwrap() / 100.0);
    let row = format!(
        "| LeWM | {:.0} [{:.0}, {:.0}] (87) |",
        lewm["mean"].as_f64().unwrap(),
        100.0 * lower,
        100.0 * upper
    );
    assert!(report.contains(&row), "{row} missing from\n{report}");
    let paired = tables["mcnemar"].as_array().unwrap();
    assert_eq!(paired.len(), 2);
    assert!(paired.iter().all(|t| (0.0..=1.0).contains(&t["p"].as_f64().unwrap())));
    assert_eq!(tables["ablation"].as_array().unwrap().len(), 4);
    for env in ["two-room", "reacher"] {
        assert!(out.join(format!("openloop/{env}/openloop.png")).is_file());
    }

    // A second invocation skips every finished stage.
    let weights = out.join("runs/two-room/fast-lewm/model.safetensors");
    let before = std::fs::metadata(&weights).unwrap().modified().unwrap();
    let (code, stdout, stderr) = suite(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("26 stages (0 to run, 26 finished)"), "{stdout}");
    assert_eq!(std::fs::metadata(&weights).unwrap().modified().unwrap(), before);

    // A damaged output is redone, and only that stage.
    std::fs::write(out.join("eval/reacher/lewm-seed42.json"), "{").unwrap();
    let (code, stdout, stderr) = suite(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("26 stages (1 to run, 25 finished)"), "{stdout}");
    assert!(stdout.contains("] eval reacher lewm seed 42\n"), "{stdout}");
    let redone: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval/reacher/lewm-seed42.json")).unwrap()).unwrap();
    assert_eq!(redone["model"], "lewm");

    // More seeds add only their evaluations, and the tables average over them.
    let (code, stdout, stderr) = suite(&out, &["--seeds", "42,43"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("38 stages (12 to run, 26 finished)"), "{stdout}");
    let tables: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    assert_eq!(tables["main"][0]["per_env"][0][1]["seeds"], 2);

    // The planner comparison adds its stages for Two-Room (PushT is not in this run): three
    // planners' budgets for both models, reported with intervals and charted.
    let (code, stdout, stderr) = suite(&out, &["--seeds", "42,43", "--planners"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("44 stages (6 to run, 38 finished)"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## Planners"), "{report}");
    for row in [
        "| two-room | lewm | cem-20x2 |",
        "| two-room | fast-lewm | icem-10x2 |",
        "| two-room | fast-lewm | grad-2x2 |",
    ] {
        assert!(report.contains(row), "{row} missing from\n{report}");
    }
    for model in ["lewm", "fast-lewm"] {
        assert!(out.join(format!("planners/two-room-{model}.png")).is_file());
    }

    // Bad arguments fail in one line.
    let (code, _, stderr) = suite(&out, &["--variants", "some"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("--variants"), "{stderr}");
    let (code, _, stderr) = fastlewm(&["suite", "--quick", "--envs", "moon", "--out", out.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(stderr.contains("moon"), "{stderr}");
}
