//! Checkpoint parity with the Fast-LeWM authors' release: files written by the release's own
//! classes (`crates/interop/scripts/make_release_fixtures.py`: `jepa.JEPA`, `module.*` and an
//! HF `ViTModel`, random non-trivial weights) imported into a run must reproduce the release's
//! latents, prefix tokens, all five prefix predictions and CEM costs with and without
//! self-consistency, on burn and on the fused engine, from both checkpoint formats: the
//! whole-module pickle (`*_object.ckpt`) and the Lightning state dict (`*_weights.ckpt`).
//!
//! The committed small fixtures (`tests/fixtures/release_small*`: `make_release_fixtures.py
//! --size small [--variant no-state-token] --out DIR`, the plain `weights.pt` left out) always
//! run. `FASTLEWM_RELEASE_FIXTURES=DIR` adds a directory made elsewhere (e.g. `--size paper`,
//! 207 MB), imported with no config at all. With a Python that has torch and transformers
//! 5.3.0 (`FASTLEWM_PYTHON`, else `python3`), fresh fixtures from another seed run too and our
//! export is loaded back into the release's classes with `strict=True`.

mod common;

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_data::ActionStats;
use fastlewm_engine::Engine;
use fastlewm_infer::PlanningModel;
use fastlewm_interop::{RunContext, export_lewm, import_lewm, lewm_to_ours, read_lewm_weights};
use fastlewm_model::{BurnPlanning, Dynamics, ModelConfig, WorldModel, frames_tensor};
use fastlewm_plan::cost::{DynamicsTimer, plan_costs};
use fastlewm_train::RunDir;

use common::{max_abs, max_rel, npy, python_with, run_script, to_vec};

/// The bound on latents, prefixes and predictions (costs: relative to max(1, |cost|)).
const TOL: f32 = 1e-4;
/// The release's self-consistency split at H = 5 (`action_num_blocks_per_step: [2, 3]`).
const HOPS: [usize; 2] = [2, 3];

