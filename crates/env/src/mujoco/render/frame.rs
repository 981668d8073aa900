//! Rigid transforms in f32: the camera-from-world transform of the drawing camera and the
//! camera-from-geom transforms of the geoms under it.

use super::vec3::V3;

/// A rigid transform `x -> rot * x + pos`, `rot` row-major.
#[derive(Debug, Clone, Copy)]
pub(super) struct Frame3 {
    pub(super) rot: [f32; 9],
    pub(super) pos: V3,
}

impl Frame3 {
    pub(super) fn apply(&self, v: V3) -> V3 {
        let r = &self.rot;
        [
            r[0] * v[0] + r[1] * v[1] + r[2] * v[2] + self.pos[0],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2] + self.pos[1],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2] + self.pos[2],
        ]
    }
    pub(super) fn rotate(&self, v: V3) -> V3 {
        let r = &self.rot;
        [
            r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
        ]
    }
}

/// The camera-from-world transform of camera pose (`xpos`, `xmat`), and the camera-from-geom
/// transform of a geom pose (world-from-geom `xpos`, `xmat`) under it, in f32.
pub(super) fn camera_from_world(xpos: &[f64; 3], xmat: &[f64; 9]) -> Frame3 {
    // Rows of the inverse rotation are the camera's axes (xmat's columns).
    let mut rot = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            rot[3 * i + j] = xmat[3 * j + i] as f32;
        }
    }
    let p = [xpos[0] as f32, xpos[1] as f32, xpos[2] as f32];
    let f = Frame3 { rot, pos: [0.0; 3] };
    let t = f.rotate(p);
    Frame3 {
        rot,
        pos: [-t[0], -t[1], -t[2]],
    }
}

pub(super) fn camera_from_geom(cam: &Frame3, xpos: &[f64; 3], xmat: &[f64; 9]) -> Frame3 {
    let mut rot = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            rot[3 * i + j] = (0..3).map(|k| cam.rot[3 * i + k] * xmat[3 * k + j] as f32).sum();
        }
    }
    Frame3 {
        rot,
        pos: cam.apply([xpos[0] as f32, xpos[1] as f32, xpos[2] as f32]),
    }
}
