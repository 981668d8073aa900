//! The Push-T scene and its contact solver (docs/model.md §4), written to behave as pymunk does with
//! stable-worldmodel's settings.
//!
//! Why our own solver rather than `rapier2d`: with `space.damping = 0` pymunk *zeroes* every
//! dynamic body's velocity at the start of each step (`v *= damping^dt`), and the velocity the
//! block then gets comes only from that step's hard, inelastic, frictionless contact impulses
//! (sequential impulses, 10 iterations, Baumgarte-style bias velocities that are not kept).
//! Rapier's soft contacts, its damping law `v /= 1 + c dt` and its internal substeps cannot
//! express "stops the moment contact ends" exactly, while the scene here is one kinematic
//! circle, one two-box body and four axis-aligned walls, so the narrow phase is a few lines.
//!
//! One [`Scene::space_step`] follows Chipmunk's `cpSpaceStep`: integrate positions with the
//! current velocities plus the bias velocities of the last solve (then drop those), detect
//! contacts at the new positions, zero the block's velocity (damping 0), apply the impulses
//! cached from the last step to contacts that persist (warm start), then run the sequential
//! impulses. The agent is kinematic (infinite mass, its velocity set by the PD rule) and never
//! touches the static walls. What is not reproduced: the order in which Chipmunk's spatial
//! index hands over simultaneous contacts (sequential impulses depend on it when several
//! touch at once); `tests/replay_reference.rs` bounds the resulting difference.

use super::{
    AGENT_RADIUS, BLOCK_COG, BLOCK_INERTIA, BLOCK_MASS, BLOCK_PARTS, DT, KP, KV, SUBSTEPS, WALL_HI, WALL_LO,
    WALL_RADIUS,
};

/// pymunk's default solver iterations.
const ITERATIONS: usize = 10;
/// Chipmunk's default `collision_slop`: penetration tolerated without correction.
const SLOP: f64 = 0.1;
/// Chipmunk's default `collision_bias` = (1 - 0.1)^60: 10% of the overlap left per 1/60 s.
fn bias_coef(dt: f64) -> f64 {
    1.0 - 0.9f64.powf(60.0).powf(dt)
}

pub(crate) fn rotate(v: [f64; 2], angle: f64) -> [f64; 2] {
    let (s, c) = angle.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Which pair of features touches: Chipmunk's arbiter (shape pair) and contact hash in one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ContactId {
    /// The agent circle against part `0` of the T (one contact per pair).
    Agent(usize),
    /// Corner `1` of part `0` against wall `2`.
    Wall(usize, usize, usize),
}

impl ContactId {
    /// The arbiter: contacts of one shape pair share it (walls: part and wall, any corner).
    fn arbiter(self) -> ContactId {
        match self {
            ContactId::Wall(part, _, wall) => ContactId::Wall(part, 0, wall),
            agent => agent,
        }
    }
}

/// One contact acting on the block.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Contact {
    id: ContactId,
    /// Contact point relative to the block's centre of gravity (world axes).
    r: [f64; 2],
    /// Unit direction in which the block must move to separate.
    n: [f64; 2],
    /// Overlap depth (> 0).
    depth: f64,
    /// Velocity of the other body at the contact (the agent's, or zero for a wall).
    other_vel: [f64; 2],
}

/// Bodies of the Push-T world in 512-px pixel coordinates (x right, y down).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub agent: [f64; 2],
    pub agent_vel: [f64; 2],
    /// World position of the block's centre of gravity (not its origin; see [`Scene::block_origin`]).
    pub block_cog: [f64; 2],
    pub block_angle: f64,
    /// The block's velocity from the last contact solve (hidden state, as in pymunk's body).
    pub block_vel: [f64; 2],
    pub block_omega: f64,
    /// Position-correction (bias) velocities of the last solve, applied at the next position
    /// update and then dropped, as Chipmunk does (hidden state).
    pub block_bias_vel: [f64; 2],
    pub block_bias_omega: f64,
    /// The accumulated normal impulse of every contact of the last step (Chipmunk's `jnAcc`),
    /// for the warm start of contacts that persist.
    pub(crate) cached: Vec<(ContactId, f64)>,
}

