//! OGBench's Markov oracle for pick-and-place (`CubeMarkovOracle`), the data policy.
//!
//! Closed loop, decided afresh each step from the state: go above the cube (open), descend,
//! close, lift, carry above the target, descend, open, rise; once risen above a placed cube
//! the subtask is done and a new target is drawn in the cube box. As in OGBench's data
//! collection the targets are the oracle's own, not the episode's goal: collection stops an
//! episode at success, and a 200-step episode should hold several placements. Per episode a noise scale xi ~ U(0, 0.1) is drawn and every action
//! gets Gaussian noise with standard deviations [xi, xi, xi, 3 xi, 10 xi], then is clipped.

use std::f64::consts::FRAC_PI_2;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::physics::CUBE_HALF;
use super::{CUBE_BOX, Grasp, STATE_DIM, Scene};
use crate::{Env, Policy};

/// Height of the approach and carry poses above the cube's centre (m).
pub const ABOVE: f64 = 0.18;
/// The hand counts as lifted above this pinch height (m).
pub const ABOVE_THRESHOLD: f64 = 0.16;
/// Proportional gains from pose error to action (OGBench's 10 for position, 3 for yaw).
pub const POS_GAIN: f64 = 10.0;
pub const YAW_GAIN: f64 = 3.0;
/// Position actions shorter than this are scaled up to it (OGBench's `min_norm`).
pub const MIN_NORM: f64 = 0.4;
/// Upper end of the per-episode noise scale.
pub const MAX_NOISE: f64 = 0.1;
/// Alignment tolerances (m): hand over the cube, hand at the cube, cube over the target,
/// cube at the target, hand back above the target.
const XY_TOL: f64 = 0.012;
const POS_TOL: f64 = 0.012;
const TARGET_XY_TOL: f64 = 0.02;
const TARGET_POS_TOL: f64 = 0.02;
const RISEN_TOL: f64 = 0.04;

/// The Markov pick-and-place oracle with per-episode action noise.
pub struct CubeOracle {
    rng: ChaCha8Rng,
    xi: f64,
    target: [f64; 2],
    /// Completed placements this episode (for measurements).
    pub placements: usize,
}

impl CubeOracle {
    pub fn new(seed: u64) -> Self {
        CubeOracle {
            rng: ChaCha8Rng::seed_from_u64(seed),
            xi: 0.0,
            target: [0.425, 0.0],
            placements: 0,
        }
    }

    /// Current placement target (cube centre xy).
    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    /// This episode's noise scale xi.
    pub fn noise_scale(&self) -> f64 {
        self.xi
    }

    /// The noiseless action for `scene`, and whether the current placement is finished.
    pub fn plan(&self, scene: &Scene) -> ([f64; 5], bool) {
        let (eff, cube) = (scene.hand.pos, scene.cube.pos);
        let tgt = [self.target[0], self.target[1], CUBE_HALF];
        let dist =
            |a: [f64; 3], b: [f64; 3], n: usize| -> f64 { (0..n).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt() };
        let above = |p: [f64; 3]| [p[0], p[1], p[2] + ABOVE];
        let holding = scene.grasp == Grasp::Held;
        let yaw_err = {
            // The cube looks the same every quarter turn: align to the nearest face.
            let e = super::physics::cube_yaw(scene.cube.quat) - scene.hand.yaw;
            e - FRAC_PI_2 * (e / FRAC_PI_2).round()
        };
        let (goal, grip, yaw, done) = if dist(cube, tgt, 3) <= TARGET_POS_TOL && !holding {
            if scene.hand.opening > 0.1 {
                (eff, -1.0, 0.0, false)
            } else {
                let up = above(tgt);
                (up, -1.0, 0.0, dist(eff, up, 3) <= RISEN_TOL)
            }
        } else if holding {
            if dist(cube, tgt, 3) <= TARGET_POS_TOL {
                (eff, -1.0, 0.0, false)
            } else if dist(cube, tgt, 2) > TARGET_XY_TOL {
                if eff[2] < ABOVE_THRESHOLD && dist(cube, tgt, 2) > 0.05 {
                    ([eff[0], eff[1], tgt[2] + ABOVE], 1.0, 0.0, false)
                } else {
                    (above(tgt), 1.0, 0.0, false)
                }
            } else {
                // Descend so the cube (not the hand) lands on the target.
                let off = [eff[0] - cube[0], eff[1] - cube[1], eff[2] - cube[2]];
                ([tgt[0] + off[0], tgt[1] + off[1], tgt[2] + off[2]], 1.0, 0.0, false)
            }
        } else if dist(cube, eff, 2) > XY_TOL {
            (above(cube), -1.0, yaw_err, false)
        } else if dist(cube, eff, 3) > POS_TOL {
            (cube, -1.0, yaw_err, false)
        } else {
            (eff, 1.0, yaw_err, false)
        };
        let mut a = [0.0; 5];
        for i in 0..3 {
            a[i] = POS_GAIN * (goal[i] - eff[i]);
        }
        let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        if norm > 0.01 && norm < MIN_NORM {
            for v in &mut a[..3] {
                *v *= MIN_NORM / norm;
            }
        }
        a[3] = YAW_GAIN * yaw;
        a[4] = grip;
        (a.map(|v| v.clamp(-1.0, 1.0)), done)
    }

    fn new_target(&mut self) {
        self.target = [
            self.rng.random_range(CUBE_BOX[0][0]..CUBE_BOX[1][0]),
            self.rng.random_range(CUBE_BOX[0][1]..CUBE_BOX[1][1]),
        ];
    }
}

impl Policy for CubeOracle {
    fn begin_episode(&mut self, _env: &dyn Env, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x000c_0be0_ac1e_u64);
        self.xi = self.rng.random_range(0.0..MAX_NOISE);
        self.placements = 0;
        self.new_target();
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        let state = env.state();
        if state.len() != STATE_DIM {
            return vec![0.0; 5];
        }
        let (a, done) = self.plan(&Scene::from_state(&state));
        if done {
            self.placements += 1;
            self.new_target();
        }
        crate::policy::expert_noise(&a, self.xi, &mut self.rng)
    }
}
