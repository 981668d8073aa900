//! Data policies for Push-T.
//!
//! The paper's data (replayed human demonstrations) cannot be obtained, so the default is a
//! scripted pushing expert. Each step it asks, for every candidate contact point on the T's
//! outline, how far a push there (into the block along the edge normal) would bring the block
//! toward its goal pose under the quasi-static contact law of the simulator (the pushed point
//! follows the agent; translation `d / (m k)` and rotation `(r x d) / (I k)` per px, with
//! `k = 1/m + (r x d)^2 / I`), picks the best, walks around the block to just behind that
//! point, and pushes. Once the block is at its goal pose it walks the agent to the goal's
//! agent position. Per episode it draws its push speed, rotation weight, replanning period
//! and action noise, so episodes differ in style.

use std::f64::consts::{PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::physics::{Scene, rotate};
use super::{ACTION_SCALE, AGENT_RADIUS, BLOCK_COG, BLOCK_INERTIA, BLOCK_MASS, BLOCK_PARTS};
use crate::{Env, Policy};

/// Points on the T's outer outline, in the local frame, with their outward normals.
fn contact_candidates() -> Vec<([f64; 2], [f64; 2])> {
    let mut out = Vec::new();
    let mut edge = |a: [f64; 2], b: [f64; 2], n: [f64; 2]| {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let count = (len / 10.0).floor().max(1.0) as usize;
        for i in 0..count {
            let t = (i as f64 + 0.5) / count as f64;
            out.push(([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], n));
        }
    };
    edge([-60.0, 0.0], [60.0, 0.0], [0.0, -1.0]);
    edge([-60.0, 0.0], [-60.0, 30.0], [-1.0, 0.0]);
    edge([60.0, 0.0], [60.0, 30.0], [1.0, 0.0]);
    edge([-60.0, 30.0], [-15.0, 30.0], [0.0, 1.0]);
    edge([15.0, 30.0], [60.0, 30.0], [0.0, 1.0]);
    edge([-15.0, 30.0], [-15.0, 120.0], [-1.0, 0.0]);
    edge([15.0, 30.0], [15.0, 120.0], [1.0, 0.0]);
    edge([-15.0, 120.0], [15.0, 120.0], [0.0, 1.0]);
    out
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

fn norm(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// Distance from a world point to the T (0 inside).
fn distance_to_block(scene: &Scene, p: [f64; 2]) -> f64 {
    let l = scene.world_to_block(p);
    BLOCK_PARTS
        .iter()
        .map(|&[x0, y0, x1, y1]| norm([l[0] - l[0].clamp(x0, x1), l[1] - l[1].clamp(y0, y1)]))
        .fold(f64::INFINITY, f64::min)
}

/// The relative action that makes the PD target `w` (norm capped at `cap`).
fn toward(agent: [f64; 2], w: [f64; 2], cap: f64) -> [f64; 2] {
    let a = [(w[0] - agent[0]) / ACTION_SCALE, (w[1] - agent[1]) / ACTION_SCALE];
    let n = norm(a);
    if n > cap { [a[0] * cap / n, a[1] * cap / n] } else { a }
}

/// Radius around the centre of gravity that clears the T (its farthest point is 84 px away)
/// with the agent and a margin.
const ORBIT: f64 = 112.0;
/// Gap between the agent's surface and the block when it lines up for a push.
const STANDOFF: f64 = 6.0;
/// The agent is at its pre-contact spot when this close to it.
const ARRIVED: f64 = 8.0;
/// Approach steps before the expert picks another contact.
const GIVE_UP: usize = 25;

#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Walking to the pre-contact point of candidate `i` for `n` steps so far.
    Approach(usize, usize),
    /// Pushing at candidate `i` for `left` more steps before replanning.
    Push(usize, usize),
    /// Block placed: walking the agent to its goal position.
    Park,
}

/// The scripted pushing expert (the default Push-T data policy).
pub struct PushTExpert {
    rng: ChaCha8Rng,
    candidates: Vec<([f64; 2], [f64; 2])>,
    phase: Phase,
    /// Per-episode style.
    push_speed: f64,
    rotation_weight: f64,
    replan_every: usize,
    noise: Normal<f64>,
}

impl PushTExpert {
    pub fn new(seed: u64) -> Self {
        let mut e = PushTExpert {
            rng: ChaCha8Rng::seed_from_u64(seed),
            candidates: contact_candidates(),
            phase: Phase::Park,
            push_speed: 0.4,
            rotation_weight: 60.0,
            replan_every: 6,
            noise: Normal::new(0.0, 0.1).expect("valid std"),
        };
        e.draw_style(seed);
        e
    }

    fn draw_style(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9057_7e57);
        self.push_speed = self.rng.random_range(0.25..0.6);
        self.rotation_weight = self.rng.random_range(40.0..90.0);
        self.replan_every = self.rng.random_range(3..10);
        let std = self.rng.random_range(0.02..0.12);
        self.noise = Normal::new(0.0, std).expect("valid std");
        self.phase = Phase::Park;
    }

    /// Predicted effect of pushing at candidate `i`: (push length in px, cost reduction in
    /// px^2) for the block errors `e` (centre of gravity) and `delta` (angle).
    fn evaluate(&self, scene: &Scene, i: usize, e: [f64; 2], delta: f64) -> (f64, f64) {
        let (p, n) = self.candidates[i];
        let rho2 = self.rotation_weight.powi(2);
        let q = scene.block_to_world(p);
        let nw = rotate(n, scene.block_angle);
        let d = [-nw[0], -nw[1]];
        let r = [q[0] - scene.block_cog[0], q[1] - scene.block_cog[1]];
        let rd = r[0] * d[1] - r[1] * d[0];
        let k = 1.0 / BLOCK_MASS + rd * rd / BLOCK_INERTIA;
        let t = [d[0] / (BLOCK_MASS * k), d[1] / (BLOCK_MASS * k)];
        let w = rd / (BLOCK_INERTIA * k);
        let denom = t[0] * t[0] + t[1] * t[1] + rho2 * w * w;
        let len = ((e[0] * t[0] + e[1] * t[1] + rho2 * delta * w) / denom).clamp(0.0, 80.0);
        let (e1, d1) = ([e[0] - len * t[0], e[1] - len * t[1]], delta - len * w);
        let cost0 = e[0] * e[0] + e[1] * e[1] + rho2 * delta * delta;
        (len, cost0 - (e1[0] * e1[0] + e1[1] * e1[1] + rho2 * d1 * d1))
    }

    /// The candidate with the largest (jittered) cost reduction.
    fn best_push(&mut self, scene: &Scene, e: [f64; 2], delta: f64, jitter: f64) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for i in 0..self.candidates.len() {
            // A pre-contact spot inside a concave corner of the T cannot hold the agent.
            if distance_to_block(scene, self.pre_contact(scene, i).0) < AGENT_RADIUS + STANDOFF - 1.0 {
                continue;
            }
            let gain = self.evaluate(scene, i, e, delta).1;
            let score = gain * (1.0 + jitter * self.rng.random_range(-1.0..1.0));
            if score > best.1 {
                best = (i, score);
            }
        }
        best.0
    }

    fn pre_contact(&self, scene: &Scene, i: usize) -> ([f64; 2], [f64; 2]) {
        let (p, n) = self.candidates[i];
        let q = scene.block_to_world(p);
        let nw = rotate(n, scene.block_angle);
        let off = AGENT_RADIUS + STANDOFF;
        ([q[0] + off * nw[0], q[1] + off * nw[1]], nw)
    }

    /// Next waypoint on the way to `target` that does not cut through the block: straight if
    /// the segment is clear, otherwise around the block on the orbit circle.
    fn route(scene: &Scene, agent: [f64; 2], target: [f64; 2]) -> [f64; 2] {
        let clear = (0..=8).all(|s| {
            let t = s as f64 / 8.0 * 0.85;
            let p = [
                agent[0] + t * (target[0] - agent[0]),
                agent[1] + t * (target[1] - agent[1]),
            ];
            distance_to_block(scene, p) > AGENT_RADIUS + 2.0
        });
        if clear {
            return target;
        }
        let c = scene.block_cog;
        let pa = (agent[1] - c[1]).atan2(agent[0] - c[0]);
        let pt = (target[1] - c[1]).atan2(target[0] - c[0]);
        let a = pa + wrap(pt - pa).clamp(-0.7, 0.7);
        [c[0] + ORBIT * a.cos(), c[1] + ORBIT * a.sin()]
    }

    /// Push at candidate `i` for a remaining push length `len`: into the block along the
    /// edge normal, plus a pull back onto the contact line.
    fn push_action(&self, scene: &Scene, i: usize, len: f64) -> [f64; 2] {
        let (pc, nw) = self.pre_contact(scene, i);
        let agent = scene.agent;
        let speed = (len / 50.0).clamp(0.08, self.push_speed);
        let d = [-nw[0], -nw[1]];
        let off = [pc[0] - agent[0], pc[1] - agent[1]];
        let along = off[0] * d[0] + off[1] * d[1];
        let lateral = [off[0] - along * d[0], off[1] - along * d[1]];
        [
            speed * d[0] + lateral[0] / ACTION_SCALE,
            speed * d[1] + lateral[1] / ACTION_SCALE,
        ]
    }

    /// The noise-free action for this step.
    fn plan(&mut self, scene: &Scene, goal: &[f32]) -> [f64; 2] {
        let agent = scene.agent;
        let goal_angle = goal[4] as f64;
        let gc = rotate(BLOCK_COG, goal_angle);
        let e = [
            goal[2] as f64 + gc[0] - scene.block_cog[0],
            goal[3] as f64 + gc[1] - scene.block_cog[1],
        ];
        let delta = wrap(goal_angle - scene.block_angle);
        let placed = norm(e) < 6.0 && delta.abs() < 0.08;
        let displaced = norm(e) > 14.0 || delta.abs() > 0.25;
        match self.phase {
            _ if placed => self.phase = Phase::Park,
            Phase::Park if displaced => self.phase = Phase::Approach(self.best_push(scene, e, delta, 0.3), 0),
            Phase::Push(i, left) => {
                let lost = distance_to_block(scene, agent) > AGENT_RADIUS + 2.0 * STANDOFF;
                let useful = self.evaluate(scene, i, e, delta).1 > 1.0;
                if lost || !useful {
                    self.phase = Phase::Approach(self.best_push(scene, e, delta, 0.3), 0);
                } else if left == 0 {
                    let best = self.best_push(scene, e, delta, 0.0);
                    self.phase = if best == i {
                        Phase::Push(i, self.replan_every)
                    } else {
                        Phase::Approach(best, 0)
                    };
                }
            }
            _ => {}
        }
        if let Phase::Approach(i, n) = self.phase {
            let (pc, _) = self.pre_contact(scene, i);
            if norm([pc[0] - agent[0], pc[1] - agent[1]]) < ARRIVED {
                self.phase = Phase::Push(i, self.replan_every);
            } else {
                // A spot not reached in time is given up for another (the jitter varies it).
                self.phase = if n > GIVE_UP {
                    Phase::Approach(self.best_push(scene, e, delta, 0.6), 0)
                } else {
                    Phase::Approach(i, n + 1)
                };
                return toward(agent, Self::route(scene, agent, pc), 1.0);
            }
        }
        match self.phase {
            Phase::Push(i, left) => {
                self.phase = Phase::Push(i, left.saturating_sub(1));
                let len = self.evaluate(scene, i, e, delta).0;
                self.push_action(scene, i, len)
            }
            _ => {
                let target = [goal[0] as f64, goal[1] as f64];
                toward(agent, Self::route(scene, agent, target), 1.0)
            }
        }
    }
}

