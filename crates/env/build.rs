//! With the `mujoco` feature: the test and example binaries find libmujoco.so where they were
//! linked against it (scripts/mujoco-setup's cache), without LD_LIBRARY_PATH.

include!("mujoco_rpath.rs");

fn main() {
    mujoco_rpath();
}
