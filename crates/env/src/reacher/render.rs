//! Reacher frames from dm_control's `fixed` camera: at (0, 0, 0.75) looking straight down
//! (image right = +x, up = +y), vertical field of view 45 degrees, perspective projection.
//!
//! The static part (the checkered floor and the inner faces of the four low walls, seen
//! nearly edge-on at the image border) is ray-cast per pixel with 4x4 supersampling and
//! cached per size; the arm and hand capsules (round-capped strokes) and the finger sphere
//! are drawn with `tiny-skia` at the projection of their centre height. Colours are the
//! materials' RGB without MuJoCo's lighting; the target is not drawn.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use std::cell::RefCell;

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Stroke, Transform};

use super::Reacher;
use super::dynamics::{HAND_LENGTH, RADIUS};
use crate::RgbImage;

/// Camera height and vertical field of view.
pub const CAMERA_HEIGHT: f64 = 0.75;
pub const FOVY_DEG: f64 = 45.0;
/// Checker squares of the `grid` texture: a 2x2 checker repeated once per metre.
pub const CHECK: f64 = 0.5;
/// Walls: planes at |x| = 0.3 (and |y| = 0.3), 0.04 m high.
const WALL_AT: f64 = 0.3;
const WALL_HEIGHT: f64 = 0.04;
/// Height of the arm's geoms' centres (the arm body sits at z = 0.01).
const ARM_Z: f64 = 0.01;
/// The root cylinder: radius 0.011, top at z = 0.02.
const ROOT_RADIUS: f64 = 0.011;
const ROOT_TOP: f64 = 0.02;

const fn rgb(r: f64, g: f64, b: f64) -> [u8; 3] {
    [
        (r * 255.0 + 0.5) as u8,
        (g * 255.0 + 0.5) as u8,
        (b * 255.0 + 0.5) as u8,
    ]
}

/// Materials of dm_control's `common/materials.xml`.
pub const GRID_1: [u8; 3] = rgb(0.1, 0.2, 0.3);
pub const GRID_2: [u8; 3] = rgb(0.2, 0.3, 0.4);
pub const DECORATION: [u8; 3] = rgb(0.3, 0.5, 0.7);
pub const SELF: [u8; 3] = rgb(0.7, 0.5, 0.3);
pub const EFFECTOR: [u8; 3] = rgb(0.7, 0.4, 0.2);

/// Half-extents (m) of the view at z = 0 for a `w` x `h` image: (x, y).
fn half_extent(w: usize, h: usize, z: f64) -> (f64, f64) {
    let ty = (FOVY_DEG.to_radians() / 2.0).tan() * (CAMERA_HEIGHT - z);
    (ty * w as f64 / h as f64, ty)
}

/// Colour of the ray through ground-plane point (x, y).
fn ground_colour(x: f64, y: f64) -> [u8; 3] {
    let wall_reach = WALL_AT * CAMERA_HEIGHT / (CAMERA_HEIGHT - WALL_HEIGHT);
    if (x.abs() >= WALL_AT && x.abs() <= wall_reach) || (y.abs() >= WALL_AT && y.abs() <= wall_reach) {
        return DECORATION;
    }
    let parity = ((x / CHECK).floor() + (y / CHECK).floor()) as i64;
    if parity.rem_euclid(2) == 0 { GRID_1 } else { GRID_2 }
}

type BackgroundCache = HashMap<(usize, usize), Arc<Vec<u8>>>;

