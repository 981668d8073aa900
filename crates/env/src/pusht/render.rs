//! Push-T frames in stable-worldmodel's style, drawn directly at the requested size.
//!
//! SWM draws on a 512-px pygame canvas and resizes it with OpenCV; we draw the same shapes
//! with `tiny-skia` in 512-px world coordinates scaled to the output, so every size is one
//! anti-aliased rasterisation (no resampling blur or aliasing), and shape interiors are
//! the exact reference colours. Order as in SWM: background, goal T, then the bodies
//! (block, agent) and the walls, which Chipmunk's debug draw lists after dynamic shapes.

use std::cell::RefCell;

use tiny_skia::{Color, FillRule, LineCap, Paint, PathBuilder, Pixmap, Stroke, Transform};

use super::physics::{Scene, rotate};
use super::{AGENT_RADIUS, BLOCK_PARTS, GOAL_POSE, WALL_HI, WALL_LO, WALL_RADIUS, WORLD};
use crate::RgbImage;

/// pygame's named colours.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
pub const LIGHT_GRAY: [u8; 3] = [211, 211, 211];
pub const LIGHT_GREEN: [u8; 3] = [144, 238, 144];
pub const LIGHT_SLATE_GRAY: [u8; 3] = [119, 136, 153];
pub const ROYAL_BLUE: [u8; 3] = [65, 105, 225];
/// SWM's `light_color`: 1.2x each channel, capped at 255, truncated to int.
pub const BLOCK_FILL: [u8; 3] = light(LIGHT_SLATE_GRAY);
pub const AGENT_INNER: [u8; 3] = light(ROYAL_BLUE);
/// Width of the block's outline and of the walls (fat segments of radius 2).
const OUTLINE: f32 = 2.0 * WALL_RADIUS as f32;
/// The agent's inner disc is 4 px smaller in radius.
const INNER_INSET: f64 = 4.0;

const fn light(c: [u8; 3]) -> [u8; 3] {
    [light1(c[0]), light1(c[1]), light1(c[2])]
}

const fn light1(v: u8) -> u8 {
    let x = v as u32 * 12 / 10;
    if x > 255 { 255 } else { x as u8 }
}

fn paint(c: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(c[0], c[1], c[2], 255));
    p.anti_alias = true;
    p
}

fn polygon(points: &[[f64; 2]]) -> Option<tiny_skia::Path> {
    let mut pb = PathBuilder::new();
    pb.move_to(points[0][0] as f32, points[0][1] as f32);
    for p in &points[1..] {
        pb.line_to(p[0] as f32, p[1] as f32);
    }
    pb.close();
    pb.finish()
}

/// Corners of a local box placed at (origin, angle).
fn box_corners(b: [f64; 4], origin: [f64; 2], angle: f64) -> [[f64; 2]; 4] {
    let [x0, y0, x1, y1] = b;
    [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|c| {
        let v = rotate(c, angle);
        [origin[0] + v[0], origin[1] + v[1]]
    })
}

thread_local! {
    /// One RGBA canvas per thread and size, reused across frames.
    static CANVAS: RefCell<Option<Pixmap>> = const { RefCell::new(None) };
}

/// Draws `scene` into `img` at its size.
pub fn render(scene: &Scene, img: &mut RgbImage) {
    let (w, h) = (img.width, img.height);
    if w == 0 || h == 0 {
        return;
    }
    CANVAS.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot
            .as_ref()
            .is_none_or(|p| p.width() as usize != w || p.height() as usize != h)
        {
            *slot = Pixmap::new(w as u32, h as u32);
        }
        let Some(pm) = slot.as_mut() else { return };
        draw(scene, pm);
        for (dst, src) in img.data.chunks_exact_mut(3).zip(pm.data().chunks_exact(4)) {
            dst.copy_from_slice(&src[..3]);
        }
    });
}

fn draw(scene: &Scene, pm: &mut Pixmap) {
    let ts = Transform::from_scale(pm.width() as f32 / WORLD as f32, pm.height() as f32 / WORLD as f32);
    pm.fill(Color::from_rgba8(BACKGROUND[0], BACKGROUND[1], BACKGROUND[2], 255));
    let fill = |pm: &mut Pixmap, path: &tiny_skia::Path, c: [u8; 3]| {
        pm.fill_path(path, &paint(c), FillRule::Winding, ts, None);
    };
    let stroke = Stroke {
        width: OUTLINE,
        line_cap: LineCap::Round,
        ..Stroke::default()
    };

    for part in BLOCK_PARTS {
        let corners = box_corners(part, [GOAL_POSE[0], GOAL_POSE[1]], GOAL_POSE[2]);
        if let Some(p) = polygon(&corners) {
            fill(pm, &p, LIGHT_GREEN);
        }
    }

    // Block: each part filled 1.2x lighter, then its four edges as 4-px round-capped lines.
    let origin = scene.block_origin();
    for part in BLOCK_PARTS {
        let corners = box_corners(part, origin, scene.block_angle);
        if let Some(p) = polygon(&corners) {
            fill(pm, &p, BLOCK_FILL);
        }
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let mut pb = PathBuilder::new();
            pb.move_to(a[0] as f32, a[1] as f32);
            pb.line_to(b[0] as f32, b[1] as f32);
            if let Some(p) = pb.finish() {
                pm.stroke_path(&p, &paint(LIGHT_SLATE_GRAY), &stroke, ts, None);
            }
        }
    }

    let (ax, ay) = (scene.agent[0] as f32, scene.agent[1] as f32);
    for (r, c) in [(AGENT_RADIUS, ROYAL_BLUE), (AGENT_RADIUS - INNER_INSET, AGENT_INNER)] {
        if let Some(p) = PathBuilder::from_circle(ax, ay, r as f32) {
            fill(pm, &p, c);
        }
    }

    let (lo, hi) = (WALL_LO as f32, WALL_HI as f32);
    let mut pb = PathBuilder::new();
    for (a, b) in [
        ((lo, hi), (lo, lo)),
        ((lo, lo), (hi, lo)),
        ((hi, lo), (hi, hi)),
        ((lo, hi), (hi, hi)),
    ] {
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
    }
    if let Some(p) = pb.finish() {
        pm.stroke_path(&p, &paint(LIGHT_GRAY), &stroke, ts, None);
    }
}
