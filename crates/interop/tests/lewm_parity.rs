//! Checkpoint parity: a LeWM state dict written by PyTorch (`crates/interop/scripts/make_fixtures.py`,
//! small config, random weights) imported into a run must reproduce PyTorch's latents,
//! teacher-forced predictions, 5-step rollouts and CEM costs, on burn and on the fused engine.
//! The committed fixtures always run; with a Python that has torch (`FASTLEWM_PYTHON`, else
//! `python3`) fresh fixtures from another seed run too.

mod common;

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_data::ActionStats;
use fastlewm_engine::Engine;
use fastlewm_interop::tensors::{TensorMap, Values, write_safetensors};
use fastlewm_interop::{RunContext, export_lewm, import_lewm, lewm_to_ours, read_lewm_config, read_lewm_weights};
use fastlewm_model::{Dynamics, WorldModel, frames_tensor};
use fastlewm_plan::cost::{DynamicsTimer, plan_costs};
use fastlewm_train::RunDir;

use common::{max_abs, npy, python_with, run_script, to_vec};

/// The bound on latents and predictions.
const TOL: f32 = 1e-4;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lewm_small")
}

fn context(image_size: usize, action_dim: usize) -> RunContext {
    RunContext {
        env: "two-room".into(),
        image_size,
        action_stats: ActionStats {
            mean: vec![0.0; action_dim],
            std: vec![1.0; action_dim],
        },
        dataset: "fixtures".into(),
    }
}

/// Imports the fixture checkpoint of `dir` into a run under `tmp` and returns the run path.
fn import(dir: &Path, tmp: &Path) -> PathBuf {
    let c = read_lewm_config(&dir.join("config.json"), 5).unwrap();
    let run = tmp.join("run");
    import_lewm(
        &dir.join("weights.pt"),
        Some(&dir.join("config.json")),
        5,
        &context(c.encoder.image_size, c.action_dim),
        &run,
        false,
    )
    .unwrap();
    run
}

/// Every comparison of the issue for the fixtures in `dir`; returns the max abs differences
/// (latents, one-step, rollout, costs relative).
fn check_parity(dir: &Path) -> [f32; 4] {
    let tmp = tempfile::tempdir().unwrap();
    let run = import(dir, tmp.path());
    let rc = RunDir::new(&run).read_config().unwrap();
    let dev = Device::flex();
    let model = WorldModel::load(&rc.model, &RunDir::new(&run).weights(), &dev).unwrap();
    let d = rc.model.latent_dim;

    let frames = npy(dir, "frames");
    let n = frames.shape[0];
    let s = frames.shape[1];
    let latents = to_vec(
        model
            .encode(frames_tensor(frames.as_u8().to_vec(), [n, s, s, 3], &dev))
            .unwrap(),
    );
    let want_latents = npy(dir, "latents");
    let lat_diff = max_abs(&latents, want_latents.as_f32());

    let blocks = npy(dir, "context_blocks");
    let Dynamics::Lewm(lewm) = &model.dynamics else {
        panic!("imported a LeWM checkpoint as another model")
    };
    let ctx = Tensor::<3>::from_data(TensorData::new(latents[..3 * d].to_vec(), [1, 3, d]), &dev);
    let acts = Tensor::<3>::from_data(TensorData::new(blocks.as_f32().to_vec(), blocks.shape.clone()), &dev);
    let one_step = to_vec(lewm.forward(ctx, acts));
    let step_diff = max_abs(&one_step, npy(dir, "one_step").as_f32());

    let cands = npy(dir, "candidates");
    let (b, h, a) = (cands.shape[0], cands.shape[1], cands.shape[2]);
    let z0 = Tensor::<2>::from_data(TensorData::new(latents[..d].to_vec(), [1, d]), &dev).repeat_dim(0, b);
    let blocks = Tensor::<3>::from_data(TensorData::new(cands.as_f32().to_vec(), [b, h, a]), &dev);
    let rollout = to_vec(model.predict(z0, blocks).unwrap());
    let want_rollout = npy(dir, "rollout");
    let roll_diff = max_abs(&rollout, want_rollout.as_f32());

    // CEM costs of the fixed candidates, on the fused engine (the planner's default path)
    // and from burn's rollout.
    let want_costs = npy(dir, "costs");
    let goal = &want_latents.as_f32()[3 * d..4 * d];
    let mut engine = Engine::from_model(&model).unwrap();
    let engine_latents = engine.encode(frames.as_u8(), n).unwrap();
    let engine_lat_diff = max_abs(&engine_latents, want_latents.as_f32());
    let engine_roll = engine.predict(&latents[..d], cands.as_f32(), b, h).unwrap();
    let engine_roll_diff = max_abs(&engine_roll, want_rollout.as_f32());
    let mut timer = DynamicsTimer::default();
    let engine_costs = plan_costs(
        &mut engine,
        &latents[..d],
        goal,
        cands.as_f32(),
        b,
        h,
        0.0,
        &[],
        &mut timer,
    )
    .unwrap();
    let burn_costs: Vec<f32> = (0..b)
        .map(|i| fastlewm_plan::cost::sq_dist(&rollout[(i * h + h - 1) * d..(i * h + h) * d], goal))
        .collect();
    let rel = |got: &[f32]| {
        got.iter()
            .zip(want_costs.as_f32())
            .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
            .fold(0.0, f32::max)
    };
    let cost_diff = rel(&engine_costs).max(rel(&burn_costs));
    println!(
        "{}: max abs diff latents {lat_diff:.2e} (engine {engine_lat_diff:.2e}), one-step {step_diff:.2e}, \
         rollout {roll_diff:.2e} (engine {engine_roll_diff:.2e}), CEM costs relative {cost_diff:.2e}",
        dir.display()
    );
    for (what, diff) in [
        ("latents", lat_diff),
        ("engine latents", engine_lat_diff),
        ("one-step predictions", step_diff),
        ("rollout", roll_diff),
        ("engine rollout", engine_roll_diff),
        ("CEM costs (relative)", cost_diff),
    ] {
        assert!(diff <= TOL, "{what}: max abs diff {diff} > {TOL}");
    }
    [lat_diff, step_diff, roll_diff, cost_diff]
}

