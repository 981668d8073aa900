//! The rotations and rigid transforms OGBench's arm control is written in (its `lie` package:
//! unit quaternions `w, x, y, z` and poses as rotation + translation), with the same formulas in
//! the same order of operations, so the controller's targets match the original's to the last
//! bits wherever the transcendental functions agree.

/// A rotation as a unit quaternion `[w, x, y, z]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct So3(pub [f64; 4]);

/// Below this squared angle the exponential map uses its Taylor series (float64's epsilon in
/// OGBench's `get_epsilon`).
const TAYLOR_EPS: f64 = 1e-10;

impl So3 {
    pub const IDENTITY: So3 = So3([1.0, 0.0, 0.0, 0.0]);

    /// The exponential map of a rotation vector.
    pub fn exp(t: [f64; 3]) -> So3 {
        let theta_sq = t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
        let (real, imag) = if theta_sq < TAYLOR_EPS {
            let theta_4 = theta_sq * theta_sq;
            (
                1.0 - theta_sq / 8.0 + theta_4 / 384.0,
                0.5 - theta_sq / 48.0 + theta_4 / 3840.0,
            )
        } else {
            let theta = theta_sq.sqrt();
            let half = 0.5 * theta;
            (half.cos(), half.sin() / theta)
        };
        So3([real, imag * t[0], imag * t[1], imag * t[2]])
    }

    /// A rotation of `theta` about the world's z axis.
    pub fn from_z(theta: f64) -> So3 {
        So3::exp([0.0, 0.0, theta])
    }

    /// The quaternion of a row-major rotation matrix (MuJoCo's `mju_mat2Quat`, as OGBench uses).
    pub fn from_matrix(m: &[f64; 9]) -> So3 {
        let mut q = [0.0; 4];
        // SAFETY: both pointers are to arrays of the sizes the function reads and writes.
        unsafe { mujoco_rs::mujoco_c::mju_mat2Quat(&mut q, m) };
        So3(q)
    }

    /// The yaw angle (rotation about z) of the roll-pitch-yaw decomposition.
    pub fn yaw(&self) -> f64 {
        let [q0, q1, q2, q3] = self.0;
        (2.0 * (q0 * q3 + q1 * q2)).atan2(1.0 - 2.0 * (q2 * q2 + q3 * q3))
    }

    /// The conjugate, which is the inverse of a unit quaternion.
    pub fn inverse(&self) -> So3 {
        let [w, x, y, z] = self.0;
        So3([w, -x, -y, -z])
    }

    /// `self * other`: apply `other` first.
    pub fn mul(&self, other: &So3) -> So3 {
        let [w0, x0, y0, z0] = self.0;
        let [w1, x1, y1, z1] = other.0;
        So3([
            -x0 * x1 - y0 * y1 - z0 * z1 + w0 * w1,
            x0 * w1 + y0 * z1 - z0 * y1 + w0 * x1,
            -x0 * z1 + y0 * w1 + z0 * x1 + w0 * y1,
            x0 * y1 - y0 * x1 + z0 * w1 + w0 * z1,
        ])
    }

    /// Rotates a vector (as the sandwich product `q (0, v) q*`, OGBench's way).
    pub fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let r = self.mul(&So3([0.0, v[0], v[1], v[2]])).mul(&self.inverse());
        [r.0[1], r.0[2], r.0[3]]
    }
}

/// A rigid transform: rotate, then translate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se3 {
    pub rotation: So3,
    pub translation: [f64; 3],
}

impl Se3 {
    /// `self * other`: the pose `other`, given in `self`'s frame, in the world.
    pub fn mul(&self, other: &Se3) -> Se3 {
        let r = self.rotation.apply(other.translation);
        Se3 {
            rotation: self.rotation.mul(&other.rotation),
            translation: [
                r[0] + self.translation[0],
                r[1] + self.translation[1],
                r[2] + self.translation[2],
            ],
        }
    }

    pub fn inverse(&self) -> Se3 {
        let r_inv = self.rotation.inverse();
        let t = r_inv.apply(self.translation);
        Se3 {
            rotation: r_inv,
            translation: [-t[0], -t[1], -t[2]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn a_z_rotation_turns_x_into_y_and_reports_its_yaw() {
        let q = So3::from_z(std::f64::consts::FRAC_PI_2);
        assert!(close(&q.apply([1.0, 0.0, 0.0]), &[0.0, 1.0, 0.0]));
        assert!((q.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((So3::from_z(-2.5).yaw() + 2.5).abs() < 1e-12);
        // The tiny-angle branch agrees with the closed form at its boundary.
        let (small, exact) = (So3::from_z(0.9e-5), So3::from_z(1.1e-5));
        assert!((small.yaw() - 0.9e-5).abs() < 1e-15 && (exact.yaw() - 1.1e-5).abs() < 1e-15);
    }

    #[test]
    fn a_pose_times_its_inverse_is_the_identity() {
        let p = Se3 {
            rotation: So3::from_z(0.7).mul(&So3([0.0, 1.0, 0.0, 0.0])),
            translation: [0.3, -0.2, 0.5],
        };
        let id = p.mul(&p.inverse());
        assert!(close(&id.translation, &[0.0; 3]));
        assert!((id.rotation.0[0].abs() - 1.0).abs() < 1e-12);
        // Composition applies the right operand first.
        let v = [0.1, 0.2, 0.3];
        let (a, b) = (So3::from_z(0.4), So3([0.0, 1.0, 0.0, 0.0]));
        assert!(close(&a.mul(&b).apply(v), &a.apply(b.apply(v))));
    }
}
