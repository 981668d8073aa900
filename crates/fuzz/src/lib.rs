//! Mutation fuzzing of the readers that take files from users (issue 21 item 12).
//!
//! Each [`Target`] feeds bytes to one reader as a user's file would reach it, from a corpus of
//! valid files (committed fixtures and a freshly collected dataset); the mutator flips bits,
//! writes boundary integers, truncates, repeats and splices chunks. A reader may answer any
//! input with an error; a panic is a finding. Findings are kept under
//! `crates/fuzz/regressions/<target>/` and replayed by `cargo test`.
//!
//! Why not `cargo fuzz`: it needs a nightly toolchain (sanitizer coverage), and this project
//! builds on stable only; the mutation loop here is coverage-blind, so it finds less per hour,
//! but it runs everywhere in bounded time (`fastlewm-fuzz --seconds N`).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use fastlewm_data::npy::{DType, NpyArray};

/// One reader under test.
pub struct Target {
    pub name: &'static str,
    /// The file name the reader sees (some readers go by extension or place).
    file: &'static str,
    /// Valid inputs to mutate.
    seeds: fn(&Path) -> Vec<Vec<u8>>,
    /// Reads `path` (the mutated file, inside `dir`); errors are fine, panics are findings.
    read: fn(dir: &Path, path: &Path),
    /// A directory whose files the workspace starts with (the rest of a dataset around a
    /// mutated `meta.json`), or None.
    context: Option<fn(&Path) -> PathBuf>,
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn fixture(rel: &str) -> Vec<u8> {
    std::fs::read(root().join("crates/interop/tests/fixtures").join(rel)).unwrap_or_default()
}

/// A tiny collected dataset (in `scratch`) whose files seed the dataset targets.
fn tiny_dataset(scratch: &Path) -> PathBuf {
    let out = scratch.join("seed-dataset");
    if !out.join("meta.json").exists() {
        let cfg = fastlewm_data::CollectConfig {
            env: "two-room".into(),
            policy: "expert".into(),
            episodes: 2,
            image_size: 8,
            seed: 0,
            max_steps: Some(30),
            full_length: false,
            out: out.clone(),
            overwrite: false,
        };
        fastlewm_data::collect(&cfg, |_, _| {}).expect("seed dataset");
    }
    out
}

fn read_npy(_: &Path, path: &Path) {
    if let Ok(a) = NpyArray::open(path) {
        // Touch every element through the accessor of its dtype.
        let n = match a.dtype {
            DType::U8 => a.as_u8().len(),
            DType::F32 => a.as_f32().iter().filter(|v| v.is_finite()).count(),
            DType::I32 => a.as_i32().len(),
            DType::I64 => a.as_i64().len(),
        };
        std::hint::black_box(n);
    }
}

fn read_meta(dir: &Path, _: &Path) {
    if let Ok(m) = fastlewm_data::Meta::read(dir) {
        let _ = m.validate();
    }
    // With the dataset's columns beside it: the shape and episode checks of `open`.
    let _ = fastlewm_data::Dataset::open(dir);
}

fn read_run_config(dir: &Path, _: &Path) {
    if let Ok(cfg) = fastlewm_train::RunDir::new(dir).read_config() {
        let _ = cfg.train.validate();
    }
}

fn read_torch(_: &Path, path: &Path) {
    let _ = fastlewm_interop::torch_pt::read_pt(path);
}

fn read_safetensors(_: &Path, path: &Path) {
    let _ = fastlewm_interop::tensors::read_safetensors(path);
}

#[cfg(feature = "hdf5")]
fn read_h5(dir: &Path, path: &Path) {
    if let Ok(src) = fastlewm_interop::h5::H5Source::open(path) {
        let opts = fastlewm_interop::h5::ImportOptions {
            env: "two-room".into(),
            image_size: None,
            force: true,
        };
        let _ = src.import(&dir.join("imported"), &opts, &mut |_| {});
    }
}

/// Every target.
pub const TARGETS: &[Target] = &[
    #[cfg(feature = "hdf5")]
    Target {
        name: "hdf5",
        file: "data.h5",
        seeds: |_| vec![fixture("swm_small.h5")],
        read: read_h5,
        context: None,
    },
    Target {
        name: "npy",
        file: "x.npy",
        seeds: |scratch| {
            let ds = tiny_dataset(scratch);
            ["action.npy", "pixels.npy", "ep_offset.npy", "ep_len.npy", "proprio.npy"]
                .iter()
                .filter_map(|f| std::fs::read(ds.join(f)).ok())
                .collect()
        },
        read: read_npy,
        context: None,
    },
    Target {
        name: "meta",
        file: "meta.json",
        seeds: |scratch| vec![std::fs::read(tiny_dataset(scratch).join("meta.json")).unwrap()],
        read: read_meta,
        context: Some(tiny_dataset),
    },
    Target {
        name: "run-config",
        file: "config.json",
        seeds: |_| {
            vec![
                fixture("torch_reference/lewm/config.json"),
                fixture("torch_reference/fast-lewm/config.json"),
            ]
        },
        read: read_run_config,
        context: None,
    },
    Target {
        name: "torch",
        file: "weights.pt",
        seeds: |_| {
            vec![
                fixture("lewm_small/weights.pt"),
                fixture("release_small/Fast-lewm_weights.ckpt"),
            ]
        },
        read: read_torch,
        context: None,
    },
    Target {
        name: "safetensors",
        file: "model.safetensors",
        seeds: |_| vec![fixture("torch_reference/lewm/model.safetensors")],
        read: read_safetensors,
        context: None,
    },
];

pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}

