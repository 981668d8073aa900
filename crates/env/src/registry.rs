use crate::two_room::{TwoRoom, TwoRoomExpert};
use crate::{Env, EnvError, Policy, RandomPolicy};

/// Every environment the registry knows, by name.
pub const ENV_NAMES: &[&str] = &["two-room"];

/// Builds an environment by registry name.
pub fn make_env(name: &str) -> Result<Box<dyn Env>, EnvError> {
    match name {
        "two-room" => Ok(Box::new(TwoRoom::new())),
        _ => Err(EnvError::UnknownEnv(name.to_string())),
    }
}

/// The data policies an environment offers; the first is its default.
pub fn policy_names(env: &str) -> Result<&'static [&'static str], EnvError> {
    match env {
        "two-room" => Ok(&["expert", "random"]),
        _ => Err(EnvError::UnknownEnv(env.to_string())),
    }
}

/// Builds a data-collection policy for `env` by name.
pub fn make_policy(env: &str, policy: &str, seed: u64) -> Result<Box<dyn Policy>, EnvError> {
    let known = policy_names(env)?;
    match (env, policy) {
        ("two-room", "expert") => Ok(Box::new(TwoRoomExpert::new(seed))),
        (_, "random") => Ok(Box::new(RandomPolicy::new(seed))),
        _ => Err(EnvError::UnknownPolicy {
            env: env.to_string(),
            policy: policy.to_string(),
            known: known.join(", "),
        }),
    }
}
