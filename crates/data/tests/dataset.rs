//! Round trips, validation errors, the clip sampler and the protocol rule on hand-built
//! datasets whose every value is known.

use std::path::{Path, PathBuf};

use fastlewm_data::npy::{DType, NpyWriter};
use fastlewm_data::*;

const S: usize = 2;
const A: usize = 2;

/// Row r (global) has pixel bytes all = r % 251, action = (r, -2r) except NaN on each
/// episode's last row, and proprio = (r, r + 0.5).
fn build(dir: &Path, lens: &[usize]) -> PathBuf {
    let out = dir.join("hand");
    let spec = DatasetSpec {
        env: "two-room".into(),
        image_size: S,
        action_dim: A,
        state_columns: vec![("proprio".into(), 2)],
        policy: "hand".into(),
        seed: 0,
        max_episode_steps: 100,
        simulator: "native".into(),
    };
    let mut w = DatasetWriter::create(&out, spec, false).unwrap();
    let mut r = 0usize;
    for &len in lens {
        let mut ep = Episode {
            len,
            ..Default::default()
        };
        for t in 0..len {
            ep.pixels.extend(std::iter::repeat_n((r % 251) as u8, S * S * 3));
            if t + 1 == len {
                ep.actions.extend([f32::NAN, f32::NAN]);
            } else {
                ep.actions.extend([r as f32, -2.0 * r as f32]);
            }
            ep.states.extend([r as f32, r as f32 + 0.5]);
            r += 1;
        }
        w.append(&ep).unwrap();
    }
    w.finish().unwrap();
    out
}

#[test]
fn round_trip_keeps_every_column() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = build(tmp.path(), &[30, 12, 40]);
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!((ds.len(), ds.episodes()), (82, 3));
    assert_eq!(ds.ep_offset(), &[0, 30, 42]);
    assert_eq!(ds.ep_len(), &[30, 12, 40]);
    assert_eq!(ds.ep_idx()[31], 1);
    assert_eq!(ds.step_idx()[45], 3);
    assert_eq!(ds.frame(50), &[50u8; 12]);
    assert_eq!(ds.action(50), &[50.0, -100.0]);
    assert!(ds.action(29)[0].is_nan() && ds.action(81)[1].is_nan());
    assert_eq!(ds.state(7), vec![7.0, 7.5]);
    let names: Vec<String> = ds.columns().into_iter().map(|c| c.0).collect();
    assert_eq!(
        names,
        [
            "pixels",
            "action",
            "ep_idx",
            "step_idx",
            "ep_offset",
            "ep_len",
            "proprio"
        ]
    );
    // No temporary directory is left beside the dataset.
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
}

#[test]
fn an_unfinished_writer_leaves_nothing_under_the_final_name() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    let spec = DatasetSpec {
        env: "two-room".into(),
        image_size: S,
        action_dim: A,
        state_columns: vec![],
        policy: "hand".into(),
        seed: 0,
        max_episode_steps: 1,
        simulator: "native".into(),
    };
    let w = DatasetWriter::create(&out, spec.clone(), false).unwrap();
    drop(w);
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
    // An existing dataset is not replaced without overwrite.
    let dir = build(tmp.path(), &[3]);
    let err = DatasetWriter::create(&dir, spec, false).err().unwrap().to_string();
    assert!(err.contains("already exists"), "{err}");
}

fn open_err(dir: &Path) -> String {
    let e = Dataset::open(dir).unwrap_err().to_string();
    assert!(!e.contains('\n'), "one line: {e}");
    e
}

