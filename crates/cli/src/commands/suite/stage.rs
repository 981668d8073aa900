//! Resumable stages: a stage is finished when its marker exists, records the same spec and
//! input fingerprint as now, and its outputs still hash to what the marker recorded. A second
//! invocation therefore skips finished work, redoes a stage whose output was damaged or
//! deleted, and redoes everything downstream of a stage that changed (its inputs' hashes
//! differ).

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// One unit of suite work and what decides whether it is done.
pub struct Stage {
    /// Shown to the user, e.g. "train pusht fast-lewm".
    pub name: String,
    /// Removed before the stage runs (its file or directory), so no stale output survives.
    pub root: PathBuf,
    /// Files (or directories, hashed recursively) the stage produces.
    pub outputs: Vec<PathBuf>,
    /// Files the stage reads that come from earlier stages.
    pub inputs: Vec<PathBuf>,
    /// Everything else the result depends on (sizes, seeds), as text.
    pub spec: String,
    /// Relative cost, for the overall ETA.
    pub weight: f64,
    /// Whether a stage an earlier invocation started (same spec and inputs) but did not finish
    /// keeps its root for the work to continue (training resumes from its checkpoint).
    pub resumable: bool,
}

/// What a started, unfinished stage records, so a resumable stage continues only its own work.
#[derive(Serialize, Deserialize, PartialEq, Debug)]
struct Started {
    spec: String,
    inputs: u64,
}

/// What a marker records.
#[derive(Serialize, Deserialize, PartialEq, Debug)]
pub struct Marker {
    pub name: String,
    pub spec: String,
    pub inputs: u64,
    pub outputs: Vec<(String, u64, u64)>,
    pub seconds: f64,
    /// The load average (1 / 5 / 15 min) when it finished; absent in older markers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<[f64; 3]>,
}

/// FNV-1a over 8-byte words (with the length folded in): stable across Rust versions and
/// machines, and fast enough to re-check a few GB of datasets on every invocation.
fn hash_file(path: &Path, h: &mut u64) -> std::io::Result<u64> {
    let mut f = std::fs::File::open(path)?;
    let mut buf = vec![0u8; 1 << 20];
    let mut len = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        len += n as u64;
        let mut chunks = buf[..n].chunks_exact(8);
        for c in &mut chunks {
            *h = (*h ^ u64::from_le_bytes(c.try_into().expect("8 bytes"))).wrapping_mul(0x100_0000_01b3);
        }
        for &b in chunks.remainder() {
            *h = (*h ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    *h = (*h ^ len).wrapping_mul(0x100_0000_01b3);
    Ok(len)
}

/// Every file under `path` (itself if a file), sorted, so directory hashes are deterministic.
fn files_under(path: &Path) -> std::io::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut out = Vec::new();
    let mut entries: Vec<_> = std::fs::read_dir(path)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        out.extend(files_under(&e.path())?);
    }
    Ok(out)
}

/// (path, bytes, hash) of every output, or None if one is missing or unreadable.
fn fingerprint(paths: &[PathBuf]) -> Option<Vec<(String, u64, u64)>> {
    let mut out = Vec::new();
    for p in paths {
        for f in files_under(p).ok()? {
            let mut h = 0xcbf2_9ce4_8422_2325;
            let len = hash_file(&f, &mut h).ok()?;
            out.push((f.display().to_string(), len, h));
        }
    }
    Some(out)
}

fn inputs_hash(paths: &[PathBuf]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for p in paths {
        for (name, len, fh) in fingerprint(std::slice::from_ref(p)).unwrap_or_default() {
            for v in [len, fh] {
                h = (h ^ v).wrapping_mul(0x100_0000_01b3);
            }
            for b in name.bytes() {
                h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
            }
        }
    }
    h
}

/// Where the markers live: one JSON file per stage.
pub struct Ledger {
    pub dir: PathBuf,
}

impl Ledger {
    fn marker_path(&self, st: &Stage) -> PathBuf {
        let key: String = st
            .name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' })
            .collect();
        self.dir.join(format!("{key}.json"))
    }

    fn started_path(&self, st: &Stage) -> PathBuf {
        self.marker_path(st).with_extension("started")
    }

    /// The marker of a finished, intact stage; None means the stage must run.
    pub fn finished(&self, st: &Stage) -> Option<Marker> {
        let text = std::fs::read_to_string(self.marker_path(st)).ok()?;
        let m: Marker = serde_json::from_str(&text).ok()?;
        let intact = m.spec == st.spec && m.inputs == inputs_hash(&st.inputs) && fingerprint(&st.outputs)? == m.outputs;
        intact.then_some(m)
    }

