//! No code: this crate exists for its `Cargo.toml`, which enables one feature set of the
//! dependencies shared by the CLI and the Python wheel (see there), so both builds reuse the
//! same compiled burn.