#[test]
fn committed_fixtures_match_pytorch() {
    check_parity(&fixtures());
    // Fixtures made elsewhere, e.g. at paper size: `make_fixtures.py --size paper --out DIR`.
    if let Ok(dir) = std::env::var("FASTLEWM_LEWM_FIXTURES") {
        check_parity(Path::new(&dir));
    }
}

#[test]
fn fresh_fixtures_match_pytorch_when_torch_is_available() {
    let Some(py) = python_with("import torch, numpy", "torch") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    run_script(
        &py,
        "make_fixtures.py",
        &[
            "--seed".as_ref(),
            "7".as_ref(),
            "--out".as_ref(),
            tmp.path().as_os_str(),
        ],
    );
    check_parity(tmp.path());
    // And back: our export loads strictly into the PyTorch model and reproduces its outputs.
    let run = import(tmp.path(), tmp.path());
    let export = tmp.path().join("export");
    export_lewm(&run, &export, false).unwrap();
    let out = run_script(
        &py,
        "make_fixtures.py",
        &[
            "--check-export".as_ref(),
            export.as_os_str(),
            "--out".as_ref(),
            tmp.path().as_os_str(),
        ],
    );
    println!("torch.load of our export: {out}");
}

fn lewm_weights() -> TensorMap {
    read_lewm_weights(&fixtures().join("weights.pt")).unwrap()
}

fn import_error(map: &TensorMap) -> String {
    let c = read_lewm_config(&fixtures().join("config.json"), 5).unwrap();
    lewm_to_ours(map, &c, Path::new("weights.pt")).unwrap_err().to_string()
}

#[test]
fn renamed_key_is_refused_naming_both_names() {
    let mut map = lewm_weights();
    let key = "encoder.encoder.layer.1.attention.attention.key.weight";
    let t = map.remove(key).unwrap();
    map.insert("encoder.encoder.layer.1.attention.attention.k_proj.weight".into(), t);
    let e = import_error(&map);
    assert!(e.contains(&format!("missing {key}")), "{e}");
    assert!(
        e.contains("unexpected encoder.encoder.layer.1.attention.attention.k_proj.weight"),
        "{e}"
    );
    assert!(e.contains("2 problems"), "{e}");
}

#[test]
fn mis_shaped_tensor_is_refused_naming_it() {
    let mut map = lewm_weights();
    let key = "predictor.transformer.layers.0.attn.to_qkv.weight";
    let t = map.get_mut(key).unwrap();
    t.shape = vec![t.shape[1], t.shape[0]];
    let e = import_error(&map);
    assert!(
        e.contains(&format!("{key} has shape [48, 96], expected [96, 48]")),
        "{e}"
    );
    assert!(e.starts_with("weights.pt: "), "{e}");
}

#[test]
fn safetensors_checkpoints_import_like_pt() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("model.safetensors");
    write_safetensors(&path, &lewm_weights()).unwrap();
    let c = read_lewm_config(&fixtures().join("config.json"), 5).unwrap();
    let from_st = lewm_to_ours(&read_lewm_weights(&path).unwrap(), &c, &path).unwrap();
    let from_pt = lewm_to_ours(&lewm_weights(), &c, Path::new("weights.pt")).unwrap();
    assert_eq!(from_st, from_pt);
}

#[test]
fn export_gives_back_lewms_state_dict_and_config() {
    let tmp = tempfile::tempdir().unwrap();
    let run = import(&fixtures(), tmp.path());
    let out = tmp.path().join("export");
    export_lewm(&run, &out, false).unwrap();
    let original = lewm_weights();
    for file in ["weights.pt", "model.safetensors"] {
        let back = read_lewm_weights(&out.join(file)).unwrap();
        assert_eq!(back.keys().collect::<Vec<_>>(), original.keys().collect::<Vec<_>>());
        for (k, t) in &original {
            match t.values {
                // num_batches_tracked is not kept (unused with momentum 0.1): exported as 0.
                Values::I64(_) => assert_eq!(back[k].values, Values::I64(vec![0]), "{k}"),
                Values::F32(_) => assert_eq!(&back[k], t, "{file}: {k}"),
            }
        }
    }
    let c = read_lewm_config(&out.join("config.json"), 5).unwrap();
    assert_eq!(c, read_lewm_config(&fixtures().join("config.json"), 5).unwrap());
    assert!(
        export_lewm(&run, &out, false)
            .unwrap_err()
            .to_string()
            .contains("already exists")
    );
}

#[test]
fn dataset_mismatches_are_refused_before_writing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = fixtures();
    let run = tmp.path().join("run");
    let e = import_lewm(
        &dir.join("weights.pt"),
        Some(&dir.join("config.json")),
        5,
        &context(64, 2),
        &run,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--image-size 32"), "{e}");
    let e = import_lewm(
        &dir.join("weights.pt"),
        Some(&dir.join("config.json")),
        5,
        &context(32, 5),
        &run,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("2-d actions"), "{e}");
    assert!(!run.exists());
}
