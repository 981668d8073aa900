//! Cube frames from the front camera: a checkered floor (ray-cast per pixel, cached per
//! size), shadows of the cube and the gripper projected along the light onto the floor (the
//! height cue), then the red cube, the gripper and capsules standing for the arm,
//! z-buffered and flat-shaded (Lambert + ambient). Drawn directly at the requested size.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::Scene;
use super::camera::{Camera, V3, add, dot, normalize, scale, sub};
use super::physics::{CUBE_HALF, PAD_CENTRE_Z, PAD_HALF, PALM_CENTRE_Z, PALM_HALF, gap_of};
use super::raster::{Frame, Tri, capsule, cuboid, draw, scan};
use crate::RgbImage;

/// Direction the light travels (down, tilted toward the arm and to the left), so a shadow
/// slides across the floor as its caster rises.
pub fn light_dir() -> V3 {
    normalize([-0.35, 0.3, -1.0])
}
/// Ambient share of the lighting.
pub const AMBIENT: f64 = 0.35;
/// Floor brightness inside a shadow.
pub const SHADOW: f32 = 0.45;
/// Checker squares (m): OGBench's 2x2 `grid` texture repeated 3 times per metre.
pub const CHECK: f64 = 1.0 / 6.0;
/// Floor checker colours (OGBench's `grid` rgb1, rgb2) and the sky.
pub const FLOOR_1: [f32; 3] = [0.08, 0.11, 0.16];
pub const FLOOR_2: [f32; 3] = [0.15, 0.18, 0.25];
pub const SKY: [f32; 3] = [0.35, 0.45, 0.55];
/// OGBench's `red` (the single cube's colour), the gripper and the arm.
pub const CUBE_RGB: [f32; 3] = [0.96, 0.26, 0.33];
pub const GRIPPER_RGB: [f32; 3] = [0.35, 0.35, 0.4];
pub const ARM_RGB: [f32; 3] = [0.75, 0.75, 0.78];
/// Arm stand-in: base at the origin, shoulder height, link lengths (UR5e's), radii (m).
const SHOULDER: V3 = [0.0, 0.0, 0.163];
const UPPER_ARM: f64 = 0.425;
const FOREARM: f64 = 0.392;
/// Wrist centre above the pinch point (m).
const WRIST_ABOVE: f64 = 0.16;
const SEGMENTS: usize = 10;

type Background = Arc<Vec<[f32; 3]>>;

/// Floor and sky at `w` x `h` (2x2 supersampled), cached per size.
pub(super) fn background(cam: &Camera) -> Background {
    static CACHE: OnceLock<Mutex<HashMap<(usize, usize), Background>>> = OnceLock::new();
    let (w, h) = (cam.width, cam.height);
    let cache = CACHE.get_or_init(Default::default);
    if let Some(bg) = cache.lock().expect("background cache").get(&(w, h)) {
        return bg.clone();
    }
    let lit = (AMBIENT + (1.0 - AMBIENT) * -light_dir()[2]) as f32;
    let mut data = vec![[0.0f32; 3]; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                let d = cam.ray(x as f64 + sx, y as f64 + sy);
                let c = if d[2] < -1e-6 {
                    let t = -cam.pos[2] / d[2];
                    let p = add(cam.pos, scale(d, t));
                    let parity = ((p[0] / CHECK).floor() + (p[1] / CHECK).floor()) as i64;
                    let c = if parity.rem_euclid(2) == 0 { FLOOR_1 } else { FLOOR_2 };
                    c.map(|v| v * lit)
                } else {
                    SKY
                };
                for k in 0..3 {
                    acc[k] += c[k] / 4.0;
                }
            }
            data[y * w + x] = acc;
        }
    }
    let bg = Arc::new(data);
    cache.lock().expect("background cache").insert((w, h), bg.clone());
    bg
}

