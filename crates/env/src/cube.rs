//! OGBench-Cube (`cube-single`, docs/model.md §4): a floating, position-controlled parallel gripper
//! above a table picks up a free cube and places it at a goal, seen from the front camera.
//!
//! The original is a MuJoCo UR5e arm with a Robotiq 2F-85 gripper; this reproduces the task
//! (action semantics, workspace, sampling boxes, control rate, success test), not the robot
//! (see `docs/env-cube.md`). One env step = 25 physics steps of 0.002 s in `rapier3d`.
//!
//! State (29 floats, one dataset column per block): gripper pinch-point position, orientation
//! quaternion (w, x, y, z; yaw only), linear + angular velocity, opening (0 open .. 1 closed)
//! and its rate; cube position, quaternion, linear + angular velocity; grasp flag (1 = held).

mod camera;
mod controller;
mod oracle;
mod physics;
mod raster;
mod render;

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::RandomPolicy;
use crate::spec::{EnvSpec, Episodes, PolicySpec};
use crate::{Env, EnvError, RgbImage, StateColumn, StepInfo, check_action};
pub use controller::{Command, Hand, WORKSPACE};
pub use oracle::CubeOracle;
pub use physics::{CUBE_HALF, CubeBody, Grasp, pads_touch};

/// Success radius (m): the cube's centre within this distance of the goal's.
pub const SUCCESS_RADIUS: f64 = 0.04;
/// Steps per collected episode (OGBench's 10k x 200).
pub const EPISODE_STEPS: usize = 200;
/// Cube start and goal xy box (m): `[min, max]`.
pub const CUBE_BOX: [[f64; 2]; 2] = [[0.3, -0.3], [0.55, 0.3]];
/// Gripper start box (m).
pub const GRIPPER_BOX: [[f64; 3]; 2] = [[0.25, -0.35, 0.2], [0.6, 0.35, 0.35]];

const NAME: &str = "cube";
/// Length of the state vector.
pub const STATE_DIM: usize = 29;
/// Where the cube's position starts in the state.
pub const CUBE_POS: usize = 15;
const STATE_COLUMNS: &[StateColumn] = &[
    StateColumn {
        name: "gripper_pos",
        width: 3,
    },
    StateColumn {
        name: "gripper_quat",
        width: 4,
    },
    StateColumn {
        name: "gripper_vel",
        width: 6,
    },
    StateColumn {
        name: "gripper_opening",
        width: 2,
    },
    StateColumn {
        name: "cube_pos",
        width: 3,
    },
    StateColumn {
        name: "cube_quat",
        width: 4,
    },
    StateColumn {
        name: "cube_vel",
        width: 6,
    },
    StateColumn {
        name: "grasp",
        width: 1,
    },
];

/// Cube's registry entry.
pub const SPEC: EnvSpec = EnvSpec {
    name: "cube",
    make: || Box::new(Cube::new()),
    action_dim: 5,
    policies: &[
        PolicySpec {
            name: "oracle",
            make: |seed| Box::new(CubeOracle::new(seed)),
        },
        PolicySpec {
            name: "random",
            make: |seed| Box::new(RandomPolicy::new(seed)),
        },
    ],
    episodes: Episodes { suite: 300, quick: 24 },
    file_aliases: &["cube", "ogb"],
    probes: &[],
};

/// The scene decoded from a state vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    pub hand: Hand,
    pub cube: CubeBody,
    pub grasp: Grasp,
}

impl Scene {
    /// Decodes a state vector of length [`STATE_DIM`] (checked by the caller).
    pub fn from_state(s: &[f32]) -> Self {
        let f = |i: usize| s[i] as f64;
        let hand = Hand {
            pos: [f(0), f(1), f(2)],
            yaw: 2.0 * f(6).atan2(f(3)),
            opening: f(13),
            vel: [f(7), f(8), f(9)],
            yaw_rate: f(12),
            opening_rate: f(14),
        };
        let cube = CubeBody {
            pos: [f(15), f(16), f(17)],
            quat: [f(18), f(19), f(20), f(21)],
            vel: [f(22), f(23), f(24)],
            angvel: [f(25), f(26), f(27)],
        };
        let grasp = if s[28] > 0.5 { Grasp::Held } else { Grasp::Free };
        Scene { hand, cube, grasp }
    }

    /// The state vector of this scene.
    pub fn to_state(&self) -> [f32; STATE_DIM] {
        let h = &self.hand;
        let c = &self.cube;
        let (sz, cz) = (h.yaw / 2.0).sin_cos();
        let v = [
            h.pos[0],
            h.pos[1],
            h.pos[2],
            cz,
            0.0,
            0.0,
            sz,
            h.vel[0],
            h.vel[1],
            h.vel[2],
            0.0,
            0.0,
            h.yaw_rate,
            h.opening,
            h.opening_rate,
            c.pos[0],
            c.pos[1],
            c.pos[2],
            c.quat[0],
            c.quat[1],
            c.quat[2],
            c.quat[3],
            c.vel[0],
            c.vel[1],
            c.vel[2],
            c.angvel[0],
            c.angvel[1],
            c.angvel[2],
            if self.grasp == Grasp::Held { 1.0 } else { 0.0 },
        ];
        v.map(|x| x as f32)
    }
}

