use crate::cube::{Cube, CubeOracle};
use crate::pusht::{PushT, PushTExpert, PushTWeak};
use crate::reacher::Reacher;
use crate::two_room::{TwoRoom, TwoRoomExpert};
use crate::{Env, EnvError, Policy, RandomPolicy};

/// Every environment the registry knows, by name.
pub const ENV_NAMES: &[&str] = &["two-room", "pusht", "reacher", "cube"];

/// Builds an environment by registry name.
pub fn make_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "two-room" => Ok(Box::new(TwoRoom::new())),
        "pusht" => Ok(Box::new(PushT::new())),
        "reacher" => Ok(Box::new(Reacher::new())),
        "cube" => Ok(Box::new(Cube::new())),
        _ => Err(EnvError::UnknownEnv(name.to_string())),
    }
}

/// The data policies an environment offers; the first is its default.
pub fn policy_names(env: &str) -> Result<&'static [&'static str], EnvError> {
    match env {
        "two-room" => Ok(&["expert", "random"]),
        "pusht" => Ok(&["expert", "weak", "random"]),
        "reacher" => Ok(&["random"]),
        "cube" => Ok(&["oracle", "random"]),
        _ => Err(EnvError::UnknownEnv(env.to_string())),
    }
}

/// Builds a data-collection policy for `env` by name.
pub fn make_policy(env: &str, policy: &str, seed: u64) -> Result<Box<dyn Policy>, EnvError> {
    let known = policy_names(env)?;
    match (env, policy) {
        ("two-room", "expert") => Ok(Box::new(TwoRoomExpert::new(seed))),
        ("pusht", "expert") => Ok(Box::new(PushTExpert::new(seed))),
        ("cube", "oracle") => Ok(Box::new(CubeOracle::new(seed))),
        ("pusht", "weak") => Ok(Box::new(PushTWeak::new(seed))),
        (_, "random") => Ok(Box::new(RandomPolicy::new(seed))),
        _ => Err(EnvError::UnknownPolicy {
            env: env.to_string(),
            policy: policy.to_string(),
            known: known.join(", "),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_builds_known_envs_and_names_the_unknown() {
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
}
