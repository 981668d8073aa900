//! `_fastlewm.Env`: one of the paper's environments, simulated in Rust. The gymnasium
//! environments (python/fastlewm/envs.py) are built on it.

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;

use fastlewm_env::{Env as SimEnv, env_spec, make_env};

use crate::errors::{env_error, value_error};

/// Largest frame side rendered (a frame above it is over 3 MB), as `collect` allows.
const MAX_RENDER: usize = 1024;

/// A simulator by registry name (`two-room`, `pusht`, `reacher`, `cube`). A second instance
/// draws goal frames, so rendering a goal never disturbs the episode's state.
/// `unsendable`: a simulator is `Send` but not `Sync`, so the object stays on its thread.
#[pyclass(unsendable, module = "fastlewm._fastlewm")]
pub struct Env {
    sim: Box<dyn SimEnv>,
    painter: Box<dyn SimEnv>,
}

fn floats<'a>(a: &'a PyReadonlyArray1<'_, f32>, what: &str) -> PyResult<&'a [f32]> {
    a.as_slice()
        .map_err(|_| value_error(format!("{what} is not a contiguous array")))
}

fn check_size(size: usize) -> PyResult<()> {
    if (1..=MAX_RENDER).contains(&size) {
        Ok(())
    } else {
        Err(value_error(format!(
            "render size {size}: it must be between 1 and {MAX_RENDER} pixels"
        )))
    }
}

#[pymethods]
impl Env {
    #[new]
    fn new(name: &str) -> PyResult<Env> {
        Ok(Env {
            sim: make_env(name).map_err(env_error)?,
            painter: make_env(name).map_err(env_error)?,
        })
    }

    /// Samples a start state and goal from `seed`.
    fn reset(&mut self, seed: u64) {
        self.sim.reset(seed);
    }

    /// Starts an episode at `state` with goal `goal_state`, as the evaluation protocol does.
    fn reset_to(&mut self, state: PyReadonlyArray1<'_, f32>, goal_state: PyReadonlyArray1<'_, f32>) -> PyResult<()> {
        self.sim
            .reset_to(floats(&state, "state")?, floats(&goal_state, "goal_state")?)
            .map_err(env_error)
    }

    /// One env step with a primitive action; returns whether the success test holds after it.
    fn step(&mut self, action: PyReadonlyArray1<'_, f32>) -> PyResult<bool> {
        Ok(self.sim.step(floats(&action, "action")?).map_err(env_error)?.success)
    }

    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, self.sim.state())
    }

    fn goal_state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, self.sim.goal_state())
    }

    fn set_state(&mut self, state: PyReadonlyArray1<'_, f32>) -> PyResult<()> {
        self.sim.set_state(floats(&state, "state")?).map_err(env_error)
    }

    fn set_goal_state(&mut self, goal_state: PyReadonlyArray1<'_, f32>) -> PyResult<()> {
        self.sim
            .set_goal_state(floats(&goal_state, "goal_state")?)
            .map_err(env_error)
    }

    /// The env's success test of `state` against `goal_state`.
    fn is_success(&self, state: PyReadonlyArray1<'_, f32>, goal_state: PyReadonlyArray1<'_, f32>) -> PyResult<bool> {
        let (s, g) = (floats(&state, "state")?, floats(&goal_state, "goal_state")?);
        let n = self.sim.state_dim();
        if s.len() != n || g.len() != n {
            return Err(value_error(format!(
                "states of length {} and {} given to '{}', which expects {n}",
                s.len(),
                g.len(),
                self.sim.name()
            )));
        }
        Ok(self.sim.is_success(s, g))
    }

    /// The current state drawn at `size` x `size`, uint8 `[size, size, 3]`.
    fn render<'py>(&self, py: Python<'py>, size: usize) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        check_size(size)?;
        let img = self.sim.render(size, size);
        PyArray1::from_vec(py, img.data).reshape(vec![size, size, 3])
    }

    /// Any state (a goal, a dataset row) drawn at `size` x `size`, leaving the episode as it is.
    fn render_state<'py>(
        &mut self,
        py: Python<'py>,
        state: PyReadonlyArray1<'_, f32>,
        size: usize,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        check_size(size)?;
        let s = floats(&state, "state")?;
        // Rendering needs the goal too for envs that draw it (Two-Room's target).
        self.painter.reset_to(s, &self.sim.goal_state()).map_err(env_error)?;
        let img = self.painter.render(size, size);
        PyArray1::from_vec(py, img.data).reshape(vec![size, size, 3])
    }

    #[getter]
    fn name(&self) -> &'static str {
        self.sim.name()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.sim.action_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.sim.state_dim()
    }
    /// The state vector's layout: `(column name, width)` in order (e.g. `("proprio", 2)`).
    #[getter]
    fn state_columns(&self) -> Vec<(&'static str, usize)> {
        self.sim.state_columns().iter().map(|c| (c.name, c.width)).collect()
    }
    /// Steps per episode of the data policy (the gymnasium registration's time limit).
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.sim.max_episode_steps()
    }
    /// Data-collection policies, the default first.
    #[getter]
    fn policies(&self) -> Vec<&'static str> {
        env_spec(self.sim.name()).map(|s| s.policy_names()).unwrap_or_default()
    }
}
