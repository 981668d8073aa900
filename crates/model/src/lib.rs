//! World models (filled by the model issue).
