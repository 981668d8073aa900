//! Shadow maps of the directional lights that cast shadows: built per frame from the opaque
//! geoms, looked up with 2x2 filtering.

use super::raster::scan;
use super::vec3::{V3, cross, dot, normalize};

/// Where a directional light is blocked: the scene's opaque geoms rasterised orthographically
/// along the light, keeping per cell the nearest depth to the light (a shadow map).
pub(super) struct ShadowMap {
    /// Rows: the map's u and v axes and the light's travel direction, in the camera's frame.
    u: V3,
    v: V3,
    w: V3,
    origin: [f32; 2],
    cell: f32,
    n: usize,
    depth: Vec<f32>,
}

impl ShadowMap {
    /// Depth offset that keeps surfaces from shadowing themselves, in cells.
    const BIAS_CELLS: f32 = 1.5;

    /// Builds the map of the light travelling along `w` (camera frame) from the opaque
    /// meshes `meshes` (already in the camera's frame), with cells of side `cell`.
    pub(super) fn build(w: V3, meshes: &[(Vec<V3>, &[[u32; 3]])], cell: f32) -> Option<Self> {
        let helper = if w[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = normalize(cross(w, helper));
        let v = cross(w, u);
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        let mut dmin = f32::INFINITY;
        for (verts, _) in meshes {
            for p in verts {
                let (a, b) = (dot(*p, u), dot(*p, v));
                lo = [lo[0].min(a), lo[1].min(b)];
                hi = [hi[0].max(a), hi[1].max(b)];
                dmin = dmin.min(dot(*p, w));
            }
        }
        if !lo[0].is_finite() {
            return None;
        }
        // At most 512 cells a side: a coarser map for a scene larger than 512 cells.
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let cell = cell.max(span / 512.0);
        let n = (span / cell).ceil() as usize + 2;
        let origin = [lo[0] - cell, lo[1] - cell];
        let mut depth = vec![f32::INFINITY; n * n];
        let mut projected = Vec::new();
        for (verts, tris) in meshes {
            projected.clear();
            // Depths shifted to start at 1: `scan` interpolates the inverse of its third
            // coordinate, so handing it 1 / depth interpolates depth itself, as an
            // orthographic map needs.
            projected.extend(verts.iter().map(|p| {
                [
                    (dot(*p, u) - origin[0]) / cell,
                    (dot(*p, v) - origin[1]) / cell,
                    1.0 / (dot(*p, w) - dmin + 1.0),
                ]
            }));
            for t in tris.iter() {
                let mut s = t.map(|i| projected[i as usize]);
                let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
                if area > 0.0 {
                    s.swap(1, 2);
                }
                scan(&s, n, n, |i, d| {
                    if d < depth[i] {
                        depth[i] = d;
                    }
                });
            }
        }
        for d in depth.iter_mut() {
            *d += dmin - 1.0;
        }
        Some(ShadowMap {
            u,
            v,
            w,
            origin,
            cell,
            n,
            depth,
        })
    }

    /// The fraction of the light reaching camera-frame point `p`: the depth comparison at
    /// the four nearest cells, bilinearly weighted (OpenGL's filtered shadow lookups).
    pub(super) fn light_at(&self, p: V3) -> f32 {
        let x = (dot(p, self.u) - self.origin[0]) / self.cell - 0.5;
        let y = (dot(p, self.v) - self.origin[1]) / self.cell - 0.5;
        let d = dot(p, self.w) - Self::BIAS_CELLS * self.cell;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let lit = |cx: f32, cy: f32| -> f32 {
            if cx < 0.0 || cy < 0.0 || cx >= self.n as f32 || cy >= self.n as f32 {
                return 1.0;
            }
            if d > self.depth[cy as usize * self.n + cx as usize] {
                0.0
            } else {
                1.0
            }
        };
        let top = lit(x0, y0) * (1.0 - fx) + lit(x0 + 1.0, y0) * fx;
        let bottom = lit(x0, y0 + 1.0) * (1.0 - fx) + lit(x0 + 1.0, y0 + 1.0) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}
