//! Environments of the paper, simulated natively in Rust.
//!
//! Every task implements [`Env`]; [`make_env`] builds one by its registry name and
//! [`make_policy`] builds one of its data-collection policies. Nothing here depends on
//! the ML stack, so datasets can be produced and tested without compiling burn.

pub mod cube;
mod image;
#[cfg(feature = "mujoco")]
pub mod mujoco;
mod policy;
pub mod pusht;
pub mod reacher;
mod registry;
mod simulator;
pub mod spec;
pub mod two_room;

pub use image::RgbImage;
pub use policy::{Policy, RandomPolicy};
pub use registry::{
    ENV_NAMES, ENVS, env_from_file_name, env_spec, make_env, make_env_on, make_policy, make_policy_on, policy_names,
};
pub use simulator::{MUJOCO, MUJOCO_ENVS, NATIVE, Simulator};
pub use spec::{EnvSpec, Episodes, PolicySpec, Probe};

/// Errors of environment construction and state handling.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("unknown environment '{0}' (known: {known})", known = ENV_NAMES.join(", "))]
    UnknownEnv(String),
    #[error("unknown policy '{policy}' for environment '{env}' (known: {known})")]
    UnknownPolicy { env: String, policy: String, known: String },
    #[error("state of length {got} given to '{env}', which expects {expected}")]
    StateLength {
        env: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("action of length {got} given to '{env}', which expects {expected}")]
    ActionLength {
        env: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("non-finite value in {what} given to '{env}'")]
    NonFinite { env: &'static str, what: &'static str },
    /// A simulator choice that cannot be honoured (`FASTLEWM_SIMULATOR`, feature `mujoco`).
    #[error("{0}")]
    Simulator(String),
    /// A MuJoCo scene that cannot be used (feature `mujoco`).
    #[error("MuJoCo scene {path}: {reason}")]
    Scene { path: String, reason: String },
}

/// What one environment step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The env's success test holds against the episode's own goal after this step.
    pub success: bool,
}

/// A named block of the flat state vector, stored as one dataset column (e.g. `proprio`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateColumn {
    pub name: &'static str,
    pub width: usize,
}

/// The environment interface shared by collection, evaluation and analyses.
///
/// Deterministic: the same `reset` seed followed by the same actions gives the same
/// states and the same pixels.
pub trait Env: Send {
    /// Registry name, e.g. `two-room`.
    fn name(&self) -> &'static str;
    /// The physics it runs on, as datasets record it ([`NATIVE`] or [`MUJOCO`]).
    fn simulator(&self) -> &'static str {
        NATIVE
    }
    /// Dimension of one primitive action.
    fn action_dim(&self) -> usize;
    /// The state vector's layout as dataset columns, in order.
    fn state_columns(&self) -> &'static [StateColumn];
    /// Length of [`Env::state`].
    fn state_dim(&self) -> usize {
        self.state_columns().iter().map(|c| c.width).sum()
    }
    /// Steps per collected episode at most (the data policy's horizon, docs/model.md §4).
    fn max_episode_steps(&self) -> usize;
    /// Samples a new start state and goal from `seed`.
    fn reset(&mut self, seed: u64);
    /// The flat state that `set_state` restores.
    fn state(&self) -> Vec<f32>;
    /// Restores a state produced by [`Env::state`] (or read back from a dataset).
    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError>;
    /// The episode's goal, in the same layout as [`Env::state`].
    fn goal_state(&self) -> Vec<f32>;
    /// Replaces the episode's goal.
    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError>;
    /// Starts an episode at `start` with goal `goal`, as the original's `reset` with both given
    /// as options does (evaluation starts episodes this way). By default a reset followed by
    /// both setters; envs whose original carries hidden state through the reset override it.
    fn reset_to(&mut self, start: &[f32], goal: &[f32]) -> Result<(), EnvError> {
        self.reset(0);
        self.set_state(start)?;
        self.set_goal_state(goal)
    }
    /// Advances one env step with a primitive action of length `action_dim()`.
    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError>;
    /// Draws the current state into `img` at its size.
    fn render_into(&self, img: &mut RgbImage);
    /// Draws the current state at `width` x `height`.
    fn render(&self, width: usize, height: usize) -> RgbImage {
        let mut img = RgbImage::new(width, height);
        self.render_into(&mut img);
        img
    }
    /// The env's success test of `state` against `goal_state`.
    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool;
}

/// Rejects a state (or goal state) of the wrong length or with a non-finite value.
pub(crate) fn check_state(env: &'static str, v: &[f32], expected: usize, what: &'static str) -> Result<(), EnvError> {
    if v.len() != expected {
        return Err(EnvError::StateLength {
            env,
            expected,
            got: v.len(),
        });
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(EnvError::NonFinite { env, what });
    }
    Ok(())
}

/// Rejects an action of the wrong length or with a non-finite value.
pub(crate) fn check_action(env: &'static str, v: &[f32], expected: usize) -> Result<(), EnvError> {
    if v.len() != expected {
        return Err(EnvError::ActionLength {
            env,
            expected,
            got: v.len(),
        });
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(EnvError::NonFinite { env, what: "action" });
    }
    Ok(())
}
