//! Real training runs of the `tiny` preset on a small real Two-Room dataset.

use std::path::{Path, PathBuf};

use fastlewm_data::{CollectConfig, Dataset, collect};
use fastlewm_model::{ModelConfig, ModelKind};
use fastlewm_train::*;

/// burn-flex reductions depend on how the thread pool splits work, so runs that must agree
/// bit for bit (resume) do not overlap with other training tests: every test that trains
/// takes this lock.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn dataset(dir: &Path, episodes: usize, size: usize) -> PathBuf {
    let out = dir.join(format!("ds{size}"));
    let cfg = CollectConfig {
        env: "two-room".into(),
        policy: "expert".into(),
        episodes,
        image_size: size,
        seed: 11,
        max_steps: None,
        full_length: false,
        out: out.clone(),
        overwrite: false,
    };
    collect(&cfg, |_, _| {}).unwrap();
    out
}

/// The model's own recipe: Fast-LeWM trains on max-adaptive clips, LeWM on its fixed window.
fn request(kind: ModelKind, steps: u64, batch: usize, lr: f64) -> TrainRequest {
    let model = ModelConfig::preset("tiny", kind, 2).unwrap();
    let mut t = TrainConfig::paper_defaults(batch, steps, 5).with_recipe_clips(&model);
    t.lr = lr;
    t.log_every = 1;
    t.checkpoint_every = 1000;
    t.val_every = 1000;
    t.val_batches = 4;
    TrainRequest {
        model,
        train: t,
        resume: false,
        stop_after: None,
        device: fastlewm_train::cpu_device(),
    }
}

fn metrics(run: &Path) -> Vec<(u64, String, f32)> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[2].to_string(), f[3].parse().unwrap())
        })
        .collect()
}

#[test]
fn a_few_hundred_tiny_steps_lower_the_validation_loss_for_both_models() {
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path(), 60, 64)).unwrap();
    for kind in [ModelKind::FastLewm, ModelKind::Lewm] {
        let mut req = request(kind, 250, 16, 1e-3);
        req.train.val_every = 250;
        // Validation before training: the freshly initialised model, same batches.
        let run = tmp.path().join(format!("{kind:?}"));
        let stats = ds.action_stats().unwrap();
        let (_, val_eps) = fastlewm_data::split_episodes(ds.episodes(), req.train.val_fraction, req.train.seed);
        let idx = fastlewm_data::ClipIndex::new(&ds, &val_eps, req.model.clip_frames(), req.model.block_steps());
        let device = cpu_device();
        device.seed(req.train.seed);
        let fresh = fastlewm_model::WorldModel::new(&req.model, &device).unwrap();
        let before = validate(&fresh, &ds, &stats, &idx, &req.train, &device, 0)
            .unwrap()
            .unwrap();
        let out = train(&run, &ds, &req, &mut Silent).unwrap();
        let after = out.val.unwrap();
        // The trained dynamics must beat "nothing moves" (zhat = z_t) on validation clips,
        // in the trained encoder's own latent space; at initialisation they are equal.
        let trained = fastlewm_model::WorldModel::load(&req.model, &run.join("model.safetensors"), &device).unwrap();
        let mut sampler = fastlewm_data::ClipSampler::new(idx.clone(), 16, 1);
        let (mut pred, mut copy) = (0.0, 0.0);
        for i in 0..4 {
            let (frames, actions) = batch_tensors(sampler.batch(&ds, &stats, i), &device);
            let [b, t, h, w, c] = frames.dims();
            let z = trained
                .encode(frames.reshape([b * t, h, w, c]))
                .unwrap()
                .reshape([b, t, 192]);
            pred += trained
                .prediction_loss(z.clone(), actions)
                .unwrap()
                .into_scalar::<f32>();
            let base = match kind {
                ModelKind::FastLewm => z.clone().narrow(1, 0, 1).repeat_dim(1, t - 1),
                ModelKind::Lewm => z.clone().narrow(1, 0, t - 1),
            };
            copy += (z.narrow(1, 1, t - 1) - base)
                .powi_scalar(2)
                .mean()
                .into_scalar::<f32>();
        }
        eprintln!(
            "{kind:?}: val loss {:.4} -> {:.4}; val prediction {:.5} vs copy-z_t baseline {:.5}",
            before.loss,
            after.loss,
            pred / 4.0,
            copy / 4.0
        );
        assert!(
            after.loss < 0.9 * before.loss,
            "{kind:?}: {} -> {}",
            before.loss,
            after.loss
        );
        assert!(
            pred < 0.8 * copy,
            "{kind:?}: prediction {pred} is not clearly below the copy baseline {copy}"
        );
        assert!(run.join("model.safetensors").is_file() && run.join("config.json").is_file());
        let rows = metrics(&run);
        assert_eq!(rows.iter().filter(|r| r.1 == "train").count(), 250);
        assert!(rows.iter().any(|r| r.1 == "val"));
    }
}