/// Body axes (unit columns) of a quaternion (w, x, y, z).
fn axes_of(q: [f64; 4]) -> [V3; 3] {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt().max(1e-12);
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + w * z),
            2.0 * (x * z - w * y),
        ],
        [
            2.0 * (x * y - w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z + w * x),
        ],
        [
            2.0 * (x * z + w * y),
            2.0 * (y * z - w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// The cube's triangles.
pub fn cube_mesh(scene: &Scene, out: &mut Vec<Tri>) {
    cuboid(scene.cube.pos, axes_of(scene.cube.quat), [CUBE_HALF; 3], out);
}

/// The gripper's pads, palm and wrist, and the wrist centre.
pub fn gripper_mesh(scene: &Scene, out: &mut Vec<Tri>) -> V3 {
    let h = &scene.hand;
    let (s, c) = h.yaw.sin_cos();
    let axes = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
    let at = |x: f64, z: f64| add(h.pos, add(scale(axes[0], x), [0.0, 0.0, z]));
    let x = gap_of(h.opening) / 2.0 + PAD_HALF[0];
    for side in [-1.0, 1.0] {
        cuboid(at(side * x, PAD_CENTRE_Z), axes, PAD_HALF, out);
    }
    cuboid(at(0.0, PALM_CENTRE_Z), axes, PALM_HALF, out);
    let wrist = at(0.0, WRIST_ABOVE);
    capsule(at(0.0, PALM_CENTRE_Z + PALM_HALF[2]), wrist, 0.03, SEGMENTS, out);
    wrist
}

/// Capsules from the base to the wrist: a column, the upper arm and the forearm, the elbow
/// placed by two-link inverse kinematics in the vertical plane through shoulder and wrist.
pub fn arm_mesh(wrist: V3, out: &mut Vec<Tri>) {
    let d = sub(wrist, SHOULDER);
    let dist = dot(d, d).sqrt().clamp(0.05, UPPER_ARM + FOREARM - 1e-6);
    let u = normalize(d);
    let a = (dist * dist + UPPER_ARM * UPPER_ARM - FOREARM * FOREARM) / (2.0 * dist);
    let hgt = (UPPER_ARM * UPPER_ARM - a * a).max(0.0).sqrt();
    let up = normalize(sub([0.0, 0.0, 1.0], scale(u, u[2])));
    let elbow = add(SHOULDER, add(scale(u, a), scale(up, hgt)));
    capsule([0.0, 0.0, 0.0], SHOULDER, 0.06, SEGMENTS, out);
    capsule(SHOULDER, elbow, 0.05, SEGMENTS, out);
    capsule(elbow, wrist, 0.04, SEGMENTS, out);
}

/// Darkens the floor where `tris` cast their shadow along the light.
fn shadow(frame: &mut Frame, cam: &Camera, tris: &[Tri], mask: &mut [bool]) {
    let l = light_dir();
    for t in tris {
        let s = t.v.map(|p| cam.project(add(p, scale(l, -p[2].max(0.0) / l[2]))));
        scan(s, frame.width, frame.height, |i, _| mask[i] = true);
    }
    for (px, &m) in frame.rgb.iter_mut().zip(mask.iter()) {
        if m {
            *px = px.map(|v| v * SHADOW);
        }
    }
}

/// Draws `scene` into `img` at its size.
pub fn render(scene: &Scene, img: &mut RgbImage) {
    let (w, h) = (img.width, img.height);
    if w == 0 || h == 0 {
        return;
    }
    let cam = Camera::front(w, h);
    let mut frame = Frame::new(w, h);
    frame.rgb.copy_from_slice(&background(&cam));
    let (mut cube, mut gripper, mut arm) = (Vec::new(), Vec::new(), Vec::new());
    cube_mesh(scene, &mut cube);
    let wrist = gripper_mesh(scene, &mut gripper);
    arm_mesh(wrist, &mut arm);
    let mut mask = vec![false; w * h];
    let casters: Vec<Tri> = cube.iter().chain(gripper.iter()).copied().collect();
    shadow(&mut frame, &cam, &casters, &mut mask);
    let l = light_dir();
    draw(&mut frame, &cam, &cube, CUBE_RGB, l, AMBIENT);
    draw(&mut frame, &cam, &gripper, GRIPPER_RGB, l, AMBIENT);
    draw(&mut frame, &cam, &arm, ARM_RGB, l, AMBIENT);
    for (dst, src) in img.data.chunks_exact_mut(3).zip(frame.rgb.iter()) {
        for k in 0..3 {
            dst[k] = (src[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        }
    }
}