impl Scene {
    /// A scene with the block's local origin at `block_origin` (pymunk's `body.position`).
    pub fn new(agent: [f64; 2], agent_vel: [f64; 2], block_origin: [f64; 2], block_angle: f64) -> Self {
        let mut s = Scene {
            agent,
            agent_vel,
            block_cog: [0.0; 2],
            block_angle,
            block_vel: [0.0; 2],
            block_omega: 0.0,
            block_bias_vel: [0.0; 2],
            block_bias_omega: 0.0,
            cached: Vec::new(),
        };
        s.set_block_pose(block_origin, block_angle);
        s
    }

    /// pymunk's `body.position`: where the block's local origin (mid-top of the bar) is.
    pub fn block_origin(&self) -> [f64; 2] {
        let c = rotate(BLOCK_COG, self.block_angle);
        [self.block_cog[0] - c[0], self.block_cog[1] - c[1]]
    }

    /// Places the block's origin at `origin` with `angle` (SWM sets the angle, then the position).
    pub fn set_block_pose(&mut self, origin: [f64; 2], angle: f64) {
        self.block_angle = angle;
        let c = rotate(BLOCK_COG, angle);
        self.block_cog = [origin[0] + c[0], origin[1] + c[1]];
    }

    /// World point of a point given in the block's local frame.
    pub fn block_to_world(&self, local: [f64; 2]) -> [f64; 2] {
        let o = self.block_origin();
        let v = rotate(local, self.block_angle);
        [o[0] + v[0], o[1] + v[1]]
    }

    /// The block's local frame coordinates of a world point.
    pub fn world_to_block(&self, world: [f64; 2]) -> [f64; 2] {
        let o = self.block_origin();
        rotate([world[0] - o[0], world[1] - o[1]], -self.block_angle)
    }

    /// One env step: target = agent + 100 a (not clipped), then 10 substeps of the PD rule
    /// `v += (KP (target - p) - KV v) dt`, each followed by a physics step.
    pub fn env_step(&mut self, action: [f64; 2]) {
        let target = [
            self.agent[0] + super::ACTION_SCALE * action[0],
            self.agent[1] + super::ACTION_SCALE * action[1],
        ];
        for _ in 0..SUBSTEPS {
            for (i, t) in target.iter().enumerate() {
                let acc = KP * (t - self.agent[i]) - KV * self.agent_vel[i];
                self.agent_vel[i] += acc * DT;
            }
            self.space_step(DT);
        }
    }

    /// One pymunk `space.step(dt)`.
    pub fn space_step(&mut self, dt: f64) {
        for i in 0..2 {
            self.agent[i] += self.agent_vel[i] * dt;
            self.block_cog[i] += (self.block_vel[i] + self.block_bias_vel[i]) * dt;
        }
        self.block_angle += (self.block_omega + self.block_bias_omega) * dt;
        let contacts = self.contacts();
        self.block_vel = [0.0; 2];
        self.block_omega = 0.0;
        let (bias_v, bias_w) = self.solve(&contacts, dt);
        self.block_bias_vel = bias_v;
        self.block_bias_omega = bias_w;
    }

    /// All contacts on the block: agent circle against each box, box corners against walls.
    pub(crate) fn contacts(&self) -> Vec<Contact> {
        let mut out = Vec::with_capacity(8);
        let local_agent = self.world_to_block(self.agent);
        for (p, part) in BLOCK_PARTS.into_iter().enumerate() {
            if let Some((point, n_local, depth)) = circle_box(local_agent, AGENT_RADIUS, part) {
                let w = self.block_to_world(point);
                out.push(Contact {
                    id: ContactId::Agent(p),
                    r: [w[0] - self.block_cog[0], w[1] - self.block_cog[1]],
                    n: rotate(n_local, self.block_angle),
                    depth,
                    other_vel: self.agent_vel,
                });
            }
            let [x0, y0, x1, y1] = part;
            for (k, corner) in [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].into_iter().enumerate() {
                let w = self.block_to_world(corner);
                let r = [w[0] - self.block_cog[0], w[1] - self.block_cog[1]];
                let (lo, hi) = (WALL_LO + WALL_RADIUS, WALL_HI - WALL_RADIUS);
                let mut push = |wall: usize, n: [f64; 2], depth: f64| {
                    if depth > 0.0 {
                        out.push(Contact {
                            id: ContactId::Wall(p, k, wall),
                            r,
                            n,
                            depth,
                            other_vel: [0.0; 2],
                        });
                    }
                };
                push(0, [1.0, 0.0], lo - w[0]);
                push(1, [-1.0, 0.0], w[0] - hi);
                push(2, [0.0, 1.0], lo - w[1]);
                push(3, [0.0, -1.0], w[1] - hi);
            }
        }
        out
    }

