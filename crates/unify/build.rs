//! Present so that the `[build-dependencies]` (syn with `visit-mut`) take part in the host
//! crates' feature unification; it does nothing.

fn main() {}