/// The floor and walls as RGBA at `w` x `h`, cached per size.
fn background(w: usize, h: usize) -> Arc<Vec<u8>> {
    static CACHE: OnceLock<Mutex<BackgroundCache>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(bg) = cache.lock().expect("background cache").get(&(w, h)) {
        return bg.clone();
    }
    let (ex, ey) = half_extent(w, h, 0.0);
    const SS: usize = 4;
    let mut data = vec![255u8; w * h * 4];
    for i in 0..h {
        for j in 0..w {
            let mut acc = [0u32; 3];
            for si in 0..SS {
                for sj in 0..SS {
                    let u = (j as f64 + (sj as f64 + 0.5) / SS as f64) / w as f64;
                    let v = (i as f64 + (si as f64 + 0.5) / SS as f64) / h as f64;
                    let c = ground_colour((2.0 * u - 1.0) * ex, (1.0 - 2.0 * v) * ey);
                    for k in 0..3 {
                        acc[k] += c[k] as u32;
                    }
                }
            }
            let n = (SS * SS) as u32;
            for k in 0..3 {
                data[(i * w + j) * 4 + k] = ((acc[k] + n / 2) / n) as u8;
            }
        }
    }
    let bg = Arc::new(data);
    cache.lock().expect("background cache").insert((w, h), bg.clone());
    bg
}

fn paint(c: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(c[0], c[1], c[2], 255));
    p.anti_alias = true;
    p
}

thread_local! {
    static CANVAS: RefCell<Option<Pixmap>> = const { RefCell::new(None) };
}

/// Draws the arm at joint angles `q` into `img`.
pub fn render(q: [f64; 2], img: &mut RgbImage) {
    let (w, h) = (img.width, img.height);
    if w == 0 || h == 0 {
        return;
    }
    let bg = background(w, h);
    CANVAS.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot
            .as_ref()
            .is_none_or(|p| p.width() as usize != w || p.height() as usize != h)
        {
            *slot = Pixmap::new(w as u32, h as u32);
        }
        let Some(pm) = slot.as_mut() else { return };
        pm.data_mut().copy_from_slice(&bg);
        draw_arm(q, pm);
        for (dst, src) in img.data.chunks_exact_mut(3).zip(pm.data().chunks_exact(4)) {
            dst.copy_from_slice(&src[..3]);
        }
    });
}

/// World (x, y) at height z to pixel coordinates.
fn projector(w: usize, h: usize, z: f64) -> impl Fn([f64; 2]) -> (f32, f32) {
    let (ex, ey) = half_extent(w, h, z);
    move |p| {
        (
            ((p[0] / ex + 1.0) / 2.0 * w as f64) as f32,
            ((1.0 - p[1] / ey) / 2.0 * h as f64) as f32,
        )
    }
}

fn draw_arm(q: [f64; 2], pm: &mut Pixmap) {
    let (w, h) = (pm.width() as usize, pm.height() as usize);
    let ts = Transform::identity();
    let root = projector(w, h, ROOT_TOP);
    let px_per_m = |z: f64| (h as f64 / (2.0 * half_extent(w, h, z).1)) as f32;
    let (cx, cy) = root([0.0, 0.0]);
    if let Some(p) = PathBuilder::from_circle(cx, cy, ROOT_RADIUS as f32 * px_per_m(ROOT_TOP)) {
        pm.fill_path(&p, &paint(DECORATION), FillRule::Winding, ts, None);
    }
    let at = projector(w, h, ARM_Z);
    let (wrist, finger) = Reacher::forward_kinematics(q);
    let a = q[0] + q[1];
    let hand_end = [wrist[0] + HAND_LENGTH * a.cos(), wrist[1] + HAND_LENGTH * a.sin()];
    let stroke = Stroke {
        width: 2.0 * RADIUS as f32 * px_per_m(ARM_Z),
        line_cap: LineCap::Round,
        ..Stroke::default()
    };
    for (from, to) in [([0.0, 0.0], wrist), (wrist, hand_end)] {
        let mut pb = PathBuilder::new();
        let (f, t) = (at(from), at(to));
        pb.move_to(f.0, f.1);
        pb.line_to(t.0, t.1);
        if let Some(p) = pb.finish() {
            pm.stroke_path(&p, &paint(SELF), &stroke, ts, None);
        }
    }
    let (fx, fy) = at(finger);
    if let Some(p) = PathBuilder::from_circle(fx, fy, RADIUS as f32 * px_per_m(ARM_Z)) {
        pm.fill_path(&p, &paint(EFFECTOR), FillRule::Winding, ts, None);
    }
}
