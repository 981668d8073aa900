//! What can go wrong when building the engine or calling it with bad shapes.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum EngineError {
    /// A weight tensor could not be read as f32 (wrong dtype or layout).
    #[error("weight {name}: {message}")]
    Weight { name: String, message: String },
    /// An input of the wrong size.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        what: &'static str,
        expected: String,
        got: String,
    },
    /// A requested mode this CPU or OS cannot run.
    #[error("unsupported here: {0}")]
    Unsupported(&'static str),
    /// The burn model could not be placed on the chosen device.
    #[error("{0}")]
    Model(String),
}

impl From<EngineError> for fastlewm_infer::InferError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Shape { .. } => fastlewm_infer::InferError::Shape(e.to_string()),
            other => fastlewm_infer::InferError::Model(other.to_string()),
        }
    }
}