/// A cube resting upright at `xy` with yaw `yaw`.
pub fn resting_cube(xy: [f64; 2], yaw: f64) -> CubeBody {
    let (s, c) = (yaw / 2.0).sin_cos();
    CubeBody {
        pos: [xy[0], xy[1], CUBE_HALF],
        quat: [c, 0.0, 0.0, s],
        vel: [0.0; 3],
        angvel: [0.0; 3],
    }
}

/// The cube's centre within [`SUCCESS_RADIUS`] of the goal's (orientation ignored).
pub fn cube_success(state: &[f32], goal: &[f32]) -> bool {
    cube_within_radius(state, goal, CUBE_POS)
}

/// OGBench's success test on two state vectors whose cube centre starts at `at` (shared with
/// the MuJoCo Cube, whose state lays the cube out elsewhere).
pub fn cube_within_radius(state: &[f32], goal: &[f32], at: usize) -> bool {
    let d2: f64 = (at..at + 3).map(|i| (state[i] as f64 - goal[i] as f64).powi(2)).sum();
    d2.sqrt() <= SUCCESS_RADIUS
}

/// The Cube environment. The state vector is the whole truth: a step decodes it, simulates
/// one control period in a fresh physics world and encodes the result.
#[derive(Debug, Clone)]
pub struct Cube {
    state: [f32; STATE_DIM],
    goal: [f32; STATE_DIM],
}

impl Default for Cube {
    fn default() -> Self {
        Self::new()
    }
}

impl Cube {
    pub fn new() -> Self {
        let scene = Scene {
            hand: Hand {
                pos: [0.425, 0.0, 0.25],
                yaw: 0.0,
                opening: 0.0,
                vel: [0.0; 3],
                yaw_rate: 0.0,
                opening_rate: 0.0,
            },
            cube: resting_cube([0.425, 0.0], 0.0),
            grasp: Grasp::Free,
        };
        let state = scene.to_state();
        Cube { state, goal: state }
    }

    pub fn scene(&self) -> Scene {
        Scene::from_state(&self.state)
    }

    /// Replaces the scene (tests and tools).
    pub fn set_scene(&mut self, scene: &Scene) {
        self.state = scene.to_state();
    }
}

fn check_state(v: &[f32], what: &'static str) -> Result<[f32; STATE_DIM], EnvError> {
    crate::check_state(NAME, v, STATE_DIM, what)?;
    Ok(std::array::from_fn(|i| v[i]))
}

impl Env for Cube {
    fn name(&self) -> &'static str {
        NAME
    }

    fn action_dim(&self) -> usize {
        5
    }

    fn state_columns(&self) -> &'static [StateColumn] {
        STATE_COLUMNS
    }

    fn max_episode_steps(&self) -> usize {
        EPISODE_STEPS
    }

    /// OGBench's data-collection reset: cube at rest, upright, xy uniform in the object box
    /// with a uniform yaw; the goal cube likewise; the hand open, yaw 0, uniform in the arm's
    /// start box. The goal state is the start state with the cube moved to the goal.
    fn reset(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut xy = || {
            [
                rng.random_range(CUBE_BOX[0][0]..CUBE_BOX[1][0]),
                rng.random_range(CUBE_BOX[0][1]..CUBE_BOX[1][1]),
            ]
        };
        let (start, goal) = (xy(), xy());
        let (start_yaw, goal_yaw) = (rng.random_range(0.0..2.0 * PI), rng.random_range(0.0..2.0 * PI));
        let pos = std::array::from_fn(|i| rng.random_range(GRIPPER_BOX[0][i]..GRIPPER_BOX[1][i]));
        let mut scene = Scene {
            hand: Hand {
                pos,
                yaw: 0.0,
                opening: 0.0,
                vel: [0.0; 3],
                yaw_rate: 0.0,
                opening_rate: 0.0,
            },
            cube: resting_cube(start, start_yaw),
            grasp: Grasp::Free,
        };
        self.state = scene.to_state();
        scene.cube = resting_cube(goal, goal_yaw);
        self.goal = scene.to_state();
    }

    fn state(&self) -> Vec<f32> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError> {
        self.state = check_state(state, "state")?;
        Ok(())
    }

    fn goal_state(&self) -> Vec<f32> {
        self.goal.to_vec()
    }

    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError> {
        self.goal = check_state(goal, "goal state")?;
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        check_action(NAME, action, 5)?;
        let a: [f64; 5] = std::array::from_fn(|i| (action[i] as f64).clamp(-1.0, 1.0));
        let scene = self.scene();
        let cmd = Command::from_action(&scene.hand, a);
        let (hand, cube, grasp) = physics::simulate(scene.hand, scene.cube, scene.grasp, &cmd);
        self.state = Scene { hand, cube, grasp }.to_state();
        Ok(StepInfo {
            success: cube_success(&self.state, &self.goal),
        })
    }

    fn render_into(&self, img: &mut RgbImage) {
        render::render(&self.scene(), img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        if state.len() != STATE_DIM || goal_state.len() != STATE_DIM {
            return false;
        }
        cube_success(state, goal_state)
    }
}

#[cfg(test)]
mod tests;