/// Every tensor of `RUN/model.safetensors` by name, as raw bytes (the file's header order is
/// not fixed, so whole files are not compared).
fn tensors(run: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let b = std::fs::read(run.join("model.safetensors")).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&b[8..8 + n]).unwrap();
    header
        .into_iter()
        .filter(|(k, _)| k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (s, e) = (o[0].as_u64().unwrap() as usize, o[1].as_u64().unwrap() as usize);
            (k, b[8 + n + s..8 + n + e].to_vec())
        })
        .collect()
}

#[test]
fn resume_continues_exactly() {
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path(), 30, 64)).unwrap();
    let mut req = request(ModelKind::FastLewm, 6, 4, 1e-3);
    req.train.checkpoint_every = 3;
    let whole = tmp.path().join("whole");
    train(&whole, &ds, &req, &mut Silent).unwrap();
    let split = tmp.path().join("split");
    let first = TrainRequest {
        stop_after: Some(3),
        ..req.clone()
    };
    assert_eq!(train(&split, &ds, &first, &mut Silent).unwrap().steps, 3);
    let rest = TrainRequest { resume: true, ..req };
    assert_eq!(train(&split, &ds, &rest, &mut Silent).unwrap().steps, 6);
    let (a, b) = (metrics(&whole), metrics(&split));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.0, &x.1), (y.0, &y.1));
        // Validation runs in eval mode on BatchNorm's running statistics (Fast-LeWM has two on
        // the way: the projector's and pred_proj's), so it matches only if the checkpoint kept
        // their newest values.
        assert_eq!(x.2, y.2, "{} loss, uninterrupted vs resumed, step {}", x.1, x.0);
    }
    // The final weights, running statistics included, are the same.
    assert!(tensors(&whole) == tensors(&split), "final weights differ");
}

#[test]
fn bad_inputs_are_clear_errors() {
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds32 = Dataset::open(&dataset(tmp.path(), 4, 32)).unwrap();
    let req = request(ModelKind::FastLewm, 2, 2, 1e-3);
    let e = train(&tmp.path().join("r"), &ds32, &req, &mut Silent)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("meta.json") && e.contains("32 px") && e.contains("64 px"),
        "{e}"
    );

    let ds = Dataset::open(&dataset(tmp.path(), 30, 64)).unwrap();
    let run = tmp.path().join("r2");
    train(&run, &ds, &request(ModelKind::FastLewm, 1, 2, 1e-3), &mut Silent).unwrap();
    let e = train(&run, &ds, &req, &mut Silent).unwrap_err().to_string();
    assert!(e.contains("--resume"), "{e}");
    // Resume of a run whose resumable state is gone.
    std::fs::remove_dir_all(run.join("resume")).unwrap();
    let e = train(
        &run,
        &ds,
        &TrainRequest {
            resume: true,
            ..req.clone()
        },
        &mut Silent,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("state.json"), "{e}");
    // A corrupt config.
    std::fs::write(run.join("config.json"), "{").unwrap();
    let e = train(&run, &ds, &TrainRequest { resume: true, ..req }, &mut Silent)
        .unwrap_err()
        .to_string();
    assert!(e.contains("config.json") && e.contains("JSON"), "{e}");
}

#[test]
fn a_diverging_run_stops_with_the_last_checkpoint_intact() {
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path(), 30, 64)).unwrap();
    let mut req = request(ModelKind::FastLewm, 100, 4, 1e30);
    req.train.checkpoint_every = 1;
    let run = tmp.path().join("boom");
    let e = train(&run, &ds, &req, &mut Silent).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, TrainError::NonFinite { .. }), "{msg}");
    assert!(msg.contains("model.safetensors at step"), "{msg}");
    let state = std::fs::read_to_string(run.join("resume/state.json")).unwrap();
    assert!(state.contains("\"step\""));
    assert!(run.join("model.safetensors").is_file());
}

