//! Plane geoms (the floor), drawn exactly per pixel rather than as triangles: each sample's
//! camera ray meets the plane, textured and lit there.

use mujoco_rs::prelude::MjModel;

use super::buffer::{Buffers, SAMPLES};
use super::frame::Frame3;
use super::lighting::Lighting;
use super::projection::Projection;
use super::surface::Surface;
use super::texture::{Mips, material_texture, mips};
use super::vec3::{V3, add, clamp01, dot, scale};

/// A plane geom, drawn exactly per pixel by intersecting the camera's rays with it.
#[derive(Debug, Clone)]
pub(super) struct Plane {
    pub(super) geom: usize,
    /// Half extents along the plane's x and y; 0 means unbounded (MuJoCo's infinite plane).
    half: [f64; 2],
    texture: Option<Mips>,
    /// Texture repeats over the plane's local unit square (see [`Plane::texcoord`]).
    repeat: [f64; 2],
}

impl Plane {
    /// Plane geom `g` of `model`: its extents and, from its material, its texture and how
    /// often that repeats.
    pub(super) fn new(model: &MjModel, g: usize) -> Self {
        let size = model.geom_size()[g];
        let mat = usize::try_from(model.geom_matid()[g]).ok();
        let texture = mat
            .and_then(|m| material_texture(model, m))
            .and_then(|t| mips(model, t));
        let repeat = match mat {
            Some(m) => {
                let r = model.mat_texrepeat()[m];
                let uniform = model.mat_texuniform()[m];
                [0, 1].map(|k| {
                    if uniform || size[k] <= 0.0 {
                        r[k] as f64
                    } else {
                        r[k] as f64 / size[k]
                    }
                })
            }
            None => [1.0, 1.0],
        };
        Plane {
            geom: g,
            half: [size[0], size[1]],
            texture,
            repeat,
        }
    }

    /// Texture coordinates of plane-local point (x, y). One repeat spans the plane's local
    /// unit square scaled by its size (a non-uniform material) or two world units (a uniform
    /// one), centred on the plane's origin; t runs against y (image rows go down). Checked for
    /// OGBench's 1 m floor, where both rules agree.
    fn texcoord(&self, x: f64, y: f64) -> (f64, f64) {
        (0.5 + 0.5 * self.repeat[0] * x, 0.5 - 0.5 * self.repeat[1] * y)
    }
}

/// One plane placed by `f` (camera from plane), exactly: each sample's ray meets it.
pub(super) fn draw_plane(
    plane: &Plane,
    f: &Frame3,
    surf: &Surface,
    proj: &Projection,
    lighting: &Lighting,
    buf: &mut Buffers,
) {
    let (out_w, out_h) = (buf.w / SAMPLES, buf.h / SAMPLES);
    let sp = SAMPLES as f32;
    // Plane axes and normal in the camera's frame (columns of its rotation).
    let ax = [f.rot[0], f.rot[3], f.rot[6]];
    let ay = [f.rot[1], f.rot[4], f.rot[7]];
    let n = [f.rot[2], f.rot[5], f.rot[8]];
    let o = f.pos;
    let offset = dot(n, o);
    if offset >= 0.0 {
        return; // seen from behind
    }
    let (oax, oay) = (dot(o, ax), dot(o, ay));
    let inside = |v: f32, half: f64| half <= 0.0 || v.abs() as f64 <= half;
    // Ray r meets the plane at t r, t = offset / (n . r), plane-local (t r.ax - o.ax, ...).
    let hit = |r: V3| -> Option<(f32, f32, f32)> {
        let denom = dot(n, r);
        if denom >= 0.0 {
            return None;
        }
        let t = offset / denom;
        let (lx, ly) = (t * dot(r, ax) - oax, t * dot(r, ay) - oay);
        (t >= proj.znear && inside(lx, plane.half[0]) && inside(ly, plane.half[1])).then_some((lx, ly, t))
    };
    let rgba = [surf.rgba[0], surf.rgba[1], surf.rgba[2]];
    let colour = |x: f32, y: f32| -> Option<V3> {
        let r = proj.ray(x, y);
        let (lx, ly, t) = hit(r)?;
        let lit = lighting.shade(surf, rgba, scale(r, t), n);
        // The texture modulates the lit colour, specular included (GL_MODULATE), and the
        // sum is not clamped first (MuJoCo adds its shadow-casting lights in a pass of
        // their own).
        let tex = match &plane.texture {
            Some(tex) => {
                let (s, t) = plane.texcoord(lx as f64, ly as f64);
                // Footprint of one output pixel, in level-0 texels.
                let (tw, th) = (tex.levels[0].0 as f64, tex.levels[0].1 as f64);
                let mut texels = 0.0f64;
                for (dx, dy) in [(sp, 0.0), (0.0, sp)] {
                    let r = proj.ray(x + dx, y + dy);
                    let denom = dot(n, r);
                    if denom < 0.0 {
                        let k = offset / denom;
                        let (s2, t2) = plane.texcoord((k * dot(r, ax) - oax) as f64, (k * dot(r, ay) - oay) as f64);
                        texels = texels.max((((s2 - s) * tw).powi(2) + ((t2 - t) * th).powi(2)).sqrt());
                    }
                }
                tex.sample(s, t, texels)
            }
            None => [1.0; 3],
        };
        Some(clamp01([lit[0] * tex[0], lit[1] * tex[1], lit[2] * tex[2]]))
    };
    let alpha = surf.rgba[3];
    for py in 0..out_h {
        for px in 0..out_w {
            let mut shaded: Option<Option<V3>> = None;
            for dy in 0..SAMPLES {
                for dx in 0..SAMPLES {
                    let (x, y) = (px * SAMPLES + dx, py * SAMPLES + dy);
                    let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
                    let Some((_, _, depth)) = hit(proj.ray(fx, fy)) else {
                        continue;
                    };
                    let i = y * buf.w + x;
                    let iz = 1.0 / depth;
                    if iz <= buf.inv_depth[i] {
                        continue;
                    }
                    let c = *shaded.get_or_insert_with(|| colour((px as f32 + 0.5) * sp, (py as f32 + 0.5) * sp));
                    // A pixel whose centre misses the plane: shade at this sample instead.
                    let Some(c) = c.or_else(|| colour(fx, fy)) else {
                        continue;
                    };
                    buf.rgb[i] = if alpha < 1.0 {
                        add(scale(c, alpha), scale(buf.rgb[i], 1.0 - alpha))
                    } else {
                        c
                    };
                    buf.inv_depth[i] = iz;
                }
            }
        }
    }
}
