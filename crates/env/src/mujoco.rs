//! The originals' own physics (feature `mujoco`, docs/mujoco.md): MuJoCo 3.17.0 through
//! mujoco-rs, stepping the scenes the original packages compile, exported once by
//! `scripts/mujoco-scenes` (never hand-copied) into `.cache/mujoco/scenes/`.

pub mod cube;
pub mod cube_oracle;
pub mod diff_ik;
pub mod lie;
pub mod reacher;
pub mod render;

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::MjModel;

use crate::{Env, EnvError, Policy};

/// The MuJoCo twin of a registry env (`cube`, `reacher`), with the scenes from [`scenes_dir`].
pub fn make_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "cube" => Ok(Box::new(cube::CubeMj::new()?)),
        "reacher" => Ok(Box::new(reacher::ReacherMj::new()?)),
        other => Err(EnvError::Simulator(format!(
            "{other} has no MuJoCo scene (only {})",
            crate::MUJOCO_ENVS.join(", ")
        ))),
    }
}

/// The MuJoCo twin's own version of a data policy, where its state layout needs one.
pub fn make_policy(env: &str, policy: &str, seed: u64) -> Option<Box<dyn Policy>> {
    match (env, policy) {
        ("cube", "oracle") => Some(Box::new(cube_oracle::CubeMjOracle::new(seed))),
        ("cube", "oracle-swm") => Some(Box::new(cube_oracle::CubeMjOracle::swm(seed))),
        _ => None,
    }
}

/// The MuJoCo release mujoco-rs 7.0.0 binds; datasets record it beside the simulator's name.
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Where the exported scenes are read from: `FASTLEWM_MUJOCO_SCENES`, else this checkout's
/// `.cache/mujoco/scenes` (where `scripts/mujoco-scenes` writes them).
pub fn scenes_dir() -> PathBuf {
    match std::env::var_os("FASTLEWM_MUJOCO_SCENES") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.cache/mujoco/scenes"),
    }
}

/// The MuJoCo library this process loaded, refused unless it is the one the scenes were
/// compiled by (an MJB file is only valid for the version that wrote it).
pub fn check_library() -> Result<(), EnvError> {
    let loaded = mujoco_rs::mujoco_version();
    if loaded != MUJOCO_VERSION {
        return Err(EnvError::Scene {
            path: "libmujoco.so".into(),
            reason: format!(
                "MuJoCo {loaded} is loaded, fastlewm's scenes need {MUJOCO_VERSION} (scripts/mujoco-setup)"
            ),
        });
    }
    Ok(())
}

/// MuJoCo's messages to the console only: by default it also appends them to
/// `MUJOCO_LOG.TXT` in the working directory, a file fastlewm would leave behind.
fn console_only_log() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let config = mujoco_rs::wrappers::mj_logging::log_config().with_logto_file(false);
        // SAFETY: runs once, before this process's first scene load (every MuJoCo use in
        // fastlewm starts from `load_scene`), so no other thread is inside MuJoCo.
        unsafe { mujoco_rs::wrappers::mj_logging::set_log_config(config) };
    });
}

/// Loads the compiled scene `name` from `dir` (`<dir>/<name>.mjb`).
pub fn load_scene(dir: &Path, name: &str) -> Result<MjModel, EnvError> {
    check_library()?;
    console_only_log();
    let path = dir.join(format!("{name}.mjb"));
    if !path.is_file() {
        return Err(EnvError::Scene {
            path: path.display().to_string(),
            reason: "missing; run `bash scripts/mujoco-scenes` (exports the originals' scenes)".into(),
        });
    }
    MjModel::from_mjb(&path).map_err(|e| EnvError::Scene {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}