#[test]
fn runs_of_the_paper_text_fast_lewm_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let old = r#"{"format_version": 1, "model": {"kind": "fast-lewm", "fast": {"state_hidden": 768}}}"#;
    std::fs::write(tmp.path().join("config.json"), old).unwrap();
    let e = RunDir::new(tmp.path()).read_config().unwrap_err().to_string();
    assert!(
        e.contains("config.json") && e.contains("paper-text") && e.contains("retrain"),
        "{e}"
    );
}

/// A resume must continue this run on its own data (issue 21 item 4; before: `--resume` on
/// another dataset trained on it, and a `resume/` of another run or a step past the end was
/// taken as is).
#[test]
fn resume_refuses_other_data_and_foreign_checkpoints() {
    // Trains: must not overlap `resume_continues_exactly` (see SERIAL).
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path(), 30, 64)).unwrap();
    let other_dir = tmp.path().join("other");
    std::fs::create_dir(&other_dir).unwrap();
    let other = Dataset::open(&dataset(&other_dir, 31, 64)).unwrap();
    let mut req = request(ModelKind::Lewm, 4, 2, 1e-3);
    req.train.checkpoint_every = 1;
    let run = tmp.path().join("run");
    train(
        &run,
        &ds,
        &TrainRequest {
            stop_after: Some(1),
            ..req.clone()
        },
        &mut Silent,
    )
    .unwrap();
    let resume = TrainRequest {
        resume: true,
        ..req.clone()
    };
    check_split(&run, &ds, &other);
    let e = train(&run, &other, &resume, &mut Silent).unwrap_err().to_string();
    assert!(e.contains("is not the dataset this run trained on"), "{e}");
    // The same dataset moved elsewhere is still this run's.
    let moved = tmp.path().join("moved");
    std::fs::rename(&ds.dir, &moved).unwrap();
    let ds = Dataset::open(&moved).unwrap();
    // A resume/ copied from another run (another seed: another config).
    let foreign = tmp.path().join("foreign");
    let mut other_req = req.clone();
    other_req.train.seed = 99;
    train(
        &foreign,
        &ds,
        &TrainRequest {
            stop_after: Some(1),
            ..other_req
        },
        &mut Silent,
    )
    .unwrap();
    let mine = std::fs::read(run.join("resume/state.json")).unwrap();
    std::fs::copy(foreign.join("resume/state.json"), run.join("resume/state.json")).unwrap();
    let e = train(&run, &ds, &resume, &mut Silent).unwrap_err().to_string();
    assert!(e.contains("another config.json"), "{e}");
    std::fs::write(run.join("resume/state.json"), r#"{"step": 999}"#).unwrap();
    let e = train(&run, &ds, &resume, &mut Silent).unwrap_err().to_string();
    assert!(e.contains("says step 999 of a run of 4 steps"), "{e}");
    std::fs::write(run.join("resume/state.json"), mine).unwrap();
    assert_eq!(train(&run, &ds, &resume, &mut Silent).unwrap().steps, 4);
}

