//! Tessellation of MuJoCo's primitive geoms (box, and the surfaces of revolution: sphere,
//! ellipsoid, capsule, cylinder) into triangle meshes with outward faces.

use super::mesh::{Mesh, mesh};
use super::vec3::{V3, add, cross, dot, sub};

/// Segments around a tessellated sphere, capsule or cylinder.
pub(super) const ROUND_SEGMENTS: usize = 24;

/// Turns every face of a convex shape around its origin outward.
fn orient_outward(verts: &[V3], tris: &mut [[u32; 3]]) {
    for t in tris.iter_mut() {
        let [a, b, c] = t.map(|i| verts[i as usize]);
        let n = cross(sub(b, a), sub(c, a));
        if dot(n, add(add(a, b), c)) < 0.0 {
            t.swap(1, 2);
        }
    }
}

/// A box of half extents `h`.
pub(super) fn box_mesh(h: V3) -> Mesh {
    let mut verts = Vec::new();
    for i in 0..8 {
        verts.push([0, 1, 2].map(|k| if i >> k & 1 == 1 { h[k] } else { -h[k] }));
    }
    let mut tris = Vec::new();
    for axis in 0..3 {
        let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2u32 {
            let corner = |ua: u32, ub: u32| (side << axis) | (ua << a) | (ub << b);
            tris.push([corner(0, 0), corner(1, 0), corner(1, 1)]);
            tris.push([corner(0, 0), corner(1, 1), corner(0, 1)]);
        }
    }
    orient_outward(&verts, &mut tris);
    mesh(verts, tris)
}

/// A surface of revolution about z: `profile` gives (radius, z) from the top pole down.
pub(super) fn revolve(profile: &[(f32, f32)], seg: usize) -> Mesh {
    let mut verts = Vec::new();
    for &(r, z) in profile {
        for j in 0..seg {
            let ph = std::f32::consts::TAU * j as f32 / seg as f32;
            verts.push([r * ph.cos(), r * ph.sin(), z]);
        }
    }
    let mut tris = Vec::new();
    for i in 0..profile.len() - 1 {
        for j in 0..seg {
            let (a, b) = ((i * seg + j) as u32, (i * seg + (j + 1) % seg) as u32);
            let (c, d) = (a + seg as u32, b + seg as u32);
            if profile[i].0 > 0.0 {
                tris.push([a, c, b]);
            }
            if profile[i + 1].0 > 0.0 {
                tris.push([b, c, d]);
            }
        }
    }
    orient_outward(&verts, &mut tris);
    mesh(verts, tris)
}

/// Profile of a sphere of radius `r` centred at height `z` (the half with sign `half`, or
/// both for 0), from the top down.
pub(super) fn sphere_profile(r: f32, z: f32, half: i32, rows: usize) -> Vec<(f32, f32)> {
    (0..=rows)
        .map(|i| std::f32::consts::PI * i as f32 / rows as f32)
        .filter(|th| match half {
            1 => *th <= std::f32::consts::FRAC_PI_2 + 1e-6,
            -1 => *th >= std::f32::consts::FRAC_PI_2 - 1e-6,
            _ => true,
        })
        .map(|th| (r * th.sin(), z + r * th.cos()))
        .collect()
}
