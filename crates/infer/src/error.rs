/// A request the model cannot serve: inputs whose shapes do not fit the model, or a failure
/// inside the model's own forward. Its text is the one-line message a user sees.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    #[error("{0}")]
    Shape(String),
    #[error("{0}")]
    Model(String),
}

impl InferError {
    /// A shape mismatch, with its message.
    pub fn shape(msg: impl Into<String>) -> Self {
        InferError::Shape(msg.into())
    }
}
