//! Closed-form dynamics of dm_control's `reacher.xml` (docs/model.md §4).
//!
//! # Derivation
//! Geoms (density rho = 1000, radius r = 0.01): the arm body holds a capsule from the
//! shoulder along its x axis of length l1 = 0.12; the hand body (at 0.12 on the arm) holds a
//! capsule of length 0.10 and, welded to it, the finger body with a sphere at 0.12. MuJoCo's
//! inertia of a capsule of cylinder length L, about its centre and an axis across it, is
//! `m_c (3 r^2 + L^2) / 12 + m_s (2 r^2 / 5 + L^2 / 4 + 3 r L / 8)` with
//! `m_c = rho pi r^2 L` (cylinder) and `m_s = rho 4/3 pi r^3` (the two hemispheres); a
//! sphere has `2/5 m_s r^2`. So link 1 has mass m1, centre of mass c1 = 0.06 on its axis and
//! inertia I1 about it; link 2 (hand capsule + finger) has mass m2, centre of mass c2 on its
//! axis (mass-weighted 0.05 and 0.12) and inertia I2 about it (parallel axis for both parts).
//!
//! With q1 the shoulder angle and q2 the wrist angle (relative), the link-2 centre of mass is
//! at `l1 e(q1) + c2 e(q1 + q2)`; its kinetic energy plus link 1's gives
//! `T = 1/2 qdot^T M(q) qdot` with
//! ```text
//! M11 = I1 + m1 c1^2 + I2 + m2 (l1^2 + c2^2 + 2 l1 c2 cos q2)
//! M12 = I2 + m2 (c2^2 + l1 c2 cos q2)
//! M22 = I2 + m2 c2^2
//! ```
//! and, with `h = m2 l1 c2 sin q2`, the Coriolis/centrifugal forces (Christoffel symbols of M)
//! `c(q, qdot) = [-h (2 qdot1 qdot2 + qdot2^2), h qdot1^2]`. Gravity acts along -z, parallel
//! to both hinge axes, so it does no work; contacts are disabled.
//! Equation of motion: `M qddot + c = gear u - D qdot`, gear 0.05, D = 0.01 I.
//!
//! MuJoCo's `Euler` integrator treats the damping implicitly: it solves
//! `(M + dt D) qddot = gear u - D qdot - c`, then `qdot += dt qddot` and `q += dt qdot` with the
//! new velocity (semi-implicit), dt = 0.02.
//!
//! # The wrist limit
//! The wrist's +-160 degree range is MuJoCo's soft joint-limit constraint with the default
//! `solref` (0.02, 1) and `solimp` (0.9, 0.95, 0.001, 0.5, 2), which reacher.xml keeps: the
//! wrist may pass the limit by a few degrees and is pushed back by a spring-damper, so we do
//! what MuJoCo does for one active constraint rather than a hard stop. With the wrist past the
//! limit by `r` (`dist` = -r < 0, Jacobian J = +-1 on the wrist):
//! ```text
//! d    = impedance(|dist| / width)  (solimp's sigmoid between 0.9 and 0.95)
//! R    = (1 - d) / d * invweight0   (invweight0: the wrist's (M^-1)_22 at qpos0)
//! tau  = max(0.02, 2 dt)            (MuJoCo's "refsafe": the time constant is at least 2 dt)
//! aref = -2 / (dmax tau) J qdot - d / (dmax tau)^2 dist     (dampratio 1, dmax = 0.95)
//! f    = max(0, (aref - J a0) / (A + R)),   A = J M^-1 J^T,  a0 = M^-1 qfrc_smooth
//! ```
//! and the constraint's generalised force `J^T f` joins the smooth forces before the implicit
//! damping solve, as MuJoCo's Euler step adds `qfrc_constraint`. One constraint makes the
//! solver's problem one-dimensional, so this is its exact solution.

use std::f64::consts::PI;

/// Link lengths: shoulder to wrist, wrist to finger centre.
pub const ARM_LENGTH: f64 = 0.12;
pub const HAND_LENGTH: f64 = 0.10;
pub const FINGER_OFFSET: f64 = 0.12;
/// Capsule and finger radius, and the density of all geoms.
pub const RADIUS: f64 = 0.01;
pub const DENSITY: f64 = 1000.0;
pub const JOINT_DAMPING: f64 = 0.01;
pub const GEAR: f64 = 0.05;
pub const TIMESTEP: f64 = 0.02;
/// The wrist's range, radians (+-160 degrees).
pub const WRIST_LIMIT: f64 = 160.0 * PI / 180.0;

/// Mass and transverse inertia (about its centre) of a capsule with cylinder length `l`.
pub fn capsule(l: f64) -> (f64, f64) {
    let r = RADIUS;
    let mc = DENSITY * PI * r * r * l;
    let ms = DENSITY * 4.0 / 3.0 * PI * r * r * r;
    let i = mc * (3.0 * r * r + l * l) / 12.0 + ms * (0.4 * r * r + l * l / 4.0 + 3.0 * r * l / 8.0);
    (mc + ms, i)
}

/// Mass of the finger sphere and its inertia about its centre.
pub fn sphere() -> (f64, f64) {
    let m = DENSITY * 4.0 / 3.0 * PI * RADIUS.powi(3);
    (m, 0.4 * m * RADIUS * RADIUS)
}

/// The two links' inertial parameters, derived once from the geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Links {
    pub m1: f64,
    pub c1: f64,
    pub i1: f64,
    pub m2: f64,
    pub c2: f64,
    pub i2: f64,
}