#[test]
fn bad_datasets_are_one_line_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let fresh = || {
        let d = tmp.path().join("d");
        let _ = std::fs::remove_dir_all(&d);
        let built = build(tmp.path(), &[10, 10]);
        std::fs::rename(built, &d).unwrap();
        d
    };

    assert!(open_err(&tmp.path().join("nope")).contains("not found"));

    let d = fresh();
    std::fs::remove_file(d.join("action.npy")).unwrap();
    let e = open_err(&d);
    assert!(e.contains("action.npy") && e.contains("missing"), "{e}");

    let d = fresh();
    let bytes = std::fs::read(d.join("pixels.npy")).unwrap();
    std::fs::write(d.join("pixels.npy"), &bytes[..bytes.len() - 5]).unwrap();
    let e = open_err(&d);
    assert!(e.contains("pixels.npy") && e.contains("truncated"), "{e}");

    // Row count mismatch: a proprio column with one row too few.
    let d = fresh();
    let mut w = NpyWriter::create(&d.join("proprio.npy"), DType::F32, &[2]).unwrap();
    w.write_f32(&[0.0; 19 * 2]).unwrap();
    w.finish().unwrap();
    let e = open_err(&d);
    assert!(e.contains("proprio.npy") && e.contains("shape [19, 2]"), "{e}");

    // Wrong dtype.
    let d = fresh();
    let mut w = NpyWriter::create(&d.join("ep_idx.npy"), DType::I64, &[]).unwrap();
    w.write_i64(&[0; 20]).unwrap();
    w.finish().unwrap();
    let e = open_err(&d);
    assert!(e.contains("ep_idx.npy") && e.contains("int64"), "{e}");

    // Wrong frame shape vs meta.json.
    let d = fresh();
    let mut w = NpyWriter::create(&d.join("pixels.npy"), DType::U8, &[3, 3, 3]).unwrap();
    w.write_bytes(&vec![0u8; 20 * 27]).unwrap();
    w.finish().unwrap();
    assert!(open_err(&d).contains("pixels.npy"));

    // meta.json of another version, or not JSON.
    let d = fresh();
    let meta = std::fs::read_to_string(d.join("meta.json")).unwrap();
    std::fs::write(
        d.join("meta.json"),
        meta.replace("\"format_version\": 1", "\"format_version\": 7"),
    )
    .unwrap();
    let e = open_err(&d);
    assert!(e.contains("meta.json") && e.contains("version 7"), "{e}");
    std::fs::write(d.join("meta.json"), "{ nope").unwrap();
    assert!(open_err(&d).contains("not valid JSON"));

    // Inconsistent episode index.
    let d = fresh();
    let mut w = NpyWriter::create(&d.join("step_idx.npy"), DType::I32, &[]).unwrap();
    w.write_i32(&[0; 20]).unwrap();
    w.finish().unwrap();
    let e = open_err(&d);
    assert!(e.contains("step_idx.npy") && e.contains("row 1"), "{e}");
}

#[test]
fn clips_have_the_right_starts_stride_blocks_and_normalisation() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&build(tmp.path(), &[30, 12, 40])).unwrap();
    // LeWM: 4 steps span 20 rows. Episode 0: starts 0..=10, ep 1: none, ep 2: 0..=20.
    let idx = ClipIndex::new(&ds, &[0, 1, 2], 4, FRAMESKIP);
    assert_eq!(idx.len(), 11 + 21);
    assert_eq!(idx.clips[0], (0, 0));
    assert_eq!(idx.clips[10], (0, 10));
    assert_eq!(idx.clips[11], (2, 0));
    let stats = ds.action_stats().unwrap();
    let b = idx.load(&ds, &stats, &[10, 31]);
    assert_eq!((b.batch, b.steps, b.block_dim), (2, 4, 10));
    assert_eq!(b.frames.len(), 2 * 4 * S * S * 3);
    // Frames at stride 5 from row 10 and from row 42 + 20 = 62.
    let f = |clip: usize, k: usize| b.frames[(clip * 4 + k) * S * S * 3];
    assert_eq!([f(0, 0), f(0, 1), f(0, 2), f(0, 3)], [10, 15, 20, 25]);
    assert_eq!([f(1, 0), f(1, 3)], [62, 77]);
    // Block k holds 5 z-scored primitive actions in order, first one first.
    let raw = |r: f32| {
        [
            (r - stats.mean[0]) / stats.std[0],
            (-2.0 * r - stats.mean[1]) / stats.std[1],
        ]
    };
    let block = |clip: usize, k: usize| &b.actions[(clip * 4 + k) * 10..][..10];
    assert_eq!(
        &block(0, 0)[..4],
        &[raw(10.0)[0], raw(10.0)[1], raw(11.0)[0], raw(11.0)[1]]
    );
    assert_eq!(&block(0, 3)[6..8], &raw(28.0)[..]);
    // Row 29 is episode 0's last row: its NaN action becomes 0.
    assert_eq!(&block(0, 3)[8..], &[0.0, 0.0]);
    // Clip 31 = episode 2 start 20: its last action row (81) is the NaN row -> 0.
    assert_eq!(&block(1, 3)[8..], &[0.0, 0.0]);
    assert!(b.actions.iter().all(|v| v.is_finite()));
    // Fast-LeWM: 6 steps span 30 rows; episode 0 (30 rows) has exactly one clip.
    let fast = ClipIndex::new(&ds, &[0], 6, FRAMESKIP);
    assert_eq!(fast.clips, vec![(0, 0)]);
}

