//! Library errors: one line each, naming the file and the problem.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum InteropError {
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error(transparent)]
    Data(#[from] fastlewm_data::DataError),
    #[error(transparent)]
    Model(#[from] fastlewm_model::ModelError),
    #[error(transparent)]
    Train(#[from] fastlewm_train::TrainError),
}

impl InteropError {
    pub fn file(path: &Path, message: impl std::fmt::Display) -> Self {
        InteropError::File {
            path: path.to_path_buf(),
            message: message.to_string(),
        }
    }
}
