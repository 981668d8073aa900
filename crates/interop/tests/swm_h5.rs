//! stable-worldmodel HDF5 import/export (feature `hdf5`): a file written by h5py with
//! hdf5plugin's Blosc (committed fixture, `crates/interop/scripts/make_swm_h5.py`), the export ->
//! import round trip, h5py reading our export (when a Python with h5py is available), and bad
//! files (missing column, wrong shape, broken chunk, truncated file, inconsistent indices).
#![cfg(feature = "hdf5")]

use std::path::{Path, PathBuf};
use std::process::Command;

use fastlewm_data::npy::NpyArray;
use fastlewm_data::{Dataset, DatasetSpec, DatasetWriter, Episode};
use fastlewm_interop::h5::{H5Source, ImportOptions, export_h5};
use hdf5_metno as h5;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/swm_small.h5")
}

fn opts(env: &str) -> ImportOptions {
    ImportOptions {
        env: env.into(),
        image_size: None,
        force: false,
    }
}

fn import(file: &Path, out: &Path, o: &ImportOptions) -> Result<Dataset, String> {
    let src = H5Source::open(file).map_err(|e| e.to_string())?;
    src.import(out, o, &mut |_| {}).map_err(|e| e.to_string())?;
    Ok(Dataset::open(out).unwrap())
}

#[test]
fn h5py_blosc_file_imports_with_every_column() {
    let tmp = tempfile::tempdir().unwrap();
    let src = H5Source::open(&fixture()).unwrap();
    assert_eq!(
        (src.layout.rows, src.layout.image_size, src.layout.action_dim),
        (21, 16, 2)
    );
    assert_eq!(src.layout.episode_column, "episode_idx");
    let states: Vec<(&str, usize)> = src
        .layout
        .state_columns
        .iter()
        .map(|c| (c.name.as_str(), c.width))
        .collect();
    assert_eq!(states, [("proprio", 2), ("reward", 1), ("state", 3)]);
    assert!(
        src.layout.skipped.iter().any(|s| s.starts_with("goal")),
        "{:?}",
        src.layout.skipped
    );
    let out = tmp.path().join("ds");
    let mut seen = Vec::new();
    src.import(&out, &opts("pusht"), &mut |r| seen.push(r)).unwrap();
    assert_eq!(seen.last(), Some(&21));
    let ds = Dataset::open(&out).unwrap();
    assert_eq!((ds.len(), ds.episodes(), ds.meta.env.as_str()), (21, 3, "pusht"));
    assert_eq!(ds.ep_len(), [7, 5, 9]);
    for r in 0..21 {
        let f = ds.frame(r);
        for (i, v) in f.iter().enumerate() {
            let (y, x, c) = (i / 48, (i / 3) % 16, i % 3);
            assert_eq!(*v as usize, (7 * r + 3 * y + 5 * x + 11 * c) % 256, "row {r} byte {i}");
        }
        let last = [6, 11, 20].contains(&r);
        let a = ds.action(r);
        if last {
            assert!(a.iter().all(|v| v.is_nan()), "row {r}: {a:?}");
        } else {
            assert_eq!(a, [r as f32 / 2.0, -(r as f32) / 4.0]);
        }
        let rf = r as f32;
        let want = [rf, rf + 0.5, 0.01 * rf, 0.1 * rf, 0.2 * rf, 0.3 * rf];
        let got = ds.state(r);
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-6),
            "row {r}: {got:?}"
        );
    }
}

#[test]
fn episode_ids_of_a_split_are_renumbered() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    {
        let f = h5::File::open_rw(&file).unwrap();
        let ids: Vec<i32> = (0..250)
            .map(|r| {
                if r < 120 {
                    7
                } else if r < 151 {
                    3
                } else {
                    40
                }
            })
            .collect();
        f.dataset("ep_idx").unwrap().write(&ids).unwrap();
    }
    let ds = import(&file, &tmp.path().join("ds"), &opts("two-room")).unwrap();
    assert_eq!(
        ds.ep_idx()[..],
        (0..250)
            .map(|r| if r < 120 {
                0
            } else if r < 151 {
                1
            } else {
                2
            })
            .collect::<Vec<_>>()[..]
    );
}

#[test]
fn import_resizes_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let mut o = opts("pusht");
    o.image_size = Some(8);
    let ds = import(&fixture(), &tmp.path().join("ds"), &o).unwrap();
    assert_eq!((ds.image_size(), ds.frame(0).len()), (8, 8 * 8 * 3));
}

