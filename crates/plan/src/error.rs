/// Planning and evaluation errors.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{0}")]
    Unsupported(String),
    #[error(transparent)]
    Data(#[from] fastlewm_data::DataError),
    #[error("{0}")]
    Env(#[from] fastlewm_env::EnvError),
    #[error("{0}")]
    Mismatch(String),
    #[error(transparent)]
    Infer(#[from] fastlewm_infer::InferError),
}
