//! Reacher (dm_control `reacher`, as stable-worldmodel wraps it; docs/model.md §4): a two-link planar
//! arm on a table, torque-controlled at both joints, seen from a top-down camera.
//!
//! State = `[qpos shoulder, qpos wrist, qvel shoulder, qvel wrist]` (rad, rad/s), the
//! shoulder angle unwrapped as MuJoCo keeps it. One env step = 2 physics steps of 0.02 s.

pub mod dynamics;
mod render;

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::RandomPolicy;
use crate::spec::{EnvSpec, Episodes, PolicySpec, Probe};
use crate::{Env, EnvError, RgbImage, StateColumn, StepInfo, check_action};
use dynamics::{ARM_LENGTH, FINGER_OFFSET, JOINT_DAMPING, Links, WRIST_LIMIT, physics_step};

/// Physics steps per env step.
pub const PHYSICS_STEPS: usize = 2;
/// Default success threshold per joint, rad (stable-worldmodel later used 0.05).
pub const SUCCESS_THRESHOLD: f64 = 0.1;
/// Target radius range at reset (dm_control: U(0.05, 0.20) m).
pub const TARGET_RADIUS: (f64, f64) = (0.05, 0.20);
/// Steps per collected episode (uniform random data, 200 steps).
pub const EPISODE_STEPS: usize = 200;

const NAME: &str = "reacher";
const STATE_DIM: usize = 4;
const STATE_COLUMNS: &[StateColumn] = &[
    StateColumn { name: "qpos", width: 2 },
    StateColumn { name: "qvel", width: 2 },
];

/// Reacher's registry entry.
pub const SPEC: EnvSpec = EnvSpec {
    name: "reacher",
    make: || Box::new(Reacher::new()),
    action_dim: 2,
    policies: &[PolicySpec {
        name: "random",
        make: |seed| Box::new(RandomPolicy::new(seed)),
    }],
    episodes: Episodes { suite: 300, quick: 24 },
    file_aliases: &["reacher", "dmc"],
    probes: &[
        Probe {
            name: "shoulder angle",
            column: "qpos",
            offsets: &[0],
            angle: true,
        },
        Probe {
            name: "wrist angle",
            column: "qpos",
            offsets: &[1],
            angle: true,
        },
    ],
};

/// The Reacher environment.
#[derive(Debug, Clone)]
pub struct Reacher {
    links: Links,
    damping: f64,
    threshold: f64,
    q: [f64; 2],
    qd: [f64; 2],
    /// Target position (m), kept for reference; it is not drawn.
    target: [f64; 2],
    goal: [f64; STATE_DIM],
}

impl Default for Reacher {
    fn default() -> Self {
        Self::new()
    }
}

/// Every joint within `threshold` of the goal, compared without angle wrapping.
pub fn reacher_success(state: &[f64], goal: &[f64], threshold: f64) -> bool {
    (0..2).all(|i| (state[i] - goal[i]).abs() < threshold)
}

impl Reacher {
    pub fn new() -> Self {
        Reacher {
            links: Links::reacher(),
            damping: JOINT_DAMPING,
            threshold: SUCCESS_THRESHOLD,
            q: [0.0; 2],
            qd: [0.0; 2],
            target: [0.0, 0.2],
            goal: [0.0; STATE_DIM],
        }
    }

    /// The same env with another per-joint success threshold (e.g. SWM's later 0.05).
    pub fn with_threshold(mut self, threshold: f64) -> Self {
        self.threshold = threshold;
        self
    }

    /// The same env with another joint damping (0 for energy checks).
    pub fn with_damping(mut self, damping: f64) -> Self {
        self.damping = damping;
        self
    }

    pub fn links(&self) -> &Links {
        &self.links
    }

    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    pub fn state_f64(&self) -> [f64; STATE_DIM] {
        [self.q[0], self.q[1], self.qd[0], self.qd[1]]
    }

    pub fn set_state_f64(&mut self, s: [f64; STATE_DIM]) {
        self.q = [s[0], s[1]];
        self.qd = [s[2], s[3]];
    }

