use std::path::{Path, PathBuf};

/// A dataset problem, always tied to the file it concerns, so a CLI can print one line.
#[derive(Debug, thiserror::Error)]
#[error("{}: {msg}", path.display())]
pub struct DataError {
    pub path: PathBuf,
    pub msg: String,
}

impl DataError {
    pub fn new(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        DataError {
            path: path.as_ref().to_path_buf(),
            msg: msg.into(),
        }
    }

    pub fn io(path: impl AsRef<Path>, err: std::io::Error) -> Self {
        Self::new(path, err.to_string())
    }
}