    /// Sequential impulses on the block velocity (zero on entry), warm-started from the last
    /// step's impulses of contacts whose shape pair touched then too (Chipmunk skips the warm
    /// start on an arbiter's first step); returns the bias (position-correction) velocity.
    fn solve(&mut self, contacts: &[Contact], dt: f64) -> ([f64; 2], f64) {
        let (inv_m, inv_i) = (1.0 / BLOCK_MASS, 1.0 / BLOCK_INERTIA);
        let k: Vec<f64> = contacts
            .iter()
            .map(|c| inv_m + cross(c.r, c.n).powi(2) * inv_i)
            .collect();
        let target_bias: Vec<f64> = contacts
            .iter()
            .map(|c| bias_coef(dt) * (c.depth - SLOP).max(0.0) / dt)
            .collect();
        let cached = std::mem::take(&mut self.cached);
        let persists = |id: ContactId| cached.iter().any(|(c, _)| c.arbiter() == id.arbiter());
        let mut jn: Vec<f64> = contacts
            .iter()
            .map(|c| match cached.iter().find(|(id, _)| *id == c.id) {
                Some(&(_, j)) if persists(c.id) => j,
                _ => 0.0,
            })
            .collect();
        for (c, &j) in contacts.iter().zip(&jn) {
            let rn = cross(c.r, c.n);
            self.block_vel[0] += j * c.n[0] * inv_m;
            self.block_vel[1] += j * c.n[1] * inv_m;
            self.block_omega += j * rn * inv_i;
        }
        let mut jb = vec![0.0; contacts.len()];
        let (mut bias_v, mut bias_w) = ([0.0f64; 2], 0.0f64);
        let point_vel = |v: [f64; 2], w: f64, r: [f64; 2]| [v[0] - w * r[1], v[1] + w * r[0]];
        for _ in 0..ITERATIONS {
            for (i, c) in contacts.iter().enumerate() {
                let rn = cross(c.r, c.n);
                // Bias impulse.
                let vb = dot(point_vel(bias_v, bias_w, c.r), c.n);
                let new = (jb[i] + (target_bias[i] - vb) / k[i]).max(0.0);
                let d = new - jb[i];
                jb[i] = new;
                bias_v[0] += d * c.n[0] * inv_m;
                bias_v[1] += d * c.n[1] * inv_m;
                bias_w += d * rn * inv_i;
                // Normal impulse: inelastic, so the target relative normal velocity is 0.
                let pv = point_vel(self.block_vel, self.block_omega, c.r);
                let vrel = dot([pv[0] - c.other_vel[0], pv[1] - c.other_vel[1]], c.n);
                let new = (jn[i] - vrel / k[i]).max(0.0);
                let d = new - jn[i];
                jn[i] = new;
                self.block_vel[0] += d * c.n[0] * inv_m;
                self.block_vel[1] += d * c.n[1] * inv_m;
                self.block_omega += d * rn * inv_i;
            }
        }
        self.cached = contacts.iter().zip(jn).map(|(c, j)| (c.id, j)).collect();
        (bias_v, bias_w)
    }
}

/// Circle (centre `c`, radius `r`, block-local frame) against the box `[x0, y0, x1, y1]`:
/// (contact point on the box, direction the box must move, depth), if they overlap.
fn circle_box(c: [f64; 2], r: f64, b: [f64; 4]) -> Option<([f64; 2], [f64; 2], f64)> {
    let [x0, y0, x1, y1] = b;
    let q = [c[0].clamp(x0, x1), c[1].clamp(y0, y1)];
    let d = [q[0] - c[0], q[1] - c[1]];
    let dist = dot(d, d).sqrt();
    if dist > 1e-12 {
        return (dist < r).then(|| (q, [d[0] / dist, d[1] / dist], r - dist));
    }
    // Centre inside the box: leave through the nearest face.
    let faces = [
        (c[0] - x0, [1.0, 0.0], [x0, c[1]]),
        (x1 - c[0], [-1.0, 0.0], [x1, c[1]]),
        (c[1] - y0, [0.0, 1.0], [c[0], y0]),
        (y1 - c[1], [0.0, -1.0], [c[0], y1]),
    ];
    let (gap, n, p) = faces.into_iter().min_by(|a, b| a.0.total_cmp(&b.0))?;
    Some((p, n, r + gap))
}