impl Policy for PushTExpert {
    fn begin_episode(&mut self, _env: &dyn Env, seed: u64) {
        self.draw_style(seed);
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        let (s, g) = (env.state(), env.goal_state());
        let v: Vec<f64> = s.iter().map(|&x| x as f64).collect();
        let scene = Scene::new([v[0], v[1]], [v[5], v[6]], [v[2], v[3]], v[4]);
        let a = self.plan(&scene, &g);
        a.iter()
            .map(|&x| (x + self.noise.sample(&mut self.rng)).clamp(-1.0, 1.0) as f32)
            .collect()
    }
}

/// stable-worldmodel's `WeakPolicy`: a uniform random relative action whose PD target is
/// clipped to the square of +-100 px around the block's position, then back to [-1, 1].
pub struct PushTWeak {
    rng: ChaCha8Rng,
}

/// Half-side of the square around the block that the weak policy's targets stay in.
pub const WEAK_CONSTRAINT: f64 = 100.0;

impl PushTWeak {
    pub fn new(seed: u64) -> Self {
        PushTWeak {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The weak policy's rule for one uniform draw `u` in [-1, 1]^2.
    pub fn action(agent: [f64; 2], block: [f64; 2], u: [f64; 2]) -> [f64; 2] {
        std::array::from_fn(|i| {
            let target = (agent[i] + u[i] * ACTION_SCALE).clamp(block[i] - WEAK_CONSTRAINT, block[i] + WEAK_CONSTRAINT);
            ((target - agent[i]) / ACTION_SCALE).clamp(-1.0, 1.0)
        })
    }
}

impl Policy for PushTWeak {
    fn begin_episode(&mut self, _env: &dyn Env, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3ea4_5eed);
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        let s = env.state();
        let u = [self.rng.random_range(-1.0..=1.0), self.rng.random_range(-1.0..=1.0)];
        let a = Self::action([s[0] as f64, s[1] as f64], [s[2] as f64, s[3] as f64], u);
        a.iter().map(|&x| x as f32).collect()
    }
}
