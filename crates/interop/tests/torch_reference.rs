//! One PyTorch reference: the module set `bench plan --compare-torch` times
//! (`crates/bench/pytorch/models.py`), run on the weights of one of our runs by
//! `crates/interop/scripts/make_torch_reference.py`, must reproduce what our burn model and our
//! fused engine compute from the same run (max abs diff <= 1e-4): latents, every predicted
//! latent (Fast-LeWM's H prefixes; LeWM's autoregressive rollout), from one shared anchor and
//! from one anchor per candidate, the terminal latent the planner's cost reads (torch's plain
//! `predict_terminal` and its shared-anchor `predict_terminal_shared`, the path it times) and
//! the CEM costs. So the speed comparison is of the same computation.
//!
//! The committed fixtures (`tests/fixtures/torch_reference/{lewm,fast-lewm}`: a small run
//! directory each, random weights, and torch's outputs) always run. With a Python that has
//! torch (`FASTLEWM_PYTHON`, else the bench's venv `.cache/torch-venv`, else `python3`), torch's
//! outputs are made afresh by the current models.py, for the committed runs and for new random
//! runs of all three dynamics (LeWM, Fast-LeWM, Fast-LeWM without state token);
//! `FASTLEWM_TORCH_REFERENCE_RUNS` (a path list) adds runs of your own, e.g. one `fastlewm
//! train` wrote. To remake the committed fixtures:
//!
//! ```text
//! cargo test --release -p fastlewm-interop --test torch_reference -- --ignored write_committed_runs
//! for m in lewm fast-lewm; do
//!     python crates/interop/scripts/make_torch_reference.py --run crates/interop/tests/fixtures/torch_reference/$m
//! done
//! ```

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::prelude::*;
use burn::tensor::TensorData;

use fastlewm_data::ActionStats;
use fastlewm_data::npy::NpyArray;
use fastlewm_engine::Engine;
use fastlewm_model::{ModelConfig, ModelKind, Variant, WorldModel, frames_tensor};
use fastlewm_train::run::RUN_FORMAT_VERSION;
use fastlewm_train::{RunConfig, RunDir, TrainConfig};

/// The issue's bound on latents and predictions.
const TOL: f32 = 1e-4;

/// The committed runs, by directory name.
const COMMITTED: [(&str, ModelKind, Variant); 2] = [
    ("lewm", ModelKind::Lewm, Variant::Full),
    ("fast-lewm", ModelKind::FastLewm, Variant::Full),
];

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/torch_reference")
}

/// A small model (a few hundred KB of weights, so the committed runs stay small) with every
/// part of the full one: 32 px frames in 8 px patches, a 2-layer ViT, latent 32, two layers of
/// each dynamics part (Fast-LeWM: a prefix layer before the last one, whose shortcut differs,
/// and a predictor block after the first, whose folded head differs), LeWM history 3 under
/// H = 5 (the rollout's window slides).
fn small_config(kind: ModelKind, variant: Variant) -> ModelConfig {
    let mut c = ModelConfig::preset("tiny", kind, 2).unwrap();
    c.preset = "torch-reference".into();
    c.latent_dim = 32;
    c.projector_hidden = 48;
    c.encoder.image_size = 32;
    c.encoder.patch_size = 8;
    c.encoder.width = 24;
    c.encoder.heads = 2;
    c.encoder.mlp_dim = 48;
    c.action_embedder.hidden = 32;
    c.lewm.depth = 2;
    c.lewm.heads = 2;
    c.lewm.head_dim = 16;
    c.lewm.mlp_dim = 48;
    c.fast.token_dim = 8;
    c.fast.token_hidden = 32;
    c.fast.latent_hidden = 48;
    c.fast.prefix_depth = 2;
    c.fast.prefix_heads = 2;
    c.fast.prefix_head_dim = 16;
    c.fast.prefix_mlp_dim = 48;
    c.fast.fusion_hidden = 40;
    c.fast.predictor_depth = 2;
    c.fast.value_heads = 2;
    c.fast.value_head_dim = 24;
    c.fast.predictor_mlp_dim = 48;
    c.with_variant(variant).unwrap()
}