/// A synthetic dataset of 3 episodes (250 rows: several 100-row pixel chunks) with two state
/// columns.
fn synthetic(dir: &Path) -> Dataset {
    let spec = DatasetSpec {
        env: "two-room".into(),
        image_size: 8,
        action_dim: 2,
        state_columns: vec![("proprio".into(), 2), ("qpos".into(), 3)],
        policy: "test".into(),
        seed: 3,
        max_episode_steps: 119,
        simulator: "native".into(),
    };
    let mut w = DatasetWriter::create(dir, spec, false).unwrap();
    let mut row = 0usize;
    for len in [120usize, 31, 99] {
        let mut ep = Episode {
            len,
            ..Default::default()
        };
        for t in 0..len {
            ep.pixels
                .extend((0..8 * 8 * 3).map(|i| ((row * 13 + i * 7) % 256) as u8));
            let a = if t + 1 == len {
                [f32::NAN; 2]
            } else {
                [row as f32 * 0.1, -1.5]
            };
            ep.actions.extend(a);
            ep.states
                .extend([row as f32, 2.0, 0.5 * row as f32, -(row as f32), 1e-3]);
            row += 1;
        }
        w.append(&ep).unwrap();
    }
    w.finish().unwrap();
    Dataset::open(dir).unwrap()
}

const COLUMNS: [&str; 8] = [
    "pixels",
    "action",
    "ep_idx",
    "step_idx",
    "ep_offset",
    "ep_len",
    "proprio",
    "qpos",
];

#[test]
fn export_then_import_gives_identical_columns() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = synthetic(&tmp.path().join("orig"));
    let file = tmp.path().join("orig.h5");
    let mut chunks = 0;
    export_h5(&ds, &file, false, &mut |_| chunks += 1).unwrap();
    assert_eq!(chunks, 3);
    assert!(
        export_h5(&ds, &file, false, &mut |_| {})
            .unwrap_err()
            .to_string()
            .contains("already exists")
    );
    let src = H5Source::open(&file).unwrap();
    assert_eq!(src.layout.env.as_deref(), Some("two-room"));
    let back = import(&file, &tmp.path().join("back"), &opts("two-room")).unwrap();
    for c in COLUMNS {
        let a = NpyArray::open(&ds.dir.join(format!("{c}.npy"))).unwrap();
        let b = NpyArray::open(&back.dir.join(format!("{c}.npy"))).unwrap();
        assert_eq!((a.dtype, &a.shape), (b.dtype, &b.shape), "{c}");
        assert!(a.bytes() == b.bytes(), "{c} differs");
    }
    // An import names no fastlewm simulator; everything else but the policy and seed survives.
    assert_eq!(back.meta.simulator, fastlewm_data::IMPORTED);
    let (mut m0, mut m1) = (ds.meta.clone(), back.meta.clone());
    (m0.policy, m1.policy, m0.seed, m1.seed) = (String::new(), String::new(), 0, 0);
    m1.simulator = m0.simulator.clone();
    assert_eq!(m0, m1);
}

#[test]
fn h5py_reads_our_export_when_available() {
    let Some(py) = fastlewm_testkit::reference_python("import h5py, hdf5plugin", "h5py + hdf5plugin") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let ds = synthetic(&tmp.path().join("orig"));
    let file = tmp.path().join("orig.h5");
    export_h5(&ds, &file, false, &mut |_| {}).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/read_swm_h5.py");
    let out = Command::new(&py).arg(script).arg(&file).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let col = |name: &str| lines.iter().find(|l| l["name"] == name).unwrap().clone();
    let pixels = col("pixels");
    assert_eq!(pixels["shape"], serde_json::json!([250, 8, 8, 3]));
    assert_eq!(pixels["chunks"], serde_json::json!([100, 8, 8, 3]));
    assert_eq!(pixels["filters"], serde_json::json!(["32001"]));
    let sum: u64 = (0..250)
        .map(|r| ds.frame(r).iter().map(|v| *v as u64).sum::<u64>())
        .sum();
    assert_eq!(pixels["sum"].as_f64().unwrap() as u64, sum);
    assert_eq!(col("action")["nans"], 6);
    assert_eq!(col("ep_offset")["dtype"], "int64");
    assert_eq!(col("qpos")["shape"], serde_json::json!([250, 3]));
    assert_eq!(lines.last().unwrap()["env"], "two-room");
}

/// Our export of the synthetic dataset, to break in the tests below.
fn exported(tmp: &Path) -> PathBuf {
    let ds = synthetic(&tmp.join("orig"));
    let file = tmp.join("bad.h5");
    export_h5(&ds, &file, false, &mut |_| {}).unwrap();
    file
}