    /// The success test of the current state against the episode's goal.
    pub fn at_goal(&self) -> bool {
        reacher_success(&self.state_f64(), &self.goal, self.threshold)
    }

    /// One physics step with controls `u`.
    pub fn physics_step(&mut self, u: [f64; 2]) {
        physics_step(&self.links, &mut self.q, &mut self.qd, u, self.damping);
    }

    /// World positions (m) of the wrist and the finger centre.
    pub fn forward_kinematics(q: [f64; 2]) -> ([f64; 2], [f64; 2]) {
        let wrist = [ARM_LENGTH * q[0].cos(), ARM_LENGTH * q[0].sin()];
        let a = q[0] + q[1];
        (
            wrist,
            [wrist[0] + FINGER_OFFSET * a.cos(), wrist[1] + FINGER_OFFSET * a.sin()],
        )
    }

    /// Joint angles that put the finger centre on `p` (elbow sign `elbow` = +-1).
    pub fn inverse_kinematics(p: [f64; 2], elbow: f64) -> [f64; 2] {
        let (l1, l2) = (ARM_LENGTH, FINGER_OFFSET);
        let d2 = p[0] * p[0] + p[1] * p[1];
        let c = ((d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let q2 = elbow.signum() * c.acos();
        let q1 = p[1].atan2(p[0]) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
        [q1, q2]
    }
}

fn check_state(v: &[f32], what: &'static str) -> Result<[f64; STATE_DIM], EnvError> {
    crate::check_state(NAME, v, STATE_DIM, what)?;
    Ok(std::array::from_fn(|i| v[i] as f64))
}

impl Env for Reacher {
    fn name(&self) -> &'static str {
        NAME
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn state_columns(&self) -> &'static [StateColumn] {
        STATE_COLUMNS
    }

    fn max_episode_steps(&self) -> usize {
        EPISODE_STEPS
    }

    /// dm_control's `initialize_episode`: the unlimited shoulder U(-pi, pi), the limited
    /// wrist uniform in its range, zero velocity; target at angle U(0, 2pi) and radius
    /// U(0.05, 0.20) as (r sin a, r cos a). The goal state is the finger-on-target pose
    /// (inverse kinematics, random elbow side) at rest.
    fn reset(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.q = [rng.random_range(-PI..PI), rng.random_range(-WRIST_LIMIT..WRIST_LIMIT)];
        self.qd = [0.0; 2];
        let angle = rng.random_range(0.0..2.0 * PI);
        let radius = rng.random_range(TARGET_RADIUS.0..TARGET_RADIUS.1);
        self.target = [radius * angle.sin(), radius * angle.cos()];
        let elbow = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let g = Self::inverse_kinematics(self.target, elbow);
        self.goal = [g[0], g[1], 0.0, 0.0];
    }

    fn state(&self) -> Vec<f32> {
        self.state_f64().iter().map(|&v| v as f32).collect()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError> {
        let s = check_state(state, "state")?;
        self.set_state_f64(s);
        Ok(())
    }

    fn goal_state(&self) -> Vec<f32> {
        self.goal.iter().map(|&v| v as f32).collect()
    }

    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError> {
        self.goal = check_state(goal, "goal state")?;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        check_action(NAME, action, 2)?;
        for _ in 0..PHYSICS_STEPS {
            self.physics_step([action[0] as f64, action[1] as f64]);
        }
        Ok(StepInfo {
            success: self.at_goal(),
        })
    }

    fn render_into(&self, img: &mut RgbImage) {
        render::render(self.q, img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        if state.len() != STATE_DIM || goal_state.len() != STATE_DIM {
            return false;
        }
        let s: Vec<f64> = state.iter().map(|&v| v as f64).collect();
        let g: Vec<f64> = goal_state.iter().map(|&v| v as f64).collect();
        reacher_success(&s, &g, self.threshold)
    }
}

#[cfg(test)]
mod tests;