impl Links {
    pub fn reacher() -> Self {
        let (m1, i1) = capsule(ARM_LENGTH);
        let (mh, ih) = capsule(HAND_LENGTH);
        let (mf, i_f) = sphere();
        let m2 = mh + mf;
        let c2 = (mh * HAND_LENGTH / 2.0 + mf * FINGER_OFFSET) / m2;
        let i2 = ih + mh * (HAND_LENGTH / 2.0 - c2).powi(2) + i_f + mf * (FINGER_OFFSET - c2).powi(2);
        Links {
            m1,
            c1: ARM_LENGTH / 2.0,
            i1,
            m2,
            c2,
            i2,
        }
    }

    /// The joint-space mass matrix at wrist angle `q2`.
    pub fn mass_matrix(&self, q2: f64) -> [[f64; 2]; 2] {
        let l1 = ARM_LENGTH;
        let k = self.m2 * l1 * self.c2 * q2.cos();
        let m22 = self.i2 + self.m2 * self.c2 * self.c2;
        let m12 = m22 + k;
        let m11 = self.i1 + self.m1 * self.c1 * self.c1 + m22 + self.m2 * l1 * l1 + 2.0 * k;
        [[m11, m12], [m12, m22]]
    }

    /// Coriolis and centrifugal generalised forces `c(q, qdot)`.
    pub fn bias_forces(&self, q2: f64, qd: [f64; 2]) -> [f64; 2] {
        let h = self.m2 * ARM_LENGTH * self.c2 * q2.sin();
        [-h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]), h * qd[0] * qd[0]]
    }

    /// Kinetic energy `1/2 qdot^T M qdot`.
    pub fn kinetic_energy(&self, q2: f64, qd: [f64; 2]) -> f64 {
        let m = self.mass_matrix(q2);
        0.5 * (m[0][0] * qd[0] * qd[0] + 2.0 * m[0][1] * qd[0] * qd[1] + m[1][1] * qd[1] * qd[1])
    }
}

fn solve2(m: [[f64; 2]; 2], b: [f64; 2]) -> [f64; 2] {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    [
        (m[1][1] * b[0] - m[0][1] * b[1]) / det,
        (m[0][0] * b[1] - m[1][0] * b[0]) / det,
    ]
}

/// MuJoCo's default `solref`: time constant (s) and damping ratio.
const SOLREF: (f64, f64) = (0.02, 1.0);
/// MuJoCo's default `solimp`: d0, dwidth, width, midpoint, power.
const SOLIMP: [f64; 5] = [0.9, 0.95, 0.001, 0.5, 2.0];

/// MuJoCo's impedance `d` of a constraint violated by `dist` (solimp's sigmoid in |dist|/width).
fn impedance(dist: f64) -> f64 {
    let [d0, dwidth, width, mid, power] = SOLIMP;
    let x = (dist / width).abs();
    if x >= 1.0 {
        return dwidth;
    }
    let y = if x <= mid {
        x.powf(power) / mid.powf(power - 1.0)
    } else {
        1.0 - (1.0 - x).powf(power) / (1.0 - mid).powf(power - 1.0)
    };
    d0 + y * (dwidth - d0)
}

/// The wrist limit's constraint force `f >= 0` along its Jacobian `jac` (+1 at the lower limit,
/// -1 at the upper), given the unconstrained acceleration `a0`; 0 when the limit is not active.
fn limit_force(links: &Links, m: [[f64; 2]; 2], q2: f64, qd2: f64, a0: [f64; 2], dt: f64) -> (f64, f64) {
    let (jac, dist) = if q2 - -WRIST_LIMIT < 0.0 {
        (1.0, q2 + WRIST_LIMIT)
    } else if WRIST_LIMIT - q2 < 0.0 {
        (-1.0, WRIST_LIMIT - q2)
    } else {
        return (0.0, 0.0);
    };
    let d = impedance(dist);
    let inv = |m: [[f64; 2]; 2]| solve2(m, [0.0, 1.0])[1];
    let r = ((1.0 - d) / d * inv(links.mass_matrix(0.0))).max(1e-15);
    let tau = SOLREF.0.max(2.0 * dt);
    let dmax = SOLIMP[1];
    let k = 1.0 / (dmax * dmax * tau * tau * SOLREF.1 * SOLREF.1);
    let b = 2.0 / (dmax * tau);
    let aref = -b * jac * qd2 - k * d * dist;
    let f = ((aref - jac * a0[1]) / (inv(m) + r)).max(0.0);
    (jac, f)
}

/// One MuJoCo `Euler` step of the arm with controls `u` (clipped to [-1, 1], as
/// `ctrllimited` does) and joint damping `damping`.
pub fn physics_step(links: &Links, q: &mut [f64; 2], qd: &mut [f64; 2], u: [f64; 2], damping: f64) {
    integrate(links, q, qd, u, damping, TIMESTEP);
}

/// [`physics_step`] with any timestep `dt` (for convergence checks).
pub fn integrate(links: &Links, q: &mut [f64; 2], qd: &mut [f64; 2], u: [f64; 2], damping: f64, dt: f64) {
    let u = [u[0].clamp(-1.0, 1.0), u[1].clamp(-1.0, 1.0)];
    let m = links.mass_matrix(q[1]);
    let c = links.bias_forces(q[1], *qd);
    let mut f = [
        GEAR * u[0] - damping * qd[0] - c[0],
        GEAR * u[1] - damping * qd[1] - c[1],
    ];
    let (jac, force) = limit_force(links, m, q[1], qd[1], solve2(m, f), dt);
    f[1] += jac * force;
    let mut m_damped = m;
    m_damped[0][0] += dt * damping;
    m_damped[1][1] += dt * damping;
    let qdd = solve2(m_damped, f);
    qd[0] += dt * qdd[0];
    qd[1] += dt * qdd[1];
    q[0] += dt * qd[0];
    q[1] += dt * qd[1];
}