/// The run's split.json and the start sets of `eval --starts` drawn from it.
fn check_split(run: &Path, ds: &Dataset, other: &Dataset) {
    use fastlewm_data::Starts;
    let dir = RunDir::new(run);
    let split = RunSplit::read(&dir).unwrap().expect("train writes split.json");
    let cfg = dir.read_config().unwrap();
    assert_eq!(split, RunSplit::of(&cfg, ds));
    assert_eq!((split.episodes, split.validation.len()), (30, 3), "10% of 30 held out");
    assert_eq!(start_episodes(run, &cfg, ds, Starts::All).unwrap(), None);
    assert_eq!(
        start_episodes(run, &cfg, ds, Starts::Train).unwrap(),
        Some(split.train.clone())
    );
    assert_eq!(
        start_episodes(run, &cfg, ds, Starts::HeldOut).unwrap(),
        Some(split.validation.clone())
    );
    // Another dataset collected with the training data's policy, seed and simulator repeats
    // its episodes (31 here, 30 of them trained on): not held out.
    let e = start_episodes(run, &cfg, other, Starts::HeldOut)
        .unwrap_err()
        .to_string();
    assert!(e.contains("repeat") && e.contains("another --seed"), "{e}");
    let e = start_episodes(run, &cfg, other, Starts::Train).unwrap_err().to_string();
    assert!(e.contains("is not the dataset the run trained on"), "{e}");
    // Every episode of a dataset collected with another seed is held out.
    let fresh_dir = run.parent().unwrap().join("fresh");
    let cfg_fresh = CollectConfig {
        env: "two-room".into(),
        policy: "expert".into(),
        episodes: 6,
        image_size: 64,
        seed: 12,
        max_steps: None,
        full_length: false,
        out: fresh_dir.clone(),
        overwrite: false,
    };
    collect(&cfg_fresh, |_, _| {}).unwrap();
    let fresh = Dataset::open(&fresh_dir).unwrap();
    assert_eq!(
        start_episodes(run, &cfg, &fresh, Starts::HeldOut).unwrap(),
        Some((0..6).collect())
    );
    // A split that is not of this config is refused by name.
    let saved = std::fs::read(dir.split()).unwrap();
    let mut edited = cfg.clone();
    edited.train.seed += 1;
    let e = start_episodes(run, &edited, ds, Starts::HeldOut)
        .unwrap_err()
        .to_string();
    assert!(e.contains("split.json") && e.contains("not this run's split"), "{e}");
    std::fs::write(dir.split(), &saved).unwrap();
    // A run from before split.json recomputes the same split.
    std::fs::remove_file(dir.split()).unwrap();
    assert_eq!(
        start_episodes(run, &cfg, ds, Starts::HeldOut).unwrap(),
        Some(split.validation.clone())
    );
    // A damaged split is an error naming the file, never a silent other split.
    std::fs::write(
        dir.split(),
        br#"{"dataset":"x","dataset_digest":1,"episodes":3,"val_fraction":0.1,"seed":5,"train":[0],"validation":[1]}"#,
    )
    .unwrap();
    let e = start_episodes(run, &cfg, ds, Starts::HeldOut).unwrap_err().to_string();
    assert!(e.contains("split.json") && e.contains("do not partition"), "{e}");
    std::fs::write(dir.split(), saved).unwrap();
    // Imported runs record no dataset: only LeWM's whole-dataset protocol.
    let imported = RunConfig {
        dataset_digest: None,
        ..cfg.clone()
    };
    let e = start_episodes(run, &imported, ds, Starts::HeldOut)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--starts all"), "{e}");
}

/// A run killed before its first checkpoint holds only `config.json` and `metrics.csv`: both a
/// rerun and `--resume` start it over, with nothing deleted by hand, and end as an
/// uninterrupted run does (issue 21 item 8; before: "run directory exists" and "state.json:
/// no such file").
#[test]
fn a_run_killed_before_its_first_checkpoint_starts_over() {
    let _guard = serial();
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&dataset(tmp.path(), 30, 64)).unwrap();
    let req = request(ModelKind::FastLewm, 3, 4, 1e-3);
    let whole = tmp.path().join("whole");
    train(&whole, &ds, &req, &mut Silent).unwrap();
    let killed = |name: &str| {
        let run = tmp.path().join(name);
        std::fs::create_dir(&run).unwrap();
        std::fs::copy(whole.join("config.json"), run.join("config.json")).unwrap();
        let header = std::fs::read_to_string(whole.join("metrics.csv")).unwrap();
        std::fs::write(
            run.join("metrics.csv"),
            header.lines().next().unwrap().to_string() + "\n",
        )
        .unwrap();
        run
    };
    for resume in [false, true] {
        let run = killed(if resume { "resumed" } else { "rerun" });
        let done = train(&run, &ds, &TrainRequest { resume, ..req.clone() }, &mut Silent).unwrap();
        assert_eq!(done.steps, 3);
        assert_eq!(metrics(&run), metrics(&whole), "resume {resume}");
        assert!(tensors(&run) == tensors(&whole), "resume {resume}: weights differ");
    }
    // A directory with anything else in it is still refused.
    let other = killed("other");
    std::fs::write(other.join("notes.txt"), b"mine").unwrap();
    let e = train(&other, &ds, &req, &mut Silent).unwrap_err().to_string();
    assert!(e.contains("not empty"), "{e}");
}
