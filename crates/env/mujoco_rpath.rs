/// Adds the MuJoCo library directory mujoco-rs linked (`MUJOCO_DYNAMIC_LINK_DIR`) to the
/// package's binaries' run-time search path, when the package is built with `mujoco`. Shared
/// by the build scripts of crates/env and crates/cli (`include!`).
fn mujoco_rpath() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