/// The device RNG is global: tests running side by side must not interleave seed and draws.
static RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Writes a run directory as `fastlewm train` leaves one (`config.json` + `model.safetensors`,
/// through `RunDir` and `WorldModel::save`) with random weights.
fn write_run(dir: &Path, config: &ModelConfig, seed: u64) {
    let model = {
        let _guard = RNG.lock().unwrap_or_else(|e| e.into_inner());
        let device = Device::flex();
        device.seed(seed);
        // Gammas 1 + N(0, 0.1^2), running variances U(0.5, 2), the rest N(0, 0.15^2), so that no
        // path is trivially zero (AdaLN-zero heads) or one.
        fastlewm_engine::randomise(WorldModel::new(config, &device).unwrap(), 0.15)
    };
    std::fs::create_dir_all(dir).unwrap();
    let run = RunDir::new(dir);
    model.save(&run.weights()).unwrap();
    run.write_config(&RunConfig {
        format_version: RUN_FORMAT_VERSION,
        model: config.clone(),
        env: "two-room".into(),
        image_size: config.encoder.image_size,
        action_dim: config.action_dim,
        action_stats: ActionStats {
            mean: vec![0.0; config.action_dim],
            std: vec![1.0; config.action_dim],
        },
        dataset: "torch-reference fixtures (random weights)".into(),
        dataset_digest: None,
        simulator: None,
        train: TrainConfig::paper_defaults(4, 0, seed),
        created_by: "crates/interop/tests/torch_reference.rs".into(),
    })
    .unwrap();
}

fn npy(dir: &Path, name: &str) -> NpyArray {
    NpyArray::open(&dir.join(format!("{name}.npy"))).unwrap_or_else(|e| panic!("{e}"))
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

fn max_abs(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len(), "output sizes differ");
    got.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0, f32::max)
}

/// Our outputs for torch's inputs in `outputs` against torch's outputs there; panics past
/// [`TOL`], returns the largest difference.
fn compare(run: &Path, outputs: &Path) -> f32 {
    let rd = RunDir::new(run);
    let rc = rd.read_config().unwrap();
    let dev = Device::flex();
    let model = WorldModel::load(&rc.model, &rd.weights(), &dev).unwrap();
    let engine = Engine::from_model(&model).unwrap();
    let d = rc.model.latent_dim;

    let frames = npy(outputs, "frames");
    let (n, s) = (frames.shape[0], frames.shape[1]);
    let blocks = npy(outputs, "blocks");
    let (b, h, a) = (blocks.shape[0], blocks.shape[1], blocks.shape[2]);
    let blocks = blocks.as_f32();
    let latents = npy(outputs, "latents");
    let latents = latents.as_f32();
    // The anchors are torch's latents, so the dynamics are compared on the same inputs.
    let anchor = &latents[..d];
    let rows: Vec<f32> = (0..b)
        .flat_map(|i| latents[(i % n) * d..(i % n + 1) * d].to_vec())
        .collect();
    let goal = &latents[3 * d..4 * d];

    let z = |v: &[f32], rows: usize| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [rows, d]), &dev);
    let acts = || Tensor::<3>::from_data(TensorData::new(blocks.to_vec(), [b, h, a]), &dev);
    let shared = || z(anchor, 1).repeat_dim(0, b);
    let burn_latents = to_vec(
        model
            .encode(frames_tensor(frames.as_u8().to_vec(), [n, s, s, 3], &dev))
            .unwrap(),
    );
    let burn_all = to_vec(model.predict(shared(), acts()).unwrap());
    let burn_rows = to_vec(model.predict(z(&rows, b), acts()).unwrap());
    let burn_last = to_vec(model.predict_outputs(shared(), acts(), &[h - 1]).unwrap());
    let engine_latents = engine.encode(frames.as_u8(), n).unwrap();
    let engine_all = engine.predict(anchor, blocks, b, h).unwrap();
    let engine_rows = engine.predict(&rows, blocks, b, h).unwrap();
    let engine_last = engine.predict_outputs(anchor, blocks, b, h, Some(&[h - 1])).unwrap();
    let costs: Vec<f32> = engine_last
        .chunks_exact(d)
        .map(|zh| zh.iter().zip(goal).map(|(x, g)| (x - g) * (x - g)).sum())
        .collect();

    let want = |name: &str| npy(outputs, name).as_f32().to_vec();
    let (terminal, terminal_shared) = (want("terminal"), want("terminal_shared"));
    let cost_rel = costs
        .iter()
        .zip(want("costs"))
        .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
        .fold(0.0, f32::max);
    let checks = [
        ("burn latents", max_abs(&burn_latents, latents)),
        ("engine latents", max_abs(&engine_latents, latents)),
        ("burn predictions", max_abs(&burn_all, &want("predictions"))),
        ("engine predictions", max_abs(&engine_all, &want("predictions"))),
        (
            "burn predictions, anchor per row",
            max_abs(&burn_rows, &want("predictions_rows")),
        ),
        (
            "engine predictions, anchor per row",
            max_abs(&engine_rows, &want("predictions_rows")),
        ),
        (
            "burn terminal vs torch predict_terminal",
            max_abs(&burn_last, &terminal),
        ),
        (
            "engine terminal vs torch predict_terminal",
            max_abs(&engine_last, &terminal),
        ),
        (
            "burn terminal vs torch predict_terminal_shared",
            max_abs(&burn_last, &terminal_shared),
        ),
        (
            "engine terminal vs torch predict_terminal_shared",
            max_abs(&engine_last, &terminal_shared),
        ),
        ("CEM costs (relative)", cost_rel),
    ];
    let worst = checks.iter().map(|c| c.1).fold(0.0, f32::max);
    println!(
        "{} ({:?} {:?}) against torch's {}: max abs diff {worst:.2e}",
        run.display(),
        rc.model.kind,
        rc.model.variant,
        outputs.display()
    );
    for (what, diff) in &checks {
        println!("    {what:<48} {diff:.2e}");
    }
    for (what, diff) in checks {
        assert!(diff <= TOL, "{}: {what}: max abs diff {diff} > {TOL}", run.display());
    }
    worst
}

