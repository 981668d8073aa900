//! OGBench's Markov pick-and-place oracle (`CubeMarkovOracle`) with the action noise of
//! stable-worldmodel's `ExpertPolicy` (its Cube data policy), for the MuJoCo Cube.
//!
//! Decided afresh each step from the state: move above the cube (open), down to it, close,
//! lift, carry above the target, lower, open, rise, then go to a random final pose; the
//! subtask is done once there (or after 200 steps), and the next target is drawn as
//! `set_new_target` draws it. The first target is the env's own (the marker in the state), as
//! in the original, where the reset sets the target the oracle then pursues; later targets
//! are the oracle's, since a policy here only reads the env: fresh ones, as OGBench's
//! `set_new_target` draws them (policy `oracle`), or the episode's first target again, as
//! stable-worldmodel's port does (its `set_new_target` reuses the goal its reset drew, so after
//! the first placement the cube stays where it is; policy `oracle-swm`). Per episode a noise scale
//! xi ~ U(0, 0.1) is drawn; every action gets Gaussian noise of standard deviations
//! [xi, xi, xi, 3 xi, 10 xi] and is clipped to [-1, 1].

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::cube::{ARM_BOX, CUBE_POS, CUBE_Z, OBJECT_BOX, PROPRIO, STATE_DIM, TARGET};
use super::lie::So3;
use crate::{Env, Policy};

/// Gains from pose error to action.
const GAIN_POS: f64 = 5.0;
const GAIN_YAW: f64 = 3.0;
/// Position errors shorter than this are stretched to it (`min_norm`).
const MIN_NORM: f64 = 0.4;
/// Approach and carry height above the cube (m), and the height counted as lifted.
const ABOVE_OFFSET: f64 = 0.18;
const ABOVE_THRESHOLD: f64 = 0.16;
/// A subtask ends after this many steps even if unfinished.
const MAX_STEP: usize = 200;
/// Upper end of the per-episode noise scale (`action_noise`).
pub const MAX_NOISE: f64 = 0.1;

/// What the oracle reads from a state.
struct View {
    eff: [f64; 3],
    eff_yaw: f64,
    contact: f64,
    block: [f64; 3],
    block_yaw: f64,
}

impl View {
    fn of(s: &[f32]) -> View {
        let f = |i: usize| s[i] as f64;
        let quat = So3(std::array::from_fn(|i| f(CUBE_POS + 3 + i)));
        View {
            eff: [f(PROPRIO), f(PROPRIO + 1), f(PROPRIO + 2)],
            eff_yaw: f(PROPRIO + 3),
            contact: f(PROPRIO + 5),
            block: [f(CUBE_POS), f(CUBE_POS + 1), f(CUBE_POS + 2)],
            block_yaw: quat.yaw(),
        }
    }
}

/// The oracle and its current subtask.
pub struct CubeMjOracle {
    rng: ChaCha8Rng,
    xi: f64,
    target: [f64; 3],
    target_yaw: f64,
    final_pos: [f64; 3],
    final_yaw: f64,
    step: usize,
    /// Later subtasks reuse the first target (stable-worldmodel's `set_new_target`).
    repeat_target: bool,
    first_target: ([f64; 3], f64),
    /// Completed subtasks this episode (for measurements).
    pub placements: usize,
}

impl CubeMjOracle {
    /// OGBench's oracle: a fresh target after each placement.
    pub fn new(seed: u64) -> Self {
        Self::with_targets(seed, false)
    }

    /// stable-worldmodel's data policy: every later subtask has the episode's first target.
    pub fn swm(seed: u64) -> Self {
        Self::with_targets(seed, true)
    }

    fn with_targets(seed: u64, repeat_target: bool) -> Self {
        CubeMjOracle {
            rng: ChaCha8Rng::seed_from_u64(seed),
            xi: 0.0,
            target: [0.425, 0.0, CUBE_Z],
            target_yaw: 0.0,
            final_pos: [0.425, 0.0, 0.275],
            final_yaw: 0.0,
            step: 0,
            repeat_target,
            first_target: ([0.425, 0.0, CUBE_Z], 0.0),
            placements: 0,
        }
    }

    /// This episode's noise scale.
    pub fn noise_scale(&self) -> f64 {
        self.xi
    }

    /// The current subtask's target (cube centre).
    pub fn target(&self) -> [f64; 3] {
        self.target
    }

    /// A new subtask: OGBench's oracle `reset` (final pose) for the given target.
    fn begin_subtask(&mut self, target: [f64; 3], target_yaw: f64) {
        self.target = target;
        self.target_yaw = target_yaw;
        self.final_pos = std::array::from_fn(|i| self.rng.random_range(ARM_BOX[0][i]..ARM_BOX[1][i]));
        self.final_yaw = self.rng.random_range(-PI..PI);
        self.step = 0;
    }

    /// `set_new_target` of a single cube: xy uniform in the target box, on the table, a
    /// uniform yaw.
    fn new_target(&mut self) {
        if self.repeat_target {
            let (target, yaw) = self.first_target;
            self.begin_subtask(target, yaw);
            return;
        }
        let x = self.rng.random_range(OBJECT_BOX[0][0]..OBJECT_BOX[1][0]);
        let y = self.rng.random_range(OBJECT_BOX[0][1]..OBJECT_BOX[1][1]);
        let yaw = self.rng.random_range(0.0..2.0 * PI);
        self.begin_subtask([x, y, CUBE_Z], So3::from_z(yaw).yaw());
    }