fn import_error(file: &Path, tmp: &Path) -> String {
    let out = tmp.join("out");
    let e = import(file, &out, &opts("two-room")).unwrap_err();
    assert!(!out.exists(), "a failed import left {}", out.display());
    assert!(e.contains(&file.display().to_string()), "{e}");
    e
}

#[test]
fn missing_column_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    h5::File::open_rw(&file).unwrap().unlink("step_idx").unwrap();
    let e = import_error(&file, tmp.path());
    assert!(e.contains("missing column `step_idx`"), "{e}");
}

#[test]
fn wrong_shape_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    {
        let f = h5::File::open_rw(&file).unwrap();
        f.unlink("action").unwrap();
        f.new_dataset::<f32>().shape((249, 2)).create("action").unwrap();
    }
    let e = import_error(&file, tmp.path());
    assert!(
        e.contains("column `action`") && e.contains("[249, 2]") && e.contains("(250, A)"),
        "{e}"
    );
}

#[test]
fn broken_pixel_chunk_is_named_with_its_rows() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    let info = {
        let f = h5::File::open(&file).unwrap();
        f.dataset("pixels").unwrap().chunk_info(1).unwrap()
    };
    // Zero the second chunk's stored (compressed) bytes, Blosc header included.
    let mut bytes = std::fs::read(&file).unwrap();
    bytes[info.addr as usize..(info.addr + info.size) as usize].fill(0);
    std::fs::write(&file, bytes).unwrap();
    let e = import_error(&file, tmp.path());
    assert!(e.contains("column `pixels` rows 100..200"), "{e}");
}

/// libhdf5 crashing inside the reader process (as it does on some corrupt files) is the
/// one-line error of this process, and the import leaves nothing behind.
#[test]
fn reader_crash_is_an_error_and_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    let src = H5Source::open(&file).unwrap();
    let pid = src.reader_pid() as i32;
    assert!(pid > 0 && pid as u32 != std::process::id());
    // SIGABRT, as libhdf5's failed assertions raise it (a SIGSEGV sent by kill is absorbed
    // once by Rust's stack-overflow handler; a real fault is not).
    // SAFETY: signals the reader child of this test.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGABRT) }, 0);
    let out = tmp.path().join("imported");
    let e = src
        .import(&out, &opts("two-room"), &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("the HDF5 library crashed (signal 6: SIGABRT) reading rows 0..100"),
        "{e}"
    );
    assert!(e.starts_with(&file.display().to_string()) && !e.contains('\n'), "{e}");
    assert!(!out.exists());
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "staging left behind: {left:?}");
    drop(src);
    // Reaped: no zombie of the reader stays.
    assert_eq!(unsafe { libc::kill(pid, 0) }, -1);
}

/// Two sources open at once each have their own reader; closing the first does not wait on
/// the second (whose child must not hold the first's pipes).
#[test]
fn readers_of_two_files_are_independent() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    let first = H5Source::open(&file).unwrap();
    let second = H5Source::open(&fixture()).unwrap();
    assert_ne!(first.reader_pid(), second.reader_pid());
    drop(first);
    let ds = second
        .import(&tmp.path().join("b"), &opts("pusht"), &mut |_| {})
        .unwrap();
    assert_eq!(ds.frames, 21);
}

#[test]
fn truncated_file_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let e = import_error(&file, tmp.path());
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn inconsistent_episode_indices_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let file = exported(tmp.path());
    {
        let f = h5::File::open_rw(&file).unwrap();
        let ds = f.dataset("step_idx").unwrap();
        ds.write_slice(&[9i32], ndarray::s![130..131]).unwrap();
    }
    let e = import_error(&file, tmp.path());
    assert!(e.contains("row 130") && e.contains("step_idx"), "{e}");
    // An episode whose rows disagree on its id.
    let file = exported(&tmp.path().join("c"));
    {
        let f = h5::File::open_rw(&file).unwrap();
        f.dataset("ep_idx")
            .unwrap()
            .write_slice(&[0i32], ndarray::s![125..126])
            .unwrap();
    }
    let e = import_error(&file, tmp.path());
    assert!(e.contains("row 125: `ep_idx` 0"), "{e}");
    let file = exported(&tmp.path().join("b"));
    {
        let f = h5::File::open_rw(&file).unwrap();
        let ds = f.dataset("ep_len").unwrap();
        ds.write_slice(&[30i32], ndarray::s![1..2]).unwrap();
    }
    let e = import_error(&file, tmp.path());
    assert!(e.contains("episode 2") && e.contains("ep_offset"), "{e}");
}
