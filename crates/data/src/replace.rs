//! What `--force` may replace: only an output fastlewm wrote (recognised by its metadata) or an
//! empty directory, never a directory of other files; and no output inside an input.

use std::path::{Path, PathBuf};

use crate::DataError;

/// The kinds of directory fastlewm writes, each recognised by the file it always holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A dataset: `meta.json` readable as ours.
    Dataset,
    /// A run: `config.json` with fastlewm's run fields (`format_version`, `model`, `train`).
    Run,
    /// An `export-lewm` directory: nothing but the files it writes.
    Export(&'static [&'static str]),
}

impl Output {
    fn name(self) -> &'static str {
        match self {
            Output::Dataset => "a fastlewm dataset (no readable meta.json)",
            Output::Run => "a fastlewm run (no config.json with a run's fields)",
            Output::Export(_) => "an export-lewm directory (it holds other files)",
        }
    }

    fn recognises(self, dir: &Path) -> bool {
        match self {
            Output::Dataset => crate::meta::Meta::read(dir).is_ok(),
            Output::Run => std::fs::read_to_string(dir.join("config.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .is_some_and(|v| ["format_version", "model", "train"].iter().all(|k| v.get(k).is_some())),
            Output::Export(files) => entries(dir).is_ok_and(|names| names.iter().all(|n| files.contains(&n.as_str()))),
        }
    }
}

/// The entry names of `dir`, sorted.
fn entries(dir: &Path) -> std::io::Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect::<Result<_, _>>()?;
    names.sort();
    Ok(names)
}

/// Whether `out` may be replaced by a new output of kind `kind`: it does not exist, is an
/// empty directory, or is an output of that kind. Otherwise the error lists what a
/// replacement would delete. `force` false refuses any existing `out`.
pub fn check_replaceable(out: &Path, kind: Output, force: bool) -> Result<(), DataError> {
    if !out.exists() {
        return Ok(());
    }
    if !force {
        return Err(DataError::new(out, "already exists (pass --force to replace it)"));
    }
    if !out.is_dir() {
        return Err(DataError::new(
            out,
            format!(
                "is a file, not {}: --force replaces only what fastlewm wrote",
                kind.name()
            ),
        ));
    }
    let names = entries(out).map_err(|e| DataError::io(out, e))?;
    if names.is_empty() || kind.recognises(out) {
        return Ok(());
    }
    let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
    let more = names.len().saturating_sub(shown.len());
    Err(DataError::new(
        out,
        format!(
            "not {}: --force would delete {}{}; move them away or choose another output",
            kind.name(),
            shown.join(", "),
            if more > 0 {
                format!(" and {more} more")
            } else {
                String::new()
            }
        ),
    ))
}

/// The absolute, symlink-free form of `p`, as far as it exists (a missing tail kept as is).
fn resolved(p: &Path) -> PathBuf {
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(p)
    };
    let mut head = abs.clone();
    let mut tail = Vec::new();
    while !head.exists() {
        match (head.file_name().map(|n| n.to_os_string()), head.parent()) {
            (Some(n), Some(parent)) => {
                tail.push(n);
                head = parent.to_path_buf();
            }
            _ => return abs,
        }
    }
    let mut out = head.canonicalize().unwrap_or(head);
    out.extend(tail.iter().rev());
    out
}

/// Refuses an output path that is, or lies inside, one of the `inputs` (a dataset or run
/// directory the command reads): writing there would overwrite what it reads.
pub fn check_outside(out: &Path, inputs: &[&Path]) -> Result<(), DataError> {
    let o = resolved(out);
    for input in inputs {
        let i = resolved(input);
        if o.starts_with(&i) {
            return Err(DataError::new(
                out,
                format!("lies inside the input {}: choose an output outside it", input.display()),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_replaces_only_what_fastlewm_wrote() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path().join("d");
        assert!(check_replaceable(&d, Output::Dataset, false).is_ok());
        std::fs::create_dir(&d).unwrap();
        assert!(check_replaceable(&d, Output::Dataset, true).is_ok(), "empty");
        let e = check_replaceable(&d, Output::Dataset, false).unwrap_err().to_string();
        assert!(e.contains("pass --force"), "{e}");
        for i in 0..7 {
            std::fs::write(d.join(format!("thesis-{i}.tex")), "precious").unwrap();
        }
        let e = check_replaceable(&d, Output::Dataset, true).unwrap_err().to_string();
        assert!(e.contains("not a fastlewm dataset"), "{e}");
        assert!(
            e.contains("thesis-0.tex, thesis-1.tex") && e.contains("and 2 more"),
            "{e}"
        );
        let e = check_replaceable(&d, Output::Run, true).unwrap_err().to_string();
        assert!(e.contains("not a fastlewm run"), "{e}");
        std::fs::write(
            d.join("config.json"),
            r#"{"format_version": 1, "model": {}, "train": {}}"#,
        )
        .unwrap();
        assert!(check_replaceable(&d, Output::Run, true).is_ok());
        const FILES: [&str; 2] = ["weights.pt", "config.json"];
        assert!(check_replaceable(&d, Output::Export(&FILES), true).is_err());
        let x = tmp.path().join("x");
        std::fs::create_dir(&x).unwrap();
        std::fs::write(x.join("weights.pt"), "").unwrap();
        assert!(check_replaceable(&x, Output::Export(&FILES), true).is_ok());
        let f = tmp.path().join("f");
        std::fs::write(&f, "").unwrap();
        assert!(
            check_replaceable(&f, Output::Run, true)
                .unwrap_err()
                .to_string()
                .contains("is a file")
        );
    }

    #[test]
    fn outputs_inside_inputs_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let ds = tmp.path().join("ds");
        std::fs::create_dir(&ds).unwrap();
        let e = check_outside(&ds.join("meta.json"), &[&ds]).unwrap_err().to_string();
        assert!(e.contains("lies inside the input"), "{e}");
        assert!(check_outside(&ds.join("new/deeper/x.json"), &[&ds]).is_err());
        assert!(check_outside(&ds, &[&ds]).is_err());
        assert!(check_outside(&tmp.path().join("ds2/x.json"), &[&ds]).is_ok());
        // The same directory spelled another way.
        let dotted = tmp.path().join("ds/../ds/meta.json");
        assert!(check_outside(&dotted, &[&ds]).is_err());
    }
}
