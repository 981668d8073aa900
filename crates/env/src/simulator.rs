//! Which physics runs an environment: fastlewm's own simulators, or (feature `mujoco`) the
//! originals' MuJoCo scenes for Cube and Reacher (docs/mujoco.md).
//!
//! A build with the feature uses MuJoCo for both by default, since that is what the paper ran;
//! `FASTLEWM_SIMULATOR=native|mujoco` chooses for the whole process. Every dataset records the
//! simulator that produced it, and evaluation refuses a dataset from another one.

use crate::EnvError;

/// The process-wide choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simulator {
    /// fastlewm's own physics: closed forms, pymunk-faithful 2-D, the rapier3d Cube stand-in.
    Native,
    /// MuJoCo 3.17.0 stepping the originals' scenes (Cube and Reacher; the others have none).
    Mujoco,
}

/// The name datasets record for native physics.
pub const NATIVE: &str = "native";
/// The name datasets record for MuJoCo physics (with its version: scenes are version-bound).
pub const MUJOCO: &str = "mujoco-3.17.0";
/// The environments that have an original MuJoCo scene.
pub const MUJOCO_ENVS: &[&str] = &["cube", "reacher"];

impl Simulator {
    /// `FASTLEWM_SIMULATOR`, else MuJoCo where this build has it, else native.
    pub fn requested() -> Result<Simulator, EnvError> {
        match std::env::var("FASTLEWM_SIMULATOR") {
            Err(_) => Ok(if cfg!(feature = "mujoco") {
                Simulator::Mujoco
            } else {
                Simulator::Native
            }),
            Ok(v) => Simulator::parse(&v),
        }
    }

    /// Parses `native` or `mujoco`; `mujoco` in a build without the feature is refused.
    pub fn parse(v: &str) -> Result<Simulator, EnvError> {
        match v {
            "native" => Ok(Simulator::Native),
            "mujoco" if cfg!(feature = "mujoco") => Ok(Simulator::Mujoco),
            "mujoco" => Err(EnvError::Simulator(
                "FASTLEWM_SIMULATOR=mujoco, but this fastlewm was built without the `mujoco` feature (docs/mujoco.md)"
                    .into(),
            )),
            other => Err(EnvError::Simulator(format!(
                "FASTLEWM_SIMULATOR={other}: expected native or mujoco"
            ))),
        }
    }

    /// The simulator `env` runs on under this choice: MuJoCo only where a scene exists.
    pub fn for_env(self, env: &str) -> Simulator {
        if self == Simulator::Mujoco && MUJOCO_ENVS.contains(&env) {
            Simulator::Mujoco
        } else {
            Simulator::Native
        }
    }

    /// The name datasets record.
    pub fn id(self) -> &'static str {
        match self {
            Simulator::Native => NATIVE,
            Simulator::Mujoco => MUJOCO,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_and_apply_only_where_a_scene_exists() {
        assert_eq!(Simulator::parse("native").unwrap(), Simulator::Native);
        let err = Simulator::parse("bullet").unwrap_err().to_string();
        assert!(
            err.contains("FASTLEWM_SIMULATOR=bullet") && err.contains("native or mujoco"),
            "{err}"
        );
        assert_eq!(Simulator::parse("mujoco").is_ok(), cfg!(feature = "mujoco"));
        assert_eq!(Simulator::Mujoco.for_env("pusht"), Simulator::Native);
        assert_eq!(Simulator::Mujoco.for_env("cube").id(), MUJOCO);
        assert_eq!(Simulator::Native.for_env("cube").id(), NATIVE);
    }
}
