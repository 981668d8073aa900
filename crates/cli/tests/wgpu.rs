//! burn's wgpu backend against the CPU (feature `wgpu`): the same training, checkpoints that
//! move between devices, the same plans. CI runs these on Mesa's software Vulkan driver
//! (lavapipe, Debian `mesa-vulkan-drivers`), which runs burn's kernels as a GPU would; a
//! machine with a real GPU runs them there (scripts/gpu-check.sh).
//!
//! Tolerances: the two backends sum in different orders (tiled GPU matmuls and reductions
//! against the CPU's), so fp32 results agree to rounding, not bit for bit: losses of the first
//! steps to 1e-3 relative, latents to 1e-3 of their scale, a plan's actions to 2e-2 (CEM's elites
//! are a ranking, which near-ties may reorder). Dropout is 0 where losses are compared: the
//! masks come from each device's own generator (docs/gpu.md).
#![cfg(feature = "wgpu")]

mod common;

use std::path::{Path, PathBuf};

use common::fastlewm;
use fastlewm_data::{CollectConfig, Dataset, collect};
use fastlewm_engine::{EngineKind, Precision, planning_model};
use fastlewm_model::{ComputeDevice, DeviceChoice, ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner};
use fastlewm_train::{RunDir, Silent, TrainConfig, TrainRequest, cpu_device, train};

/// The wgpu device; without an adapter the test fails (the `wgpu` test set exists to run on one).
fn gpu() -> ComputeDevice {
    fastlewm_model::device::open(DeviceChoice::Wgpu(None))
        .expect("a wgpu adapter (on Linux without a GPU: Debian `mesa-vulkan-drivers libvulkan1`)")
}

fn dataset(dir: &Path) -> PathBuf {
    let out = dir.join("data");
    collect(
        &CollectConfig {
            env: "two-room".into(),
            // Random episodes run their full 100 steps: held-out ones long enough for the
            // analyses' 50-step futures (expert episodes end at the goal, often sooner).
            policy: "random".into(),
            episodes: 12,
            image_size: 64,
            seed: 3,
            max_steps: None,
            full_length: false,
            out: out.clone(),
            overwrite: false,
        },
        |_, _| {},
    )
    .unwrap();
    out
}

/// `tiny` without dropout, `steps` steps of batch 8 on `device`.
fn request(kind: ModelKind, steps: u64, device: &ComputeDevice) -> TrainRequest {
    let mut model = ModelConfig::preset("tiny", kind, 2).unwrap();
    model.dropout = 0.0;
    let mut t = TrainConfig::paper_defaults(8, steps, 5).with_recipe_clips(&model);
    t.lr = 1e-3;
    t.log_every = 1;
    t.val_every = 1000;
    t.val_batches = 1;
    TrainRequest {
        model,
        train: t,
        resume: false,
        stop_after: None,
        device: device.device.clone(),
    }
}

/// The training losses a run logged, step by step.
fn losses(run: &Path) -> Vec<f32> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(2) == Some("train"))
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect()
}

/// Frames `rows` of `ds`, concatenated.
fn frames(ds: &Dataset, rows: std::ops::Range<usize>) -> Vec<u8> {
    rows.flat_map(|r| ds.frame(r).to_vec()).collect()
}

fn assert_close(what: &str, a: &[f32], b: &[f32], rel: f32) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = a.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= rel * scale, "{what}[{i}]: {x} vs {y} (scale {scale})");
    }
}

/// LeWM's steps here; Fast-LeWM's are compared in [`a_run_moves_between_devices`] (its first two
/// steps on wgpu against the CPU's), which keeps the set within CI's time on lavapipe.
#[test]
fn training_steps_on_wgpu_match_the_cpu() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path())).unwrap();
    let (cpu, gpu) = (ComputeDevice::cpu(), gpu());
    let kind = ModelKind::Lewm;
    let on_cpu = tmp.path().join("lewm-cpu");
    let on_gpu = tmp.path().join("lewm-gpu");
    train(&on_cpu, &ds, &request(kind, 3, &cpu), &mut Silent).unwrap();
    train(&on_gpu, &ds, &request(kind, 3, &gpu), &mut Silent).unwrap();
    let (a, b) = (losses(&on_cpu), losses(&on_gpu));
    assert_eq!(a.len(), 3);
    assert_close("lewm losses", &a, &b, 1e-3);
    // The loss moved: three real steps, not one repeated forward.
    assert!(a[0] != a[2], "{a:?}");
}

