//! With the `mujoco` feature: the `fastlewm` binary finds libmujoco.so where it was linked
//! against it (scripts/mujoco-setup's cache), without LD_LIBRARY_PATH.

include!("../env/mujoco_rpath.rs");

fn main() {
    mujoco_rpath();
}