/// xorshift64*: deterministic from the seed, no dependency.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

/// Boundary values that readers get wrong: as little-endian integers or as JSON-ish text.
const WORDS: [u64; 8] = [
    0,
    1,
    0x7f,
    0xff,
    0x7fff_ffff,
    0xffff_ffff,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
];
const TEXTS: [&str; 10] = [
    "0",
    "-1",
    "1e308",
    "NaN",
    "18446744073709551616",
    "\"\"",
    "null",
    "[]",
    "{}",
    "99999999999",
];

/// One to four random mutations of `input`.
pub fn mutate(input: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            b.push(rng.next_u64() as u8);
            continue;
        }
        let at = rng.below(b.len());
        match rng.below(8) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => b[at] = rng.next_u64() as u8,
            2 => {
                let w = WORDS[rng.below(WORDS.len())].to_le_bytes();
                let n = [1, 2, 4, 8][rng.below(4)].min(b.len() - at);
                b[at..at + n].copy_from_slice(&w[..n]);
            }
            3 => b.truncate(at),
            4 => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                b.drain(at..end);
            }
            5 => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                let chunk = b[at..end].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, chunk);
            }
            6 => {
                // Replace the number (or word) at `at` by a boundary text.
                let is_tok = |c: u8| c.is_ascii_alphanumeric() || c == b'.' || c == b'-';
                let (mut s, mut e) = (at, at);
                while s > 0 && is_tok(b[s - 1]) {
                    s -= 1;
                }
                while e < b.len() && is_tok(b[e]) {
                    e += 1;
                }
                let t = TEXTS[rng.below(TEXTS.len())].as_bytes();
                b.splice(s..e, t.iter().copied());
            }
            _ => {
                let n = 1 + rng.below(16);
                let junk: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                b.splice(at..at, junk);
            }
        }
    }
    b
}

/// The scratch directory a target's inputs are written into: for the dataset targets a copy of
/// the seed dataset, so the mutated file sits among valid columns.
fn workspace(t: &Target, scratch: &Path) -> PathBuf {
    let dir = scratch.join(format!("work-{}", t.name));
    let fresh = !dir.exists();
    std::fs::create_dir_all(&dir).unwrap();
    if let (true, Some(context)) = (fresh, t.context) {
        for e in std::fs::read_dir(context(scratch)).unwrap().flatten() {
            std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
        }
    }
    dir
}

/// Feeds `input` to `t`; Some(message) if the reader panicked.
pub fn run_one(t: &Target, scratch: &Path, input: &[u8]) -> Option<String> {
    let dir = workspace(t, scratch);
    let path = dir.join(t.file);
    std::fs::write(&path, input).unwrap();
    let r = catch_unwind(AssertUnwindSafe(|| (t.read)(&dir, &path)));
    r.err().map(|p| {
        p.downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "panic".into())
    })
}

/// What a bounded run found.
pub struct Report {
    pub executions: u64,
    /// (input, panic message)
    pub crashes: Vec<(Vec<u8>, String)>,
}

/// Mutates `t`'s seeds from `seed` until `budget` runs out (`iterations` or `time`).
pub fn fuzz(t: &Target, scratch: &Path, seed: u64, iterations: Option<u64>, time: Option<Duration>) -> Report {
    let seeds: Vec<Vec<u8>> = (t.seeds)(scratch).into_iter().filter(|s| !s.is_empty()).collect();
    assert!(!seeds.is_empty(), "{}: no seed inputs", t.name);
    let mut rng = Rng::new(seed);
    let t0 = Instant::now();
    let mut report = Report {
        executions: 0,
        crashes: Vec::new(),
    };
    // Panics are expected findings here: keep their messages off stderr.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    loop {
        if iterations.is_some_and(|n| report.executions >= n) || time.is_some_and(|d| t0.elapsed() >= d) {
            break;
        }
        let input = mutate(&seeds[rng.below(seeds.len())], &mut rng);
        if let Some(msg) = run_one(t, scratch, &input) {
            report.crashes.push((input, msg));
        }
        report.executions += 1;
    }
    std::panic::set_hook(hook);
    report
}

/// Where `t`'s kept findings live.
pub fn regressions_dir(t: &Target) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions").join(t.name)
}
