use std::path::{Path, PathBuf};

/// Training errors; each names the file or input it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{}: {msg}", path.display())]
    File { path: PathBuf, msg: String },
    #[error(transparent)]
    Data(#[from] fastlewm_data::DataError),
    #[error(transparent)]
    Model(#[from] fastlewm_model::ModelError),
    #[error("{0}")]
    Invalid(String),
    #[error("non-finite loss ({value}) at step {step}; the last good checkpoint ({checkpoint}) is intact")]
    NonFinite { step: u64, value: f32, checkpoint: String },
}

impl TrainError {
    pub fn file(path: &Path, msg: impl ToString) -> Self {
        TrainError::File {
            path: path.to_path_buf(),
            msg: msg.to_string(),
        }
    }
}