#[test]
fn action_stats_skip_nan_rows() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&build(tmp.path(), &[4, 3])).unwrap();
    // Finite rows: 0, 1, 2, 4, 5 -> mean 2.4; unbiased std of (0,1,2,4,5).
    let s = ds.action_stats().unwrap();
    assert!((s.mean[0] - 2.4).abs() < 1e-6 && (s.mean[1] + 4.8).abs() < 1e-6);
    let var = [0.0f64, 1.0, 2.0, 4.0, 5.0]
        .iter()
        .map(|v| (v - 2.4).powi(2))
        .sum::<f64>()
        / 4.0;
    assert!((s.std[0] as f64 - var.sqrt()).abs() < 1e-5);
}

#[test]
fn sampler_is_seeded_epoch_wise_and_a_pure_function_of_the_step() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&build(tmp.path(), &[30, 40])).unwrap();
    let idx = ClipIndex::new(&ds, &[0, 1], 4, FRAMESKIP);
    let mut a = ClipSampler::new(idx.clone(), 4, 3);
    let mut b = ClipSampler::new(idx.clone(), 4, 3);
    let per_epoch = a.batches_per_epoch();
    assert_eq!(per_epoch, 32 / 4);
    // One epoch covers every clip exactly once.
    let mut seen: Vec<usize> = (0..per_epoch as u64).flat_map(|s| a.batch_indices(s)).collect();
    seen.sort_unstable();
    assert_eq!(seen, (0..32).collect::<Vec<_>>());
    // Jumping straight to a step gives the same batch (resume).
    assert_eq!(b.batch_indices(13), a.batch_indices(13));
    // Epochs differ, seeds differ.
    assert_ne!(a.batch_indices(0), a.batch_indices(per_epoch as u64));
    let mut c = ClipSampler::new(idx, 4, 4);
    assert_ne!(c.batch_indices(0), a.batch_indices(0));
}

#[test]
fn max_adaptive_clips_take_the_longest_fit_and_batch_one_length_at_a_time() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&build(tmp.path(), &[30, 12, 40])).unwrap();
    // A start fits t frames when start + 5 (t - 1) < len (the release's rule), t in 2..=6.
    let idx = ClipIndex::max_adaptive(&ds, &[0, 1, 2], 2, 6, FRAMESKIP);
    let steps = |e: u32, start: u32| {
        let i = idx.clips.iter().position(|&c| c == (e, start)).unwrap();
        idx.steps[i]
    };
    assert_eq!((steps(0, 0), steps(0, 4), steps(0, 5), steps(0, 24)), (6, 6, 5, 2));
    assert!(!idx.clips.contains(&(0, 25)), "row 25 + 5 is past episode 0");
    assert_eq!((steps(1, 0), steps(1, 6)), (3, 2));
    assert_eq!(idx.clips.iter().filter(|c| c.0 == 1).count(), 7);
    assert_eq!(idx.num_steps, 6);
    assert!(!idx.fixed());
    // The last action block may run past the episode: zeros there.
    let stats = ds.action_stats().unwrap();
    let last = idx.clips.iter().position(|&c| c == (0, 24)).unwrap();
    let b = idx.load(&ds, &stats, &[last]);
    assert_eq!(b.steps, 2);
    assert_eq!(b.frames[S * S * 3], 29, "second frame is row 24 + 5");
    assert!(b.actions[10..].iter().all(|v| *v == 0.0) && b.actions[..8].iter().any(|v| *v != 0.0));
    // Batches: one length each, full ones only, every epoch a reshuffle of the same set.
    let mut sampler = ClipSampler::new(idx.clone(), 3, 9);
    let per_epoch = sampler.batches_per_epoch();
    let by_len = |t: u8| idx.steps.iter().filter(|&&s| s == t).count() / 3;
    assert_eq!(per_epoch, (2..=6).map(by_len).sum::<usize>());
    let mut seen = Vec::new();
    for step in 0..per_epoch as u64 {
        let which = sampler.batch_indices(step);
        assert_eq!(which.len(), 3);
        assert!(which.iter().all(|&i| idx.steps[i] == idx.steps[which[0]]), "{which:?}");
        seen.extend(which);
    }
    let n = seen.len();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), n, "a clip twice in one epoch");
    let mut again = ClipSampler::new(idx, 3, 9);
    assert_eq!(
        again.batch_indices(per_epoch as u64 + 2),
        sampler.batch_indices(per_epoch as u64 + 2)
    );
}

