//! The environments fastlewm knows: one [`EnvSpec`] line each, in the order reports list them.

use crate::spec::EnvSpec;
use crate::{Env, EnvError, Policy, Simulator, cube, pusht, reacher, two_room};

/// Every environment's entry.
pub const ENVS: &[&EnvSpec] = &[&two_room::SPEC, &pusht::SPEC, &reacher::SPEC, &cube::SPEC];

/// Every environment the registry knows, by name.
pub const ENV_NAMES: &[&str] = &{
    let mut names = [""; ENVS.len()];
    let mut i = 0;
    while i < ENVS.len() {
        names[i] = ENVS[i].name;
        i += 1;
    }
    names
};

/// The entry of the environment `name`.
pub fn env_spec(name: &str) -> Result<&'static EnvSpec, EnvError> {
    ENVS.iter()
        .copied()
        .find(|s| s.name == name)
        .ok_or_else(|| EnvError::UnknownEnv(name.to_string()))
}

/// Builds an environment by registry name, on the simulator this process runs
/// ([`Simulator::requested`]).
pub fn make_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    make_env_on(name, Simulator::requested()?)
}

/// Builds an environment on the given simulator (native where it has no MuJoCo scene).
pub fn make_env_on(name: &str, simulator: Simulator) -> Result<Box<dyn Env>, EnvError> {
    let spec = env_spec(name)?;
    match simulator.for_env(name) {
        Simulator::Native => Ok((spec.make)()),
        Simulator::Mujoco => mujoco_env(name),
    }
}

#[cfg(feature = "mujoco")]
fn mujoco_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    crate::mujoco::make_env(name)
}

#[cfg(not(feature = "mujoco"))]
fn mujoco_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Simulator(format!(
        "{name} on MuJoCo needs a fastlewm built with the `mujoco` feature (docs/mujoco.md)"
    )))
}

/// The data policies an environment offers; the first is its default.
pub fn policy_names(env: &str) -> Result<Vec<&'static str>, EnvError> {
    Ok(env_spec(env)?.policy_names())
}

/// Builds a data-collection policy for `env` by name, for the simulator this process runs.
pub fn make_policy(env: &str, policy: &str, seed: u64) -> Result<Box<dyn Policy>, EnvError> {
    make_policy_on(env, policy, seed, Simulator::requested()?)
}

/// [`make_policy`] for the given simulator: an env's MuJoCo twin may read another state
/// layout, so its policies are its own where it has them.
pub fn make_policy_on(env: &str, policy: &str, seed: u64, simulator: Simulator) -> Result<Box<dyn Policy>, EnvError> {
    let spec = env_spec(env)?;
    #[cfg(feature = "mujoco")]
    if simulator.for_env(env) == Simulator::Mujoco
        && let Some(p) = crate::mujoco::make_policy(env, policy, seed)
    {
        return Ok(p);
    }
    #[cfg(not(feature = "mujoco"))]
    let _ = simulator;
    match spec.policies.iter().find(|p| p.name == policy) {
        Some(p) => Ok((p.make)(seed)),
        None => Err(EnvError::UnknownPolicy {
            env: env.to_string(),
            policy: policy.to_string(),
            known: spec.policy_names().join(", "),
        }),
    }
}

/// The environment a dataset file name suggests (`pusht_expert_train.h5` -> pusht), by the
/// entries' file aliases.
pub fn env_from_file_name(file: &std::path::Path) -> Option<&'static str> {
    let name = file.file_name()?.to_string_lossy().to_lowercase();
    ENVS.iter()
        .find(|s| s.file_aliases.iter().any(|k| name.contains(k)))
        .map(|s| s.name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_builds_known_envs_and_names_the_unknown() {
        let make_env = |name: &str| make_env_on(name, Simulator::Native);
        let make_policy = |env: &str, policy: &str, seed| make_policy_on(env, policy, seed, Simulator::Native);
        let env = make_env("two-room").unwrap();
        assert_eq!((env.name(), env.action_dim(), env.state_dim()), ("two-room", 2, 2));
        let err = make_env("three-room").err().unwrap().to_string();
        assert_eq!(
            err,
            "unknown environment 'three-room' (known: two-room, pusht, reacher, cube)"
        );
        assert!(make_policy("two-room", "expert", 0).is_ok());
        assert!(make_policy("two-room", "random", 0).is_ok());
        for (name, dims, first) in [
            ("pusht", (2, 7), "expert"),
            ("reacher", (2, 4), "random"),
            ("cube", (5, 29), "oracle"),
        ] {
            let env = make_env(name).unwrap();
            assert_eq!((env.name(), env.action_dim(), env.state_dim()), (name, dims.0, dims.1));
            assert_eq!(policy_names(name).unwrap()[0], first);
            for p in policy_names(name).unwrap() {
                assert!(make_policy(name, p, 0).is_ok(), "{name}/{p}");
            }
        }
        assert!(make_policy("reacher", "expert", 0).is_err());
        let err = make_policy("two-room", "oracle", 0).err().unwrap().to_string();
        assert!(
            err.contains("unknown policy 'oracle'") && err.contains("expert, random"),
            "{err}"
        );
    }

    #[test]
    fn every_entry_agrees_with_its_simulator() {
        for spec in ENVS {
            let env = (spec.make)();
            assert_eq!(env.name(), spec.name);
            assert_eq!(env.action_dim(), spec.action_dim, "{}", spec.name);
            assert!(!spec.policies.is_empty(), "{}", spec.name);
            for probe in spec.probes {
                let idx = spec
                    .probe_indices(probe)
                    .unwrap_or_else(|| panic!("{}: {}", spec.name, probe.name));
                assert!(idx.iter().all(|&i| i < env.state_dim()));
            }
        }
        let pusht = env_spec("pusht").unwrap();
        assert_eq!(pusht.probe_indices(&pusht.probes[2]), Some(vec![4]));
        let reacher = env_spec("reacher").unwrap();
        assert_eq!(reacher.probe_indices(&reacher.probes[1]), Some(vec![1]));
        let bad = crate::spec::Probe {
            name: "x",
            column: "qpos",
            offsets: &[2],
            angle: false,
        };
        assert_eq!(reacher.probe_indices(&bad), None);
    }

    #[test]
    fn file_names_map_to_their_env() {
        let guess = |s: &str| env_from_file_name(std::path::Path::new(s));
        assert_eq!(guess("/data/pusht_expert_train.h5"), Some("pusht"));
        assert_eq!(guess("tworoom.h5"), Some("two-room"));
        assert_eq!(guess("dmc_reacher_random.h5"), Some("reacher"));
        assert_eq!(guess("ogbench_cube_single.h5"), Some("cube"));
        assert_eq!(guess("unrelated.h5"), None);
    }
}
