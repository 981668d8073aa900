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
    assert!(stdout.contains("38 stages (38 to run, 0 finished)"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## Main results, held-out starts",
        "## Main results, train starts",
        "## Episode videos",
        "## The paper's relations, tested",
        "| two-room | Fast-LeWM >= LeWM |",
        "| reacher | Long-Action LeWM lowest |",
        "## Training time per model",
        "| Fast-LeWM + self-consistency |",
        "| do-nothing |",
        "## Ablation",
        "| Long-Action LeWM |",
        "| no state token |",
        "## Efficiency",
        "## Open-loop latent error",
        "## Time per stage",
        "(87)", // the paper's LeWM Two-Room figure beside ours
        "| Fast-LeWM vs LeWM, McNemar p | ",
    ] {
        assert!(report.contains(section), "{section} missing from\n{report}");
    }
    let tables: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    // Five rows per start set, held-out first.
    assert_eq!(tables["main"].as_array().unwrap().len(), 10);
    assert_eq!(tables["main"][0]["starts"], "held-out");
    assert_eq!(tables["main"][5]["starts"], "train");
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
    assert_eq!(paired.len(), 4);
    assert!(paired.iter().all(|t| (0.0..=1.0).contains(&t["p"].as_f64().unwrap())));
    assert_eq!(tables["ablation"].as_array().unwrap().len(), 8);
    for env in ["two-room", "reacher"] {
        assert!(out.join(format!("openloop/{env}/openloop.png")).is_file());
        // The held-out Fast-LeWM evaluation films its first episode, and the report links it.
        let videos: Vec<_> = std::fs::read_dir(out.join(format!("videos/{env}")))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(videos.len(), 1, "{env}");
        let name = videos[0].file_name().into_string().unwrap();
        assert!(name.starts_with("episode-000-") && name.ends_with(".gif"), "{name}");
        assert!(report.contains(&format!("(videos/{env}/{name})")), "{report}");
        // Held-out starts lie in the run's validation episodes only.
        let split: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("runs/{env}/fast-lewm/split.json"))).unwrap(),
        )
        .unwrap();
        let held: Vec<u64> = split["validation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        let eval: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("eval/{env}/fast-lewm-held-out-seed42.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(
            (eval["starts"].as_str(), eval["start_episodes"].as_u64()),
            (Some("held-out"), Some(held.len() as u64))
        );
        assert!(out.join(format!("runs/{env}/fast-lewm/loss.png")).is_file());
    }

    // A second invocation skips every finished stage.
    let weights = out.join("runs/two-room/fast-lewm/model.safetensors");
    let before = std::fs::metadata(&weights).unwrap().modified().unwrap();
    let (code, stdout, stderr) = suite(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("38 stages (0 to run, 38 finished)"), "{stdout}");
    assert_eq!(std::fs::metadata(&weights).unwrap().modified().unwrap(), before);

    // A damaged output is redone, and only that stage.
    std::fs::write(out.join("eval/reacher/lewm-held-out-seed42.json"), "{").unwrap();
    let (code, stdout, stderr) = suite(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("38 stages (1 to run, 37 finished)"), "{stdout}");
    assert!(stdout.contains("] eval reacher lewm held-out seed 42\n"), "{stdout}");
    let redone: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval/reacher/lewm-held-out-seed42.json")).unwrap())
            .unwrap();
    assert_eq!(redone["model"], "lewm");

    // More seeds add only their evaluations, and the tables average over them.
    let (code, stdout, stderr) = suite(&out, &["--seeds", "42,43"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("62 stages (24 to run, 38 finished)"), "{stdout}");
    let tables: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    assert_eq!(tables["main"][0]["per_env"][0][1]["seeds"], 2);

    // The planner comparison adds its stages for Two-Room (PushT is not in this run): three
    // planners' budgets for both models, reported with intervals and charted.
    let (code, stdout, stderr) = suite(&out, &["--seeds", "42,43", "--planners"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("68 stages (6 to run, 62 finished)"), "{stdout}");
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

/// The `cpu` recipe's learning curve: snapshots of both main models evaluated on held-out
/// starts, drawn per env beside the validation loss; a bad recipe name fails in one line.
#[test]
fn the_cpu_recipe_draws_learning_curves() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("suite");
    let o = out.to_str().unwrap();
    let (code, stdout, stderr) = fastlewm(&[
        "suite",
        "--quick",
        "--recipe",
        "cpu",
        "--envs",
        "two-room",
        "--variants",
        "full",
        "--out",
        o,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("] curve two-room fast-lewm step 2"), "{stdout}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("## Learning curves (held-out starts"), "{report}");
    assert!(report.contains("| two-room | fast-lewm | 2 |"), "{report}");
    assert!(report.contains("| two-room | fast-lewm | 4 |"), "{report}");
    assert!(
        report.contains("![two-room learning curve](curves/two-room.png)"),
        "{report}"
    );
    assert!(out.join("curves/two-room.png").is_file());
    let snap = out.join("runs/two-room/lewm/snapshots/step-2");
    for f in ["config.json", "model.safetensors", "split.json", "seconds.json"] {
        assert!(snap.join(f).is_file(), "{f}");
    }
    let tables: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    assert_eq!(tables["curves"].as_array().unwrap().len(), 2);
    let (code, _, stderr) = fastlewm(&["suite", "--quick", "--recipe", "gpu", "--envs", "two-room", "--out", o]);
    assert_ne!(code, 0);
    assert!(stderr.contains("unknown recipe 'gpu'"), "{stderr}");
}