fn fixtures(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn context(image_size: usize) -> RunContext {
    RunContext {
        env: "two-room".into(),
        image_size,
        action_stats: ActionStats {
            mean: vec![0.0; 2],
            std: vec![1.0; 2],
        },
        dataset: "fixtures".into(),
    }
}

/// The fixture's `config.json`.
fn fixture_config(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap()
}

/// Imports `dir/file` into a run under `tmp` (with the fixture's config, or none) and returns
/// the run path after checking the config it got against the fixture's own description.
fn import(dir: &Path, file: &str, with_config: bool, tmp: &Path) -> PathBuf {
    let fixture = fixture_config(dir);
    let run = tmp.join(format!("run-{file}"));
    let config = dir.join("config.json");
    let rc = import_lewm(
        &dir.join(file),
        with_config.then_some(config.as_path()),
        5,
        &context(fixture["image_size"].as_u64().unwrap() as usize),
        &run,
        false,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut want: ModelConfig = serde_json::from_value(fixture["model"].clone()).unwrap();
    want.preset = "release-import".into();
    // Fields Fast-LeWM does not use come from the paper preset on import.
    let paper = ModelConfig::preset("paper", want.kind, want.action_dim).unwrap();
    (want.action_embedder, want.lewm) = (paper.action_embedder, paper.lewm);
    assert_eq!(rc.model, want, "{file}: the imported config");
    run
}

/// Every comparison for `dir/file`; returns the max differences (latents, prefixes,
/// predictions, costs, costs with self-consistency) over burn and the engine.
fn check_parity(dir: &Path, file: &str, with_config: bool) -> [f32; 5] {
    let tmp = tempfile::tempdir().unwrap();
    let run = import(dir, file, with_config, tmp.path());
    let rc = RunDir::new(&run).read_config().unwrap();
    let dev = Device::flex();
    let model = WorldModel::load(&rc.model, &RunDir::new(&run).weights(), &dev).unwrap();
    let d = rc.model.latent_dim;

    let frames = npy(dir, "frames");
    let (n, s) = (frames.shape[0], frames.shape[1]);
    let want_latents = npy(dir, "latents");
    let latents = to_vec(
        model
            .encode(frames_tensor(frames.as_u8().to_vec(), [n, s, s, 3], &dev))
            .unwrap(),
    );
    let mut engine = Engine::from_model(&model).unwrap();
    let engine_latents = engine.encode(frames.as_u8(), n).unwrap();
    let lat = max_abs(&latents, want_latents.as_f32()).max(max_abs(&engine_latents, want_latents.as_f32()));

    // Every candidate from the fixture's anchor (frame 0) towards its goal (frame 3).
    let blocks = npy(dir, "blocks");
    let (b, h, bd) = (blocks.shape[0], blocks.shape[1], blocks.shape[2]);
    let z0 = &want_latents.as_f32()[..d];
    let goal = &want_latents.as_f32()[3 * d..4 * d];
    let z0_burn = Tensor::<2>::from_data(TensorData::new(z0.to_vec(), [1, d]), &dev).repeat_dim(0, b);
    let blocks_burn = Tensor::<3>::from_data(TensorData::new(blocks.as_f32().to_vec(), [b, h, bd]), &dev);
    let Dynamics::FastLewm(fast) = &model.dynamics else {
        panic!("imported a release checkpoint as another model")
    };
    let prefixes = to_vec(fast.prefixes(z0_burn.clone(), blocks_burn.clone()));
    let pre = max_abs(&prefixes, npy(dir, "prefixes").as_f32());
    let want_pred = npy(dir, "predictions");
    let burn_pred = to_vec(model.predict(z0_burn, blocks_burn).unwrap());
    let engine_pred = engine.predict(z0, blocks.as_f32(), b, h).unwrap();
    let pred = max_abs(&burn_pred, want_pred.as_f32()).max(max_abs(&engine_pred, want_pred.as_f32()));

    // The planner's costs through both models, without and with self-consistency (weight 1).
    let mut cost = [0f32; 2];
    for (i, (beta, want)) in [(0.0, "costs"), (1.0, "costs_consistency")].into_iter().enumerate() {
        let want = npy(dir, want);
        let mut timer = DynamicsTimer::default();
        let mut burn_model = BurnPlanning::new(model.clone(), dev.clone());
        for m in [&mut engine as &mut dyn PlanningModel, &mut burn_model] {
            let got = plan_costs(m, z0, goal, blocks.as_f32(), b, h, beta, &HOPS, &mut timer).unwrap();
            cost[i] = cost[i].max(max_rel(&got, want.as_f32()));
        }
    }
    println!(
        "{}/{file}: max abs diff latents {lat:.2e}, prefixes {pre:.2e}, predictions {pred:.2e}; \
         CEM costs relative {:.2e}, with self-consistency {:.2e} (burn and fused engine)",
        dir.display(),
        cost[0],
        cost[1]
    );
    for (what, diff) in [
        ("latents", lat),
        ("prefixes", pre),
        ("predictions", pred),
        ("costs", cost[0]),
        ("costs with self-consistency", cost[1]),
    ] {
        assert!(diff <= TOL, "{file} {what}: max diff {diff} > {TOL}");
    }
    [lat, pre, pred, cost[0], cost[1]]
}

#[test]
fn committed_release_fixtures_match_the_release() {
    for file in ["Fast-lewm_object.ckpt", "Fast-lewm_weights.ckpt"] {
        check_parity(&fixtures("release_small"), file, true);
    }
    check_parity(&fixtures("release_small_no_state_token"), "Fast-lewm_object.ckpt", true);
    // Made elsewhere, e.g. at paper size, where the shapes alone give the config.
    if let Ok(dir) = std::env::var("FASTLEWM_RELEASE_FIXTURES") {
        for file in ["Fast-lewm_object.ckpt", "Fast-lewm_weights.ckpt"] {
            check_parity(Path::new(&dir), file, false);
        }
    }
}

#[test]
fn the_two_formats_hold_the_same_tensors() {
    let dir = fixtures("release_small");
    let object = read_lewm_weights(&dir.join("Fast-lewm_object.ckpt")).unwrap();
    let lightning = read_lewm_weights(&dir.join("Fast-lewm_weights.ckpt")).unwrap();
    // The Lightning module's own `sigreg.*` buffers are dropped with the `model.` prefix.
    assert_eq!(object.len(), 126);
    assert_eq!(object, lightning);
}

fn import_error(map: &fastlewm_interop::tensors::TensorMap) -> String {
    let dir = fixtures("release_small");
    let mut c: ModelConfig = serde_json::from_value(fixture_config(&dir)["model"].clone()).unwrap();
    c.preset = "release-import".into();
    lewm_to_ours(map, &c, Path::new("Fast-lewm_object.ckpt"))
        .unwrap_err()
        .to_string()
}

#[test]
fn every_bad_key_is_listed_in_one_error() {
    let mut map = read_lewm_weights(&fixtures("release_small").join("Fast-lewm_object.ckpt")).unwrap();
    let renamed = "predictor.transition_stack.layers.1.value_proj.to_v.weight";
    let t = map.remove(renamed).unwrap();
    map.insert("predictor.transition_stack.layers.1.value_proj.to_qkv.weight".into(), t);
    let shaped = "action_encoder.impl.temporal_mixer.layers.0.attn.to_qkv.weight";
    let t = map.get_mut(shaped).unwrap();
    t.shape = vec![t.shape[1], t.shape[0]];
    map.remove("action_encoder.impl.out_norm.bias");
    let e = import_error(&map);
    assert!(e.starts_with("Fast-lewm_object.ckpt: "), "{e}");
    assert!(e.contains("4 problems"), "{e}");
    assert!(e.contains(&format!("missing {renamed}")), "{e}");
    assert!(
        e.contains("unexpected predictor.transition_stack.layers.1.value_proj.to_qkv.weight"),
        "{e}"
    );
    assert!(
        e.contains(&format!("{shaped} has shape [48, 96], expected [96, 48]")),
        "{e}"
    );
    assert!(e.contains("missing action_encoder.impl.out_norm.bias"), "{e}");
    assert!(!e.contains('\n'), "{e}");
}

#[test]
fn broken_files_are_refused_in_one_line_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let original = std::fs::read(fixtures("release_small").join("Fast-lewm_object.ckpt")).unwrap();
    let cut = tmp.path().join("cut.ckpt");
    std::fs::write(&cut, &original[..original.len() / 2]).unwrap();
    let garbage = tmp.path().join("garbage.ckpt");
    std::fs::write(&garbage, b"PK\x03\x04 not really a zip").unwrap();
    let run = tmp.path().join("run");
    for f in [&cut, &garbage] {
        let e = import_lewm(f, None, 5, &context(32), &run, false)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with(&f.display().to_string()), "{e}");
        assert!(!e.contains('\n'), "{e}");
        assert!(!run.exists());
    }
    // The small fixture's 48-wide ViT has 16-wide heads, which the shapes cannot tell: without
    // its config the import asks for the field.
    let e = import_lewm(
        &fixtures("release_small").join("Fast-lewm_object.ckpt"),
        None,
        5,
        &context(32),
        &run,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("encoder.num_attention_heads"), "{e}");
    // A LeWM state dict has no shapes to read a config from.
    let e = import_lewm(
        &fixtures("lewm_small").join("weights.pt"),
        None,
        5,
        &context(32),
        &run,
        false,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--config"), "{e}");
    assert!(!run.exists());
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 2);
}

