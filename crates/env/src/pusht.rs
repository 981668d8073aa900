//! Push-T (stable-worldmodel `PushT`, docs/model.md §4): a kinematic circle pushes a T-shaped block
//! toward a target pose in a 512-px walled world with no gravity.
//!
//! Coordinates are the 512-px world's pixels (x right, y down), as pymunk and pygame use them
//! in the original. The state vector is SWM's `state` observation:
//! `[agent x, agent y, block x, block y, block angle mod 2pi, agent vx, agent vy]`, where the
//! block position is its local origin (pymunk's `body.position`), not its centre of gravity.

mod expert;
mod physics;
mod render;

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use expert::{PushTExpert, PushTWeak};
pub use physics::Scene;

use crate::RandomPolicy;
use crate::spec::{EnvSpec, Episodes, PolicySpec, Probe};
use crate::{Env, EnvError, RgbImage, StateColumn, StepInfo, check_action};

/// Side of the square world, px.
pub const WORLD: f64 = 512.0;
/// Wall segments run between these coordinates ((5,5)-(506,506)), with this radius.
pub const WALL_LO: f64 = 5.0;
pub const WALL_HI: f64 = 506.0;
pub const WALL_RADIUS: f64 = 2.0;
/// Agent circle radius (0.375 x scale 40 in SWM).
pub const AGENT_RADIUS: f64 = 15.0;
/// Relative action: PD target = agent + ACTION_SCALE * a.
pub const ACTION_SCALE: f64 = 100.0;
/// PD gains and the physics substep.
pub const KP: f64 = 100.0;
pub const KV: f64 = 20.0;
pub const DT: f64 = 0.01;
/// Physics substeps per env step (1 / (dt * 10 Hz control)).
pub const SUBSTEPS: usize = 10;
pub const BLOCK_MASS: f64 = 1.0;
/// pymunk's `moment_for_poly` of the bar about the body origin, counted twice (SWM's T):
/// 2 x (120^2 + 30^2) / 12 + 2 x 15^2 = 3000.
pub const BLOCK_INERTIA: f64 = 3000.0;
/// Centre of gravity in the block's local frame: the *mean* of the two parts' centroids
/// ((0, 15) and (0, 75)), as SWM's `add_tee` sets it, not the area-weighted centroid (0, 37.5).
pub const BLOCK_COG: [f64; 2] = [0.0, 45.0];
/// The T's two boxes in the local frame, `[x0, y0, x1, y1]`: a 120x30 bar over a 30x90 stem.
pub const BLOCK_PARTS: [[f64; 4]; 2] = [[-60.0, 0.0, 60.0, 30.0], [-15.0, 30.0, 15.0, 120.0]];
/// The goal T drawn in every frame: origin (256, 256), angle pi/4.
pub const GOAL_POSE: [f64; 3] = [256.0, 256.0, PI / 4.0];
/// Success: the 4-vector (agent xy, block xy) within this distance of the goal's ...
pub const SUCCESS_DIST: f64 = 20.0;
/// ... and the wrapped block-angle difference below this.
pub const SUCCESS_ANGLE: f64 = PI / 9.0;
/// Reset ranges (SWM's variation spaces): agent start U(50, 450)^2, block U(100, 400)^2,
/// block angle U(-2pi, 2pi).
pub const AGENT_RESET: (f64, f64) = (50.0, 450.0);
pub const BLOCK_RESET: (f64, f64) = (100.0, 400.0);
/// Steps per collected episode at most.
pub const EPISODE_STEPS: usize = 200;

const NAME: &str = "pusht";
const STATE_DIM: usize = 7;
const STATE_COLUMNS: &[StateColumn] = &[StateColumn {
    name: "state",
    width: STATE_DIM,
}];

/// PushT's registry entry.
pub const SPEC: EnvSpec = EnvSpec {
    name: "pusht",
    make: || Box::new(PushT::new()),
    action_dim: 2,
    policies: &[
        PolicySpec {
            name: "expert",
            make: |seed| Box::new(PushTExpert::new(seed)),
        },
        PolicySpec {
            name: "weak",
            make: |seed| Box::new(PushTWeak::new(seed)),
        },
        PolicySpec {
            name: "random",
            make: |seed| Box::new(RandomPolicy::new(seed)),
        },
    ],
    episodes: Episodes { suite: 300, quick: 24 },
    file_aliases: &["pusht"],
    probes: &[
        Probe {
            name: "agent location",
            column: "state",
            offsets: &[0, 1],
            angle: false,
        },
        Probe {
            name: "block location",
            column: "state",
            offsets: &[2, 3],
            angle: false,
        },
        Probe {
            name: "block angle",
            column: "state",
            offsets: &[4],
            angle: true,
        },
    ],
};

/// The Push-T environment.
#[derive(Debug, Clone)]
pub struct PushT {
    scene: Scene,
    goal: [f64; STATE_DIM],
}