    /// The noiseless action, and whether the subtask is finished (OGBench's phases 1-9).
    fn plan(&mut self, v: &View) -> ([f64; 5], bool) {
        let block_yaw = shortest_yaw(v.eff_yaw, v.block_yaw);
        let target_yaw = shortest_yaw(v.eff_yaw, self.target_yaw);
        let (eff, block, target) = (v.eff, v.block, self.target);
        let closed = v.contact > 0.5;
        let open = v.contact < 0.1;
        let above = eff[2] > ABOVE_THRESHOLD;
        let xy_aligned = dist(&block[..2], &eff[..2]) <= 0.04;
        let pos_aligned = dist(&block, &eff) <= 0.02;
        let target_xy_aligned = dist(&target[..2], &block[..2]) <= 0.04;
        let target_pos_aligned = dist(&target, &block) <= 0.02;
        let final_aligned = dist(&self.final_pos, &eff) <= 0.04;
        let up = |p: [f64; 3], dz: f64| [p[0], p[1], p[2] + dz];
        let (goal, yaw_err, grip) = if !target_pos_aligned {
            if !xy_aligned {
                (up(block, ABOVE_OFFSET), block_yaw - v.eff_yaw, -1.0)
            } else if !pos_aligned {
                (block, block_yaw - v.eff_yaw, -1.0)
            } else if !closed {
                (block, block_yaw - v.eff_yaw, 1.0)
            } else if !above && !target_xy_aligned {
                ([block[0], block[1], ABOVE_OFFSET * 2.0], target_yaw - block_yaw, 1.0)
            } else if above && !target_xy_aligned {
                (up(target, ABOVE_OFFSET), target_yaw - block_yaw, 1.0)
            } else {
                (target, target_yaw - block_yaw, 1.0)
            }
        } else if !open {
            (target, target_yaw - block_yaw, -1.0)
        } else if !above {
            (
                [block[0], block[1], ABOVE_THRESHOLD * 2.0],
                self.final_yaw - v.eff_yaw,
                -1.0,
            )
        } else {
            (self.final_pos, self.final_yaw - v.eff_yaw, -1.0)
        };
        let diff = shape_diff([goal[0] - eff[0], goal[1] - eff[1], goal[2] - eff[2]]);
        let a = [
            diff[0] * GAIN_POS,
            diff[1] * GAIN_POS,
            diff[2] * GAIN_POS,
            yaw_err * GAIN_YAW,
            grip,
        ];
        self.step += 1;
        let done = (target_pos_aligned && final_aligned) || self.step == MAX_STEP;
        (a.map(|x| x.clamp(-1.0, 1.0)), done)
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Stretches a position error shorter than `min_norm` to it, keeping its direction.
fn shape_diff(d: [f64; 3]) -> [f64; 3] {
    let n = dist(&d, &[0.0; 3]);
    if n >= MIN_NORM {
        d
    } else {
        d.map(|x| x / (n + 1e-6) * MIN_NORM)
    }
}

/// The yaw among the cube's quarter-turn symmetries of `obj` nearest to `eff`.
fn shortest_yaw(eff: f64, obj: f64) -> f64 {
    (-4..=4)
        .map(|i| i as f64 * 2.0 * PI / 4.0 + obj)
        .min_by(|a, b| (eff - a).abs().total_cmp(&(eff - b).abs()))
        .unwrap_or(obj)
}

impl Policy for CubeMjOracle {
    fn begin_episode(&mut self, env: &dyn Env, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x000c_0be0_0a1e_u64);
        self.xi = self.rng.random_range(0.0..MAX_NOISE);
        self.placements = 0;
        let s = env.state();
        if s.len() == STATE_DIM {
            let f = |i: usize| s[i] as f64;
            let quat = So3(std::array::from_fn(|i| f(TARGET + 3 + i)));
            self.first_target = ([f(TARGET), f(TARGET + 1), f(TARGET + 2)], quat.yaw());
            let (target, yaw) = self.first_target;
            self.begin_subtask(target, yaw);
        } else {
            self.new_target();
        }
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        let s = env.state();
        if s.len() != STATE_DIM {
            return vec![0.0; 5];
        }
        let (a, done) = self.plan(&View::of(&s));
        let noisy = crate::policy::expert_noise(&a, self.xi, &mut self.rng);
        if done {
            self.placements += 1;
            self.new_target();
        }
        noisy
    }
}

#[cfg(test)]
mod tests {
    use super::{shape_diff, shortest_yaw};
    use std::f64::consts::PI;

    #[test]
    fn short_errors_are_stretched_and_yaws_wrap_to_the_nearest_face() {
        let d = shape_diff([0.03, 0.0, -0.04]);
        assert!(((d[0] * d[0] + d[2] * d[2]).sqrt() - 0.4).abs() < 1e-5 && d[0] > 0.0 && d[2] < 0.0);
        assert_eq!(shape_diff([0.5, 0.0, 0.0]), [0.5, 0.0, 0.0]);
        assert!((shortest_yaw(0.1, PI) - 0.0).abs() < 1e-12);
        assert!((shortest_yaw(-1.4, 0.3) - (0.3 - PI / 2.0)).abs() < 1e-12);
        assert!((shortest_yaw(3.0, -3.0) - (-3.0 + 2.0 * PI)).abs() < 1e-12);
    }
}