#[test]
fn committed_runs_match_pytorch() {
    for (name, kind, variant) in COMMITTED {
        let dir = fixtures().join(name);
        let rc = RunDir::new(&dir).read_config().unwrap();
        assert_eq!(
            rc.model,
            small_config(kind, variant),
            "{name}: committed config is not small_config"
        );
        compare(&dir, &dir);
    }
}

/// Runs make_torch_reference.py on `run`, writing into `out`.
fn torch_outputs(py: &Path, run: &Path, out: &Path, seed: u64) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/make_torch_reference.py");
    let o = Command::new(py)
        .arg(&script)
        .arg("--run")
        .arg(run)
        .arg("--out")
        .arg(out)
        .args(["--seed", &seed.to_string()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{} failed: {}{}",
        script.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    print!("torch: {}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn fresh_torch_outputs_match_when_torch_is_available() {
    let Some(py) = fastlewm_testkit::reference_python("import torch, numpy", "torch") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    // The committed runs, through today's models.py, on other inputs.
    for (name, _, _) in COMMITTED {
        let out = tmp.path().join(format!("committed-{name}"));
        torch_outputs(&py, &fixtures().join(name), &out, 1);
        compare(&fixtures().join(name), &out);
    }
    // New random weights for each dynamics.
    let fresh = [
        (ModelKind::Lewm, Variant::Full, 21),
        (ModelKind::FastLewm, Variant::Full, 22),
        (ModelKind::FastLewm, Variant::NoStateToken, 23),
    ];
    for (kind, variant, seed) in fresh {
        let run = tmp.path().join(format!("run-{seed}"));
        write_run(&run, &small_config(kind, variant), seed);
        torch_outputs(&py, &run, &run, seed);
        compare(&run, &run);
    }
    // Runs of your own (e.g. `fastlewm train --preset tiny` output).
    if let Some(paths) = std::env::var_os("FASTLEWM_TORCH_REFERENCE_RUNS") {
        for (i, run) in std::env::split_paths(&paths).enumerate() {
            let out = tmp.path().join(format!("extra-{i}"));
            torch_outputs(&py, &run, &out, 2);
            compare(&run, &out);
        }
    }
}

/// Remakes the committed run directories (then remake torch's outputs, see the module docs).
#[test]
#[ignore = "writes the committed fixtures"]
fn write_committed_runs() {
    for (i, (name, kind, variant)) in COMMITTED.into_iter().enumerate() {
        write_run(&fixtures().join(name), &small_config(kind, variant), 11 + i as u64);
    }
}
