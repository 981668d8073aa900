//! dm_control's Reacher stepped by MuJoCo itself: the model stable-worldmodel's
//! `swm/ReacherDMControl-v0` compiles (dm_control's `reacher.xml`: timestep 0.02 s, contacts
//! off, joint damping 0.01, motors of gear 0.05 on a [-1, 1] control range, the wrist limited
//! to +-160 deg with MuJoCo's default `solref`/`solimp`), exported by `scripts/mujoco-scenes`.
//!
//! The same [`Env`] as the closed form ([`crate::reacher::Reacher`]): state
//! `[qpos shoulder, qpos wrist, qvel shoulder, qvel wrist]`, one env step = stable-worldmodel's
//! action repeat of 2 control steps, the same reset distribution, goal and success test, and
//! frames from the same top-down renderer (the arm drawn from its joint angles).

use std::path::Path;

use mujoco_rs::prelude::{MjData, MjModel};

use crate::reacher::{EPISODE_STEPS, PHYSICS_STEPS, Reacher};
use crate::{Env, EnvError, RgbImage, StateColumn, StepInfo, check_action, check_state};

const NAME: &str = "reacher";
/// The scene's file name under [`super::scenes_dir`].
pub const SCENE: &str = "reacher";
const STATE_DIM: usize = 4;

/// The MuJoCo Reacher.
pub struct ReacherMj {
    data: MjData<Box<MjModel>>,
    /// The closed form's reset sampling, goal and renderer, kept in step with MuJoCo's state.
    sampler: Reacher,
}

impl ReacherMj {
    /// Loads the exported scene from [`super::scenes_dir`]; fails with the scene's path when it
    /// is missing or was compiled by another MuJoCo.
    pub fn new() -> Result<Self, EnvError> {
        Self::from_dir(&super::scenes_dir())
    }

    /// [`ReacherMj::new`] with the scene read from `dir`.
    pub fn from_dir(dir: &Path) -> Result<Self, EnvError> {
        let model = Box::new(super::load_scene(dir, SCENE)?);
        let (nq, nv, nu) = (model.ffi().nq, model.ffi().nv, model.ffi().nu);
        if (nq, nv, nu) != (2, 2, 2) {
            return Err(EnvError::Scene {
                path: dir.join(format!("{SCENE}.mjb")).display().to_string(),
                reason: format!("not dm_control's reacher (nq {nq}, nv {nv}, nu {nu}; expected 2, 2, 2)"),
            });
        }
        let mut env = ReacherMj {
            data: MjData::new(model),
            sampler: Reacher::new(),
        };
        env.set_state_f64([0.0; STATE_DIM]);
        Ok(env)
    }

    pub fn state_f64(&self) -> [f64; STATE_DIM] {
        let (q, v) = (self.data.qpos(), self.data.qvel());
        [q[0], q[1], v[0], v[1]]
    }

    /// Sets qpos and qvel and recomputes every derived quantity, as dm_control's `set_state`
    /// followed by `forward()` does (the next step's first half relies on it).
    pub fn set_state_f64(&mut self, s: [f64; STATE_DIM]) {
        self.data.qpos_mut().copy_from_slice(&s[..2]);
        self.data.qvel_mut().copy_from_slice(&s[2..]);
        self.data.forward();
        self.sampler.set_state_f64(s);
    }

    /// One control step with `u` held: dm_control's legacy step, the second half of MuJoCo's
    /// step (actuation, acceleration, integration) then the first half at the new state, so
    /// the data stays in step with qpos and qvel exactly as in the original.
    pub fn control_step(&mut self, u: [f64; 2]) {
        self.data.ctrl_mut().copy_from_slice(&u);
        self.data.step2();
        self.data.step1();
    }

    /// The MuJoCo data, for checks against the original.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }
}

impl Env for ReacherMj {
    fn name(&self) -> &'static str {
        NAME
    }

    fn simulator(&self) -> &'static str {
        crate::MUJOCO
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn state_columns(&self) -> &'static [StateColumn] {
        self.sampler.state_columns()
    }

    fn max_episode_steps(&self) -> usize {
        EPISODE_STEPS
    }

    /// The closed form's reset (dm_control's distribution), then MuJoCo at that state.
    fn reset(&mut self, seed: u64) {
        self.sampler.reset(seed);
        self.set_state_f64(self.sampler.state_f64());
    }

    fn state(&self) -> Vec<f32> {
        self.state_f64().iter().map(|&v| v as f32).collect()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError> {
        check_state(NAME, state, STATE_DIM, "state")?;
        self.set_state_f64(std::array::from_fn(|i| state[i] as f64));
        Ok(())
    }

    fn goal_state(&self) -> Vec<f32> {
        self.sampler.goal_state()
    }

    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError> {
        self.sampler.set_goal_state(goal)
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        check_action(NAME, action, 2)?;
        for _ in 0..PHYSICS_STEPS {
            self.control_step([action[0] as f64, action[1] as f64]);
        }
        self.sampler.set_state_f64(self.state_f64());
        Ok(StepInfo {
            success: self.sampler.at_goal(),
        })
    }

    fn render_into(&self, img: &mut RgbImage) {
        self.sampler.render_into(img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        self.sampler.is_success(state, goal_state)
    }
}