#[test]
fn export_gives_back_the_releases_state_dict() {
    let dir = fixtures("release_small");
    let tmp = tempfile::tempdir().unwrap();
    let run = import(&dir, "Fast-lewm_object.ckpt", true, tmp.path());
    let out = tmp.path().join("export");
    export_lewm(&run, &out, false).unwrap();
    let original = read_lewm_weights(&dir.join("Fast-lewm_object.ckpt")).unwrap();
    for file in ["weights.pt", "model.safetensors"] {
        let back = read_lewm_weights(&out.join(file)).unwrap();
        assert_eq!(back.keys().collect::<Vec<_>>(), original.keys().collect::<Vec<_>>());
        for (k, t) in &original {
            if k.ends_with("num_batches_tracked") {
                continue; // not kept (unused with momentum 0.1): exported as 0
            }
            assert_eq!(&back[k], t, "{file}: {k}");
        }
    }
    // The exported config describes the same network: importing the export gives the run back.
    let again = tmp.path().join("again");
    let rc = import_lewm(
        &out.join("weights.pt"),
        Some(&out.join("config.json")),
        5,
        &context(32),
        &again,
        false,
    )
    .unwrap();
    assert_eq!(rc.model, RunDir::new(&run).read_config().unwrap().model);
}

#[test]
fn fresh_release_fixtures_match_when_torch_is_available() {
    // transformers 5.3.0 is the release's pin: newer ones rename the ViT's state-dict keys.
    let check = "import torch, numpy, transformers; assert transformers.__version__ == '5.3.0'";
    let Some(py) = python_with(check, "torch and transformers 5.3.0") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let fresh = tmp.path().join("fresh");
    let script = "make_release_fixtures.py";
    run_script(
        &py,
        script,
        &["--seed", "7", "--size", "small", "--out"]
            .map(std::ffi::OsStr::new)
            .into_iter()
            .chain([fresh.as_os_str()])
            .collect::<Vec<_>>(),
    );
    for file in ["Fast-lewm_object.ckpt", "Fast-lewm_weights.ckpt", "weights.pt"] {
        check_parity(&fresh, file, true);
    }
    // And back: our export loads into the release's classes with strict=True and reproduces
    // the fixtures' outputs there.
    let run = import(&fresh, "Fast-lewm_object.ckpt", true, tmp.path());
    let export = tmp.path().join("export");
    export_lewm(&run, &export, false).unwrap();
    let out = run_script(
        &py,
        script,
        &[
            "--check-export".as_ref(),
            export.as_os_str(),
            "--out".as_ref(),
            fresh.as_os_str(),
        ],
    );
    println!("the release's classes on our export: {out}");
}
