//! The triangle rasteriser: scan conversion of projected triangles, and the flat-shaded
//! drawing of a mesh into the frame buffer (opaque, or translucent and blended).

use super::buffer::Buffers;
use super::frame::Frame3;
use super::lighting::Lighting;
use super::mesh::Mesh;
use super::projection::Projection;
use super::surface::Surface;
use super::vec3::{V3, add, clamp01, cross, normalize, scale, sub};

/// Calls `f(sample index, inverse depth)` for each buffer sample whose centre lies in the
/// projected triangle `s`, which must face the camera (clockwise on the y-down buffer).
pub(super) fn scan(s: &[[f32; 3]; 3], w: usize, h: usize, mut f: impl FnMut(usize, f32)) {
    let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
    if area >= 0.0 {
        return; // back face or degenerate
    }
    let fmin = |k: usize| s[0][k].min(s[1][k]).min(s[2][k]);
    let fmax = |k: usize| s[0][k].max(s[1][k]).max(s[2][k]);
    let x0 = (fmin(0) - 0.5).ceil().max(0.0) as usize;
    let y0 = (fmin(1) - 0.5).ceil().max(0.0) as usize;
    let x1 = ((fmax(0) - 0.5).floor() + 1.0).clamp(0.0, w as f32) as usize;
    let y1 = ((fmax(1) - 0.5).floor() + 1.0).clamp(0.0, h as f32) as usize;
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    let inv_area = 1.0 / area;
    let iz = [1.0 / s[0][2], 1.0 / s[1][2], 1.0 / s[2][2]];
    // Edge functions e_i(x, y) = A_i x + B_i y + C_i, normalised by the area: barycentrics.
    let edge = |a: [f32; 3], b: [f32; 3]| {
        let ea = -(b[1] - a[1]) * inv_area;
        let eb = (b[0] - a[0]) * inv_area;
        (ea, eb, -(ea * a[0] + eb * a[1]))
    };
    let e = [edge(s[1], s[2]), edge(s[2], s[0]), edge(s[0], s[1])];
    // Inverse depth as a plane in screen space.
    let za = e[0].0 * iz[0] + e[1].0 * iz[1] + e[2].0 * iz[2];
    let zb = e[0].1 * iz[0] + e[1].1 * iz[1] + e[2].1 * iz[2];
    let zc = e[0].2 * iz[0] + e[1].2 * iz[1] + e[2].2 * iz[2];
    for y in y0..y1 {
        let py = y as f32 + 0.5;
        let px = x0 as f32 + 0.5;
        let mut w0 = e[0].0 * px + e[0].1 * py + e[0].2;
        let mut w1 = e[1].0 * px + e[1].1 * py + e[1].2;
        let mut w2 = e[2].0 * px + e[2].1 * py + e[2].2;
        let mut z = za * px + zb * py + zc;
        let row = y * w;
        for x in x0..x1 {
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                f(row + x, z);
            }
            w0 += e[0].0;
            w1 += e[1].0;
            w2 += e[2].0;
            z += za;
        }
    }
}

/// Rasterises one mesh placed by `to_cam`, flat-shaded per face; translucent meshes blend
/// over the buffer without writing depth.
#[allow(clippy::too_many_arguments)]
pub(super) fn draw_mesh(
    m: &Mesh,
    to_cam: &Frame3,
    surf: &Surface,
    proj: &Projection,
    lighting: &Lighting,
    buf: &mut Buffers,
    scratch: &mut Vec<(V3, [f32; 3])>,
    translucent: bool,
) {
    scratch.clear();
    scratch.extend(m.verts.iter().map(|&v| {
        let p = to_cam.apply(v);
        (p, proj.project(p))
    }));
    let base = [surf.rgba[0], surf.rgba[1], surf.rgba[2]];
    let alpha = surf.rgba[3];
    let (w, h) = (buf.w, buf.h);
    for t in &m.tris {
        let [a, b, c] = t.map(|i| scratch[i as usize]);
        if a.1[2] < proj.znear || b.1[2] < proj.znear || c.1[2] < proj.znear {
            continue;
        }
        let s = [a.1, b.1, c.1];
        // Back faces (and faces entirely off screen) cost no shading.
        let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
        if area >= 0.0 {
            continue;
        }
        let fmax = |k: usize| s[0][k].max(s[1][k]).max(s[2][k]);
        let fmin = |k: usize| s[0][k].min(s[1][k]).min(s[2][k]);
        if fmax(0) < 0.0 || fmax(1) < 0.0 || fmin(0) > w as f32 || fmin(1) > h as f32 {
            continue;
        }
        let n = normalize(cross(sub(b.0, a.0), sub(c.0, a.0)));
        let centre = scale(add(add(a.0, b.0), c.0), 1.0 / 3.0);
        let colour = clamp01(lighting.shade(surf, base, centre, n));
        if translucent {
            scan(&s, w, h, |i, iz| {
                if iz > buf.inv_depth[i] {
                    buf.rgb[i] = add(scale(colour, alpha), scale(buf.rgb[i], 1.0 - alpha));
                }
            });
        } else {
            scan(&s, w, h, |i, iz| {
                if iz > buf.inv_depth[i] {
                    buf.inv_depth[i] = iz;
                    buf.rgb[i] = colour;
                }
            });
        }
    }
}