impl Default for PushT {
    fn default() -> Self {
        Self::new()
    }
}

/// `|a - b|` folded into [0, pi] (SWM's test with the T's full-turn symmetry).
pub fn angle_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).abs() % TAU;
    d.min(TAU - d)
}

/// SWM's `eval_state`: `||goal[:4] - cur[:4]|| < 20` and wrapped `|d angle| < pi/9`.
pub fn pusht_success(state: &[f64], goal: &[f64]) -> bool {
    let pos = (0..4).map(|i| (state[i] - goal[i]).powi(2)).sum::<f64>().sqrt();
    pos < SUCCESS_DIST && angle_distance(state[4], goal[4]) < SUCCESS_ANGLE
}

fn check_state(v: &[f32], what: &'static str) -> Result<[f64; STATE_DIM], EnvError> {
    crate::check_state(NAME, v, STATE_DIM, what)?;
    Ok(std::array::from_fn(|i| v[i] as f64))
}

impl PushT {
    pub fn new() -> Self {
        PushT {
            scene: Scene::new([256.0, 400.0], [0.0; 2], [400.0, 100.0], 0.0),
            goal: [256.0, 400.0, 256.0, 256.0, PI / 4.0, 0.0, 0.0],
        }
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The state in f64, SWM's layout.
    pub fn state_f64(&self) -> [f64; STATE_DIM] {
        let s = &self.scene;
        let o = s.block_origin();
        [
            s.agent[0],
            s.agent[1],
            o[0],
            o[1],
            s.block_angle.rem_euclid(TAU),
            s.agent_vel[0],
            s.agent_vel[1],
        ]
    }

    pub fn goal_f64(&self) -> [f64; STATE_DIM] {
        self.goal
    }

    /// SWM's `_set_state`: agent velocity and position, block angle then position, then one
    /// physics step of `DT` "to take effect" (so the agent moves by `v * DT` and overlaps are
    /// resolved). As in SWM's pymunk space, the block's hidden velocities and the contact
    /// cache carry over from before (see [`PushT::reset_to_f64`] for a fresh space).
    pub fn set_state_f64(&mut self, s: [f64; STATE_DIM]) {
        let fresh = Scene::new([s[0], s[1]], [s[5], s[6]], [s[2], s[3]], s[4]);
        self.scene = Scene {
            block_vel: self.scene.block_vel,
            block_omega: self.scene.block_omega,
            block_bias_vel: self.scene.block_bias_vel,
            block_bias_omega: self.scene.block_bias_omega,
            cached: std::mem::take(&mut self.scene.cached),
            ..fresh
        };
        self.scene.space_step(DT);
    }

    /// SWM's `reset` with `options = {state, goal_state}`: a fresh space, `_set_state(goal)`,
    /// then `_set_state(start)`; so whatever the goal pose's step left in the block (a push
    /// where the goal's agent overlaps it) acts on the start, as in the original.
    pub fn reset_to_f64(&mut self, start: [f64; STATE_DIM], goal: [f64; STATE_DIM]) {
        self.scene = Scene::new([0.0; 2], [0.0; 2], [0.0; 2], 0.0);
        self.set_state_f64(goal);
        self.set_state_f64(start);
        self.goal = goal;
    }

    fn sample_pose(rng: &mut ChaCha8Rng) -> [f64; STATE_DIM] {
        let a = AGENT_RESET;
        let b = BLOCK_RESET;
        [
            rng.random_range(a.0..a.1),
            rng.random_range(a.0..a.1),
            rng.random_range(b.0..b.1),
            rng.random_range(b.0..b.1),
            rng.random_range(-TAU..TAU),
            0.0,
            0.0,
        ]
    }
}

impl Env for PushT {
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

    /// SWM's reset: the start and the goal are drawn from the same variation ranges, then set
    /// as [`PushT::reset_to_f64`] does.
    fn reset(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = Self::sample_pose(&mut rng);
        let goal = Self::sample_pose(&mut rng);
        self.reset_to_f64(start, goal);
    }

    fn reset_to(&mut self, start: &[f32], goal: &[f32]) -> Result<(), EnvError> {
        let (start, goal) = (check_state(start, "state")?, check_state(goal, "goal state")?);
        self.reset_to_f64(start, goal);
        Ok(())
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
        self.scene.env_step([action[0] as f64, action[1] as f64]);
        Ok(StepInfo {
            success: pusht_success(&self.state_f64(), &self.goal),
        })
    }

    fn render_into(&self, img: &mut RgbImage) {
        render::render(&self.scene, img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        if state.len() != STATE_DIM || goal_state.len() != STATE_DIM {
            return false;
        }
        let s: Vec<f64> = state.iter().map(|&v| v as f64).collect();
        let g: Vec<f64> = goal_state.iter().map(|&v| v as f64).collect();
        pusht_success(&s, &g)
    }
}

#[cfg(test)]
mod tests;
