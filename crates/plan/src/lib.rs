//! Planning (filled by the planning issue).
