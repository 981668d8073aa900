//! OGBench's differential inverse kinematics (`controllers/diff_ik.py`): damped least squares
//! on the arm alone (its `ur5e.xml`, exported as `ur5e-ik.mjb`), iterated from the current joint
//! angles until the attachment site is within 1e-4 of the target pose, at most 20 times, each
//! update scaled so no joint moves more than 45 degrees.
//!
//! The one place it cannot match the original bit for bit is the 6 x 6 linear solve: numpy's is
//! LAPACK's (OpenBLAS) LU with partial pivoting, this is the same algorithm in plain Rust, so
//! the two differ in the last bits of the summation order.

use std::path::Path;

use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};

use super::lie::So3;
use crate::EnvError;

/// The arm model's file name under the scenes directory.
pub const SCENE: &str = "ur5e-ik";
/// The arm's joints, in qpos order.
pub const ARM_DOF: usize = 6;
const MAX_ITERS: usize = 20;
const POS_THRESH: f64 = 1e-4;
const ORI_THRESH: f64 = 1e-4;
const DAMPING: f64 = 1e-12;

/// The solver and its private copy of the arm.
pub struct DiffIk {
    data: MjData<Box<MjModel>>,
    site: usize,
    max_angle_change: f64,
}

impl DiffIk {
    /// Loads the arm from `dir` and finds its `attachment_site`.
    pub fn from_dir(dir: &Path) -> Result<Self, EnvError> {
        let model = Box::new(super::load_scene(dir, SCENE)?);
        let bad = |reason: String| EnvError::Scene {
            path: dir.join(format!("{SCENE}.mjb")).display().to_string(),
            reason,
        };
        let nv = model.ffi().nv as usize;
        if nv != ARM_DOF || model.ffi().nq as usize != ARM_DOF {
            return Err(bad(format!("not OGBench's UR5e arm ({nv} dofs, expected {ARM_DOF})")));
        }
        let site = model
            .name_to_id(MjtObjBase::mjOBJ_SITE, "attachment_site")
            .ok_or_else(|| bad("has no site 'attachment_site'".into()))?;
        Ok(DiffIk {
            data: MjData::new(model),
            site,
            max_angle_change: 45f64.to_radians(),
        })
    }

    /// Joint angles that put the attachment site at `pos` with orientation `quat`, starting
    /// from `qpos`.
    pub fn solve(&mut self, pos: [f64; 3], quat: So3, qpos: &[f64; ARM_DOF]) -> [f64; ARM_DOF] {
        self.data.qpos_mut().copy_from_slice(qpos);
        for _ in 0..MAX_ITERS {
            // Kinematics and the com positions the site Jacobian needs; nothing else.
            self.data.kinematics();
            self.data.com_pos();
            let err = self.error(pos, quat);
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm(&err[..3]) <= POS_THRESH && norm(&err[3..]) <= ORI_THRESH {
                break;
            }
            let mut update = self.step(&err);
            let largest = update.iter().fold(0.0f64, |m, u| m.max(u.abs()));
            if largest > self.max_angle_change {
                let s = self.max_angle_change / largest;
                for u in &mut update {
                    *u *= s;
                }
            }
            let (m, q) = (self.data.model().ffi() as *const _, self.data.qpos_mut().as_mut_ptr());
            // SAFETY: `q` is this data's qpos (nq = 6) and `update` holds nv = 6 values.
            unsafe { mujoco_c::mj_integratePos(m, q, update.as_ptr(), 1.0) };
        }
        std::array::from_fn(|i| self.data.qpos()[i])
    }

    /// The site's pose error: translation, then rotation as an angular velocity over unit time.
    fn error(&self, pos: [f64; 3], quat: So3) -> [f64; 6] {
        let xpos = self.data.site_xpos()[self.site];
        let site_quat = So3::from_matrix(&self.data.site_xmat()[self.site]);
        let (mut inv, mut diff, mut vel) = ([0.0; 4], [0.0; 4], [0.0; 3]);
        // SAFETY: fixed-size arrays of the lengths these functions read and write.
        unsafe {
            mujoco_c::mju_negQuat(&mut inv, &site_quat.0);
            mujoco_c::mju_mulQuat(&mut diff, &quat.0, &inv);
            mujoco_c::mju_quat2Vel(&mut vel, &diff, 1.0);
        }
        [
            pos[0] - xpos[0],
            pos[1] - xpos[1],
            pos[2] - xpos[2],
            vel[0],
            vel[1],
            vel[2],
        ]
    }

    /// The damped least-squares joint update `J^T (J J^T + damping I)^-1 err`.
    fn step(&self, err: &[f64; 6]) -> [f64; ARM_DOF] {
        let (jacp, jacr) = self.data.jac_site(true, true, self.site);
        let row = |r: usize| -> &[f64] {
            if r < 3 {
                &jacp[r * ARM_DOF..(r + 1) * ARM_DOF]
            } else {
                &jacr[(r - 3) * ARM_DOF..(r - 2) * ARM_DOF]
            }
        };
        let mut h = [[0.0; 6]; 6];
        for (i, hi) in h.iter_mut().enumerate() {
            for (j, hij) in hi.iter_mut().enumerate() {
                *hij = row(i).iter().zip(row(j)).map(|(a, b)| a * b).sum::<f64>();
            }
            hi[i] += DAMPING;
        }
        let y = lu_solve(h, *err);
        std::array::from_fn(|k| (0..6).map(|r| row(r)[k] * y[r]).sum())
    }
}

/// Solves `a x = b` by LU decomposition with partial pivoting (LAPACK's `gesv` algorithm).
fn lu_solve(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    const N: usize = 6;
    for k in 0..N {
        let p = (k..N)
            .max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()).then(j.cmp(&i)))
            .unwrap_or(k);
        a.swap(k, p);
        b.swap(k, p);
        let (top, below) = a.split_at_mut(k + 1);
        let pivot_row = &top[k];
        for (i, row) in below.iter_mut().enumerate() {
            let l = row[k] / pivot_row[k];
            row[k] = l;
            for (x, p) in row[k + 1..].iter_mut().zip(&pivot_row[k + 1..]) {
                *x -= l * p;
            }
            b[k + 1 + i] -= l * b[k];
        }
    }
    for k in (0..N).rev() {
        let s: f64 = (k + 1..N).map(|j| a[k][j] * b[j]).sum();
        b[k] = (b[k] - s) / a[k][k];
    }
    b
}

#[cfg(test)]
mod tests {
    use super::lu_solve;

    #[test]
    fn lu_solve_inverts_a_system_that_needs_pivoting() {
        let mut a = [[0.0; 6]; 6];
        for (i, r) in a.iter_mut().enumerate() {
            for (j, v) in r.iter_mut().enumerate() {
                *v = if i == j {
                    0.0
                } else {
                    1.0 / (1.0 + i as f64 + 2.0 * j as f64)
                };
            }
        }
        let x = [1.0, -2.0, 3.0, 0.5, -0.25, 4.0];
        let b: [f64; 6] = std::array::from_fn(|i| (0..6).map(|j| a[i][j] * x[j]).sum());
        let got = lu_solve(a, b);
        for (g, w) in got.iter().zip(x) {
            assert!((g - w).abs() < 1e-9, "{got:?}");
        }
    }
}
