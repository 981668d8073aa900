//! OGBench's `front_pixels` camera: a pinhole at (1.053, -0.014, 0.639) whose image axes
//! are MuJoCo's `xyaxes` (0,1,0 / -0.628,0.001,0.778), vertical field of view 45 degrees.

/// Camera position (m) and MuJoCo `xyaxes`.
pub const POSITION: [f64; 3] = [1.053, -0.014, 0.639];
pub const XYAXES: [[f64; 3]; 2] = [[0.0, 1.0, 0.0], [-0.628, 0.001, 0.778]];
pub const FOVY_DEG: f64 = 45.0;

pub type V3 = [f64; 3];

pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / dot(a, a).sqrt())
}

/// The camera for one image size: right/up/back unit axes and focal length in pixels.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub pos: V3,
    pub right: V3,
    pub up: V3,
    pub back: V3,
    pub focal: f64,
    pub width: usize,
    pub height: usize,
}

impl Camera {
    /// MuJoCo's construction: normalise x, make y orthogonal to x and normalise, z = x cross y
    /// (the camera looks along -z).
    pub fn front(width: usize, height: usize) -> Self {
        let right = normalize(XYAXES[0]);
        let up = normalize(sub(XYAXES[1], scale(right, dot(XYAXES[1], right))));
        let back = cross(right, up);
        let focal = height as f64 / 2.0 / (FOVY_DEG.to_radians() / 2.0).tan();
        Camera {
            pos: POSITION,
            right,
            up,
            back,
            focal,
            width,
            height,
        }
    }

    /// Pixel coordinates (x right, y down, pixel centres at +0.5) and depth along the view
    /// axis of world point `p`.
    pub fn project(&self, p: V3) -> [f64; 3] {
        let d = sub(p, self.pos);
        let depth = -dot(d, self.back);
        [
            self.width as f64 / 2.0 + self.focal * dot(d, self.right) / depth,
            self.height as f64 / 2.0 - self.focal * dot(d, self.up) / depth,
            depth,
        ]
    }

    /// Unit direction of the ray through pixel coordinates (x, y).
    pub fn ray(&self, x: f64, y: f64) -> V3 {
        let u = (x - self.width as f64 / 2.0) / self.focal;
        let v = (self.height as f64 / 2.0 - y) / self.focal;
        normalize(sub(add(scale(self.right, u), scale(self.up, v)), self.back))
    }
}