    /// Runs `work` unless the stage is finished; returns (seconds, whether it ran).
    pub fn run(&self, st: &Stage, work: impl FnOnce() -> anyhow::Result<()>) -> anyhow::Result<(f64, bool)> {
        if let Some(m) = self.finished(st) {
            return Ok((m.seconds, false));
        }
        let marker = self.marker_path(st);
        let _ = std::fs::remove_file(&marker);
        let inputs = inputs_hash(&st.inputs);
        let started = Started {
            spec: st.spec.clone(),
            inputs,
        };
        let started_path = self.started_path(st);
        let continues = st.resumable
            && std::fs::read_to_string(&started_path)
                .ok()
                .and_then(|t| serde_json::from_str::<Started>(&t).ok())
                .is_some_and(|s| s == started);
        if !continues {
            if st.root.is_dir() {
                std::fs::remove_dir_all(&st.root).map_err(|e| anyhow::anyhow!("{}: {e}", st.root.display()))?;
            } else if st.root.exists() {
                std::fs::remove_file(&st.root).map_err(|e| anyhow::anyhow!("{}: {e}", st.root.display()))?;
            }
        }
        std::fs::create_dir_all(&self.dir).map_err(|e| anyhow::anyhow!("{}: {e}", self.dir.display()))?;
        if st.resumable {
            crate::commands::eval::write_json(&started_path, &started)?;
        }
        let t0 = std::time::Instant::now();
        work()?;
        let seconds = t0.elapsed().as_secs_f64();
        let outputs = fingerprint(&st.outputs)
            .ok_or_else(|| anyhow::anyhow!("stage '{}' finished without writing all of {:?}", st.name, st.outputs))?;
        let m = Marker {
            name: st.name.clone(),
            spec: st.spec.clone(),
            inputs,
            outputs,
            seconds,
            load: super::report::load_average(),
        };
        crate::commands::eval::write_json(&marker, &m)?;
        let _ = std::fs::remove_file(&started_path);
        Ok((seconds, true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    fn stage(dir: &Path, spec: &str) -> Stage {
        Stage {
            name: "make out".into(),
            root: dir.join("out"),
            outputs: vec![dir.join("out")],
            inputs: vec![dir.join("in.txt")],
            spec: spec.into(),
            weight: 1.0,
            resumable: false,
        }
    }

    fn work(dir: &Path, runs: &Cell<usize>) -> anyhow::Result<()> {
        runs.set(runs.get() + 1);
        std::fs::create_dir_all(dir.join("out"))?;
        std::fs::write(dir.join("out/a.json"), "{\"v\": 1}")?;
        Ok(())
    }

    #[test]
    fn finished_stages_are_skipped_and_damaged_ones_redone() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(dir.join("in.txt"), "input v1").unwrap();
        let ledger = Ledger {
            dir: dir.join("stages"),
        };
        let runs = Cell::new(0);
        let st = stage(dir, "steps=3");
        assert!(ledger.run(&st, || work(dir, &runs)).unwrap().1);
        assert!(
            !ledger.run(&st, || work(dir, &runs)).unwrap().1,
            "finished stage redone"
        );
        assert_eq!(runs.get(), 1);

        // A damaged output (same length, one byte changed) is noticed and redone.
        std::fs::write(dir.join("out/a.json"), "{\"v\": 2}").unwrap();
        assert!(ledger.run(&st, || work(dir, &runs)).unwrap().1);
        assert_eq!(runs.get(), 2);
        // So is a deleted one.
        std::fs::remove_file(dir.join("out/a.json")).unwrap();
        assert!(ledger.run(&st, || work(dir, &runs)).unwrap().1);
        // A changed input (an upstream stage was redone) or a changed spec redoes the stage.
        std::fs::write(dir.join("in.txt"), "input v2").unwrap();
        assert!(ledger.run(&st, || work(dir, &runs)).unwrap().1);
        assert!(ledger.run(&stage(dir, "steps=4"), || work(dir, &runs)).unwrap().1);
        assert_eq!(runs.get(), 5);
        assert!(!ledger.run(&stage(dir, "steps=4"), || work(dir, &runs)).unwrap().1);
    }

    #[test]
    fn a_failed_stage_leaves_no_marker() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let ledger = Ledger {
            dir: dir.join("stages"),
        };
        let st = stage(dir, "s");
        assert!(ledger.run(&st, || anyhow::bail!("boom")).is_err());
        assert!(ledger.finished(&st).is_none());
        // Outputs missing after "success" is an error, not a marker.
        assert!(ledger.run(&st, || Ok(())).is_err());
        assert!(ledger.finished(&st).is_none());
    }

    #[test]
    fn a_resumable_stage_keeps_its_partial_work_only_for_the_same_spec() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(dir.join("in.txt"), "input").unwrap();
        let ledger = Ledger {
            dir: dir.join("stages"),
        };
        let st = Stage {
            resumable: true,
            ..stage(dir, "steps=3")
        };
        // An invocation killed halfway: part of the output written, no marker.
        let killed = ledger.run(&st, || {
            std::fs::create_dir_all(dir.join("out"))?;
            std::fs::write(dir.join("out/part"), "half")?;
            anyhow::bail!("killed")
        });
        assert!(killed.is_err());
        // The next invocation finds the part and continues from it.
        let ran = ledger.run(&st, || {
            assert!(dir.join("out/part").exists(), "partial work removed");
            std::fs::write(dir.join("out/a.json"), "{}")?;
            Ok(())
        });
        assert!(ran.unwrap().1);
        assert!(ledger.finished(&st).is_some());
        assert!(!ledger.started_path(&st).exists());
        // A stage killed under another spec starts over: nothing of the other run survives.
        let other = Stage {
            resumable: true,
            ..stage(dir, "steps=4")
        };
        let _ = ledger.run(&other, || {
            std::fs::create_dir_all(dir.join("out"))?;
            std::fs::write(dir.join("out/part4"), "x")?;
            anyhow::bail!("killed")
        });
        let next = Stage {
            resumable: true,
            ..stage(dir, "steps=5")
        };
        ledger
            .run(&next, || {
                assert!(!dir.join("out/part4").exists(), "another spec's partial work kept");
                std::fs::create_dir_all(dir.join("out"))?;
                std::fs::write(dir.join("out/a.json"), "{}")?;
                Ok(())
            })
            .unwrap();
    }
}
