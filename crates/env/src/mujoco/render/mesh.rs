//! The triangle meshes geoms are drawn as, at several detail levels: primitives tessellated
//! (see `primitives`), MuJoCo meshes simplified by vertex clustering.

use std::collections::HashMap;

use mujoco_rs::prelude::{MjModel, MjtGeomBase};

use super::primitives::{ROUND_SEGMENTS, box_mesh, revolve, sphere_profile};
use super::vec3::{V3, dot};

/// Vertex-clustering cell sizes (metres) of the precomputed mesh levels, finest first.
pub(super) const LOD_CELLS: [f32; 4] = [0.0015, 0.003, 0.006, 0.012];

/// A triangle mesh in its geom's frame, outward faces counter-clockwise.
#[derive(Debug, Clone, Default)]
pub(super) struct Mesh {
    pub(super) verts: Vec<V3>,
    pub(super) tris: Vec<[u32; 3]>,
    /// Largest distance of a vertex from the geom's origin (view culling).
    pub(super) radius: f32,
}

/// A geom drawn as triangles, at each of [`LOD_CELLS`]'s detail levels.
#[derive(Debug, Clone)]
pub(super) struct Shape {
    pub(super) geom: usize,
    pub(super) lods: Vec<Mesh>,
}

/// Simplifies a mesh by vertex clustering: vertices in one cubic cell of side `cell` become
/// their mean, and faces left with fewer than three distinct corners are dropped. Also welds
/// MuJoCo's per-face vertex copies.
fn cluster(verts: &[V3], tris: &[[u32; 3]], cell: f32) -> Mesh {
    let mut index: HashMap<[i32; 3], u32> = HashMap::new();
    let mut sums: Vec<([f64; 3], u32)> = Vec::new();
    let remap: Vec<u32> = verts
        .iter()
        .map(|v| {
            let key = v.map(|c| (c / cell).floor() as i32);
            let id = *index.entry(key).or_insert_with(|| {
                sums.push(([0.0; 3], 0));
                (sums.len() - 1) as u32
            });
            let s = &mut sums[id as usize];
            for (acc, c) in s.0.iter_mut().zip(v) {
                *acc += *c as f64;
            }
            s.1 += 1;
            id
        })
        .collect();
    let verts: Vec<V3> = sums.iter().map(|(s, n)| s.map(|c| (c / *n as f64) as f32)).collect();
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    for t in tris {
        let t = t.map(|i| remap[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            continue;
        }
        // One copy of each face, whichever corner it starts at.
        let r = t.iter().enumerate().min_by_key(|(_, v)| **v).unwrap().0;
        if seen.insert([t[r], t[(r + 1) % 3], t[(r + 2) % 3]]) {
            out.push(t);
        }
    }
    mesh(verts, out)
}

pub(super) fn mesh(verts: Vec<V3>, tris: Vec<[u32; 3]>) -> Mesh {
    let radius = verts.iter().map(|v| dot(*v, *v).sqrt()).fold(0.0, f32::max);
    Mesh { verts, tris, radius }
}

/// The triangles of geom `g`'s primitive or mesh, at each detail level; None for planes and
/// for what is not drawn.
pub(super) fn geom_lods(model: &MjModel, g: usize) -> Option<Vec<Mesh>> {
    let s = model.geom_size()[g].map(|v| v as f32);
    let rows = ROUND_SEGMENTS / 2;
    let one = |m: Mesh| Some(vec![m; LOD_CELLS.len()]);
    match model.geom_type()[g] {
        MjtGeomBase::mjGEOM_BOX => one(box_mesh(s)),
        MjtGeomBase::mjGEOM_SPHERE => one(revolve(&sphere_profile(s[0], 0.0, 0, rows), ROUND_SEGMENTS)),
        MjtGeomBase::mjGEOM_ELLIPSOID => {
            let mut m = revolve(&sphere_profile(1.0, 0.0, 0, rows), ROUND_SEGMENTS);
            m.verts
                .iter_mut()
                .for_each(|v| *v = [v[0] * s[0], v[1] * s[1], v[2] * s[2]]);
            one(mesh(m.verts, m.tris))
        }
        MjtGeomBase::mjGEOM_CAPSULE => {
            let mut p = sphere_profile(s[0], s[1], 1, rows);
            p.extend(sphere_profile(s[0], -s[1], -1, rows));
            one(revolve(&p, ROUND_SEGMENTS))
        }
        MjtGeomBase::mjGEOM_CYLINDER => one(revolve(
            &[(0.0, s[1]), (s[0], s[1]), (s[0], -s[1]), (0.0, -s[1])],
            ROUND_SEGMENTS,
        )),
        MjtGeomBase::mjGEOM_MESH => {
            let id = usize::try_from(model.geom_dataid()[g]).ok()?;
            let (va, vn) = (model.mesh_vertadr()[id] as usize, model.mesh_vertnum()[id] as usize);
            let (fa, fnum) = (model.mesh_faceadr()[id] as usize, model.mesh_facenum()[id] as usize);
            let verts = &model.mesh_vert()[va..va + vn];
            let tris: Vec<[u32; 3]> = model.mesh_face()[fa..fa + fnum]
                .iter()
                .map(|f| f.map(|i| i as u32))
                .collect();
            Some(LOD_CELLS.iter().map(|&c| cluster(verts, &tris, c)).collect())
        }
        _ => None,
    }
}