#[test]
fn a_run_moves_between_devices() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path())).unwrap();
    let (cpu, gpu) = (ComputeDevice::cpu(), gpu());
    let kind = ModelKind::FastLewm;
    // Two steps on the GPU, resumed for two more on the CPU, against four on the CPU.
    let whole = tmp.path().join("whole");
    train(&whole, &ds, &request(kind, 4, &cpu), &mut Silent).unwrap();
    let moved = tmp.path().join("moved");
    let mut first = request(kind, 4, &gpu);
    first.stop_after = Some(2);
    first.train.checkpoint_every = 2;
    train(&moved, &ds, &first, &mut Silent).unwrap();
    let rest = TrainRequest {
        resume: true,
        ..request(kind, 4, &cpu)
    };
    assert_eq!(train(&moved, &ds, &rest, &mut Silent).unwrap().steps, 4);
    assert_close("resumed losses", &losses(&whole), &losses(&moved), 2e-3);

    // The run's weights give the same latents on the fused CPU engine and on burn on the GPU.
    let dir = RunDir::new(&moved);
    let run = dir.read_config().unwrap();
    let model = WorldModel::load(&run.model, &dir.weights(), &cpu_device()).unwrap();
    let frames = frames(&ds, 0..4);
    let mut fused = planning_model(model.clone(), EngineKind::Fused, Precision::F32, &cpu.device).unwrap();
    let mut burn_gpu = planning_model(model, EngineKind::Burn, Precision::F32, &gpu.device).unwrap();
    let (a, b) = (fused.encode(&frames, 4).unwrap(), burn_gpu.encode(&frames, 4).unwrap());
    assert_close("latents", &a, &b, 1e-3);
    // The fused engine is the CPU's: asked on a GPU, it says so.
    let err = planning_model(
        WorldModel::load(&run.model, &dir.weights(), &cpu_device()).unwrap(),
        EngineKind::Fused,
        Precision::F32,
        &gpu.device,
    )
    .err()
    .expect("fused on wgpu");
    assert!(err.to_string().contains("CPU only"), "{err}");
}

#[test]
fn cem_on_wgpu_picks_the_plans_of_the_cpu() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let ds = Dataset::open(&data).unwrap();
    let (cpu, gpu) = (ComputeDevice::cpu(), gpu());
    for kind in [ModelKind::FastLewm, ModelKind::Lewm] {
        let out = tmp.path().join(kind.name());
        train(&out, &ds, &request(kind, 2, &cpu), &mut Silent).unwrap();
        let dir = RunDir::new(&out);
        let run = dir.read_config().unwrap();
        let model = WorldModel::load(&run.model, &dir.weights(), &cpu_device()).unwrap();
        let cem = CemConfig {
            samples: 64,
            iterations: 3,
            elites: 8,
            ..Default::default()
        };
        let planner = Planner::cem(cem, 0.0, run.model.frameskip, run.action_stats.clone());
        let (frame, goal_frame) = (frames(&ds, 0..1), frames(&ds, 20..21));
        let mut plans = Vec::new();
        for device in [&cpu, &gpu] {
            let mut m = planning_model(model.clone(), EngineKind::Burn, Precision::F32, &device.device).unwrap();
            let goal = m.encode(&goal_frame, 1).unwrap();
            let (actions, timing) = planner.plan(m.as_mut(), &frame, &goal, 7).unwrap();
            assert!(timing.dynamics.as_secs_f64() > 0.0 && timing.total >= timing.dynamics);
            plans.push(actions.concat());
        }
        assert_close(&format!("{} plan", kind.name()), &plans[0], &plans[1], 2e-2);
    }
}

#[test]
fn the_commands_train_and_evaluate_on_wgpu() {
    let tmp = tempfile::tempdir().unwrap();
    let data = dataset(tmp.path());
    let run = tmp.path().join("run");
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    let (code, _, stderr) = fastlewm(&[
        "train",
        "--data",
        d,
        "--out",
        r,
        "--steps",
        "2",
        "--batch-size",
        "4",
        "--device",
        "wgpu",
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("device: wgpu"), "{stderr}");
    let json = tmp.path().join("eval.json");
    let (code, _, stderr) = fastlewm(&[
        "eval",
        "--run",
        r,
        "--data",
        d,
        "--episodes",
        "1",
        "--samples",
        "16",
        "--iterations",
        "2",
        "--elites",
        "4",
        "--device",
        "wgpu",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["engine"], "burn");
    assert!(report["device"].as_str().unwrap().starts_with("wgpu"), "{report}");
    assert!(report["timing"]["dynamics_s"].as_f64().unwrap() > 0.0);

    // The analyses run there too: open-loop rollouts on the GPU. (`decode --device wgpu` is not
    // run here: on lavapipe, 3 steps of its conv decoder at 64 px ran past 12 minutes.)
    let ol = tmp.path().join("ol");
    let (code, stdout, stderr) = fastlewm(&[
        "openloop",
        "--run",
        r,
        "--data",
        d,
        "--episodes",
        "1",
        "--starts",
        "2",
        "--device",
        "wgpu",
        "--out",
        ol.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("least squares") && ol.join("openloop.json").is_file(),
        "{stdout}"
    );

    // What cannot run is one line and a non-zero exit.
    for (extra, says) in [
        (&["--device", "wgpu", "--engine", "fused"][..], "CPU only"),
        (&["--device", "wgpu:99"][..], "--device wgpu:99: no such adapter"),
    ] {
        let mut args = vec!["eval", "--run", r, "--data", d, "--episodes", "1"];
        args.extend_from_slice(extra);
        let (code, _, stderr) = fastlewm(&args);
        assert_eq!(code, 1, "{stderr}");
        assert!(stderr.contains(says) && stderr.trim().lines().count() == 1, "{stderr}");
    }
    let (code, stdout, _) = fastlewm(&["--version"]);
    assert_eq!(code, 0);
    assert!(stdout.contains("backends: cpu, wgpu"), "{stdout}");
}
