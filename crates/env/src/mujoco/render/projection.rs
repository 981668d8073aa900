//! The camera's perspective projection onto the supersampled buffer, its rays and its view
//! culling.

use super::vec3::V3;

/// The camera's projection: pixels of the supersampled buffer from camera-frame points.
#[derive(Debug, Clone, Copy)]
pub(super) struct Projection {
    /// tan of half the horizontal and vertical fields of view.
    pub(super) tan_x: f32,
    pub(super) tan_y: f32,
    pub(super) w: f32,
    pub(super) h: f32,
    pub(super) znear: f32,
}

impl Projection {
    /// (x, y, depth) in buffer pixels of camera-frame point `p`.
    pub(super) fn project(&self, p: V3) -> [f32; 3] {
        let d = -p[2];
        let x = (p[0] / (d * self.tan_x) + 1.0) * 0.5 * self.w;
        let y = (1.0 - p[1] / (d * self.tan_y)) * 0.5 * self.h;
        [x, y, d]
    }

    /// The camera-frame ray (z = -1) through buffer position (x, y).
    pub(super) fn ray(&self, x: f32, y: f32) -> V3 {
        [
            (2.0 * x / self.w - 1.0) * self.tan_x,
            (1.0 - 2.0 * y / self.h) * self.tan_y,
            -1.0,
        ]
    }

    /// Whether a sphere at camera-frame `c` of radius `r` may be in view.
    pub(super) fn sees(&self, c: V3, r: f32) -> bool {
        let out = |nx: f32, ny: f32, t: f32| (nx * c[0] + ny * c[1] + t * c[2]) / (1.0 + t * t).sqrt() > r;
        -c[2] + r >= self.znear
            && !out(1.0, 0.0, self.tan_x)
            && !out(-1.0, 0.0, self.tan_x)
            && !out(0.0, 1.0, self.tan_y)
            && !out(0.0, -1.0, self.tan_y)
    }
}
