//! A small z-buffered triangle rasteriser with flat Lambert + ambient shading, and the
//! closed meshes the scene is made of (boxes, capsules).

use super::camera::{Camera, V3, add, cross, dot, normalize, scale, sub};

/// One triangle with its outward unit normal.
#[derive(Debug, Clone, Copy)]
pub struct Tri {
    pub v: [V3; 3],
    pub n: V3,
}

/// A triangle with its normal turned away from `inside`.
fn tri(a: V3, b: V3, c: V3, inside: V3) -> Tri {
    let mut n = normalize(cross(sub(b, a), sub(c, a)));
    let centroid = scale(add(add(a, b), c), 1.0 / 3.0);
    if dot(n, sub(centroid, inside)) < 0.0 {
        n = scale(n, -1.0);
    }
    Tri { v: [a, b, c], n }
}

/// A box centred at `c` with body axes `axes` (unit columns) and half-extents `h`.
pub fn cuboid(c: V3, axes: [V3; 3], h: [f64; 3], out: &mut Vec<Tri>) {
    let corner = |sx: f64, sy: f64, sz: f64| {
        add(
            c,
            add(
                add(scale(axes[0], sx * h[0]), scale(axes[1], sy * h[1])),
                scale(axes[2], sz * h[2]),
            ),
        )
    };
    for axis in 0..3 {
        for side in [-1.0, 1.0] {
            let q = |a: f64, b: f64| match axis {
                0 => corner(side, a, b),
                1 => corner(a, side, b),
                _ => corner(a, b, side),
            };
            let (p00, p10, p11, p01) = (q(-1.0, -1.0), q(1.0, -1.0), q(1.0, 1.0), q(-1.0, 1.0));
            out.push(tri(p00, p10, p11, c));
            out.push(tri(p00, p11, p01, c));
        }
    }
}

/// A capsule of radius `r` around segment `a`-`b`: a `seg`-sided prism and two low-poly
/// spheres.
pub fn capsule(a: V3, b: V3, r: f64, seg: usize, out: &mut Vec<Tri>) {
    let axis = normalize(sub(b, a));
    let helper = if axis[2].abs() < 0.9 {
        [0.0, 0.0, 1.0]
    } else {
        [1.0, 0.0, 0.0]
    };
    let u = normalize(cross(axis, helper));
    let w = cross(axis, u);
    let ring = |c: V3, k: usize| {
        let t = k as f64 * std::f64::consts::TAU / seg as f64;
        add(c, add(scale(u, r * t.cos()), scale(w, r * t.sin())))
    };
    for k in 0..seg {
        let (p0, p1, q0, q1) = (ring(a, k), ring(a, k + 1), ring(b, k), ring(b, k + 1));
        // Orient away from the axis point nearest the face (the middle for a long prism).
        let inside = add(a, scale(axis, dot(sub(scale(add(p0, q1), 0.5), a), axis)));
        out.push(tri(p0, p1, q1, inside));
        out.push(tri(p0, q1, q0, inside));
    }
    for c in [a, b] {
        sphere(c, r, seg, out);
    }
}

/// A UV sphere with `seg` longitudes and `seg / 2` latitudes.
pub fn sphere(c: V3, r: f64, seg: usize, out: &mut Vec<Tri>) {
    let rows = (seg / 2).max(2);
    let p = |i: usize, j: usize| {
        let th = std::f64::consts::PI * i as f64 / rows as f64;
        let ph = std::f64::consts::TAU * j as f64 / seg as f64;
        add(c, scale([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()], r))
    };
    for i in 0..rows {
        for j in 0..seg {
            let (a, b, cc, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            if i > 0 {
                out.push(tri(a, b, d, c));
            }
            if i + 1 < rows {
                out.push(tri(b, cc, d, c));
            }
        }
    }
}

/// Colour and inverse-depth buffers of one frame.
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[f32; 3]>,
    /// 1 / depth of the nearest surface drawn so far (0 = nothing).
    pub inv_depth: Vec<f32>,
}

impl Frame {
    pub fn new(width: usize, height: usize) -> Self {
        Frame {
            width,
            height,
            rgb: vec![[0.0; 3]; width * height],
            inv_depth: vec![0.0; width * height],
        }
    }
}

/// Calls `f(pixel index, inverse depth)` for every pixel centre inside the projected
/// triangle `s` (x, y, depth); inverse depth is interpolated linearly in screen space,
/// which is exact for a perspective projection.
pub fn scan(s: [[f64; 3]; 3], width: usize, height: usize, mut f: impl FnMut(usize, f32)) {
    if s.iter().any(|p| p[2] <= 1e-3 || !p[0].is_finite() || !p[1].is_finite()) {
        return;
    }
    let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
    if area.abs() < 1e-12 {
        return;
    }
    let min_x = s.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
    let max_x = s
        .iter()
        .map(|p| p[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min(width as f64) as usize;
    let min_y = s.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize;
    let max_y = s
        .iter()
        .map(|p| p[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min(height as f64) as usize;
    let inv = [1.0 / s[0][2], 1.0 / s[1][2], 1.0 / s[2][2]];
    let edge = |a: [f64; 3], b: [f64; 3], x: f64, y: f64| (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
    for y in min_y..max_y {
        let py = y as f64 + 0.5;
        for x in min_x..max_x {
            let px = x as f64 + 0.5;
            let w0 = edge(s[1], s[2], px, py) / area;
            let w1 = edge(s[2], s[0], px, py) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            f(y * width + x, (w0 * inv[0] + w1 * inv[1] + w2 * inv[2]) as f32);
        }
    }
}

/// Draws `tris` in colour `base` lit by a directional light travelling along `light`.
pub fn draw(frame: &mut Frame, cam: &Camera, tris: &[Tri], base: [f32; 3], light: V3, ambient: f64) {
    for t in tris {
        // Back faces of closed meshes are hidden anyway: skip them.
        if dot(t.n, sub(t.v[0], cam.pos)) >= 0.0 {
            continue;
        }
        let shade = (ambient + (1.0 - ambient) * (-dot(t.n, light)).max(0.0)) as f32;
        let colour = base.map(|c| c * shade);
        let s = t.v.map(|p| cam.project(p));
        let (w, h) = (frame.width, frame.height);
        scan(s, w, h, |i, iz| {
            if iz > frame.inv_depth[i] {
                frame.inv_depth[i] = iz;
                frame.rgb[i] = colour;
            }
        });
    }
}