#[test]
fn split_is_by_episode_disjoint_and_seeded() {
    let (train, val) = split_episodes(100, 0.1, 1);
    assert_eq!((train.len(), val.len()), (90, 10));
    assert!(val.iter().all(|v| !train.contains(v)));
    assert_eq!(split_episodes(100, 0.1, 1), (train.clone(), val.clone()));
    assert_ne!(split_episodes(100, 0.1, 2).1, val);
    assert_eq!(split_episodes(3, 0.01, 0).1.len(), 1);
    assert_eq!(split_episodes(5, 0.0, 0).1.len(), 0);
}

#[test]
fn protocol_starts_leave_25_steps_in_the_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&build(tmp.path(), &[30, 12, 26, 27])).unwrap();
    // step_idx <= len - 26: ep 0 (30): steps 0..=4; ep 1 (12): none; ep 2 (26): step 0; ep 3 (27): 0..=1.
    let valid = valid_start_rows(&ds);
    assert_eq!(valid, vec![0, 1, 2, 3, 4, 42, 68, 69]);
    let pairs = eval_pairs(&ds, 8, 42).unwrap();
    let mut starts: Vec<usize> = pairs.iter().map(|p| p.start).collect();
    starts.sort_unstable();
    assert_eq!(starts, valid, "without replacement");
    for p in &pairs {
        assert_eq!(p.goal, p.start + 25);
        assert_eq!(ds.ep_idx()[p.goal], ds.ep_idx()[p.start]);
    }
    assert_eq!(eval_pairs(&ds, 5, 42).unwrap(), eval_pairs(&ds, 5, 42).unwrap());
    assert_ne!(eval_pairs(&ds, 5, 42).unwrap(), eval_pairs(&ds, 5, 43).unwrap());
    let e = eval_pairs(&ds, 9, 42).unwrap_err().to_string();
    assert!(e.contains("only 8 rows"), "{e}");
    // Held-out starts: only the chosen episodes' rows, and `None` is the whole-dataset rule.
    assert_eq!(valid_start_rows_of(&ds, Some(&[2, 3])), vec![42, 68, 69]);
    assert_eq!(valid_start_rows_of(&ds, Some(&[1])), Vec::<usize>::new());
    assert_eq!(
        eval_pairs_of(&ds, None, 5, 42).unwrap(),
        eval_pairs(&ds, 5, 42).unwrap()
    );
    let held: Vec<usize> = eval_pairs_of(&ds, Some(&[0]), 5, 7)
        .unwrap()
        .iter()
        .map(|p| p.start)
        .collect();
    assert!(held.iter().all(|&r| r <= 4), "{held:?}");
    let e = eval_pairs_of(&ds, Some(&[2, 3]), 4, 42).unwrap_err().to_string();
    assert!(e.contains("only 3 rows of the 2 chosen episodes"), "{e}");
    // No-op share with a state test: proprio x differs by exactly 25 within an episode.
    let (solved, total) = noop_share(&ds, |s, g| (g[0] - s[0]).abs() < 26.0);
    assert_eq!((solved, total), (8, 8));
    let (solved, _) = noop_share(&ds, |s, g| (g[0] - s[0]).abs() < 25.0);
    assert_eq!(solved, 0);
}

/// The simulator a dataset came from is recorded, read back, defaults to native for datasets
/// written before it was recorded, and a replay on other physics is refused in one line.
#[test]
fn the_simulator_is_recorded_and_a_mismatch_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = build(tmp.path(), &[5]);
    let text = std::fs::read_to_string(dir.join("meta.json")).unwrap();
    assert!(text.contains("\"simulator\": \"native\""), "{text}");
    // Rewritten as a dataset from before the field, and as one from MuJoCo.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v.as_object_mut().unwrap().remove("simulator");
    std::fs::write(dir.join("meta.json"), v.to_string()).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.meta.simulator, NATIVE);
    assert!(ds.meta.check_simulator(NATIVE).is_ok());
    v["simulator"] = "mujoco-3.17.0".into();
    std::fs::write(dir.join("meta.json"), v.to_string()).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let err = ds.meta.check_simulator(NATIVE).unwrap_err();
    assert!(
        err.contains("'mujoco-3.17.0'")
            && err.contains("'native'")
            && err.contains("FASTLEWM_SIMULATOR")
            && !err.contains('\n'),
        "{err}"
    );
    assert!(ds.meta.check_env_states().is_err());
    // Another tool's data names no fastlewm physics and is not refused for it.
    v["simulator"] = IMPORTED.into();
    std::fs::write(dir.join("meta.json"), v.to_string()).unwrap();
    assert!(Dataset::open(&dir).unwrap().meta.check_simulator(NATIVE).is_ok());
}
