//! Frames of a MuJoCo scene drawn on the CPU from one of the model's cameras, standing in for
//! MuJoCo's OpenGL renderer (which the originals use through `mujoco.Renderer`) where no
//! OpenGL context exists. It follows the classic renderer's rules as far as a small
//! rasteriser can: the camera's perspective (`cam_fovy`, looking along its -z with y up, row 0
//! at the top as `mujoco.Renderer` returns it), the default `mjvOption` (geom groups 0-2),
//! MuJoCo's colour rule (a material's rgba unless the geom's own rgba was changed from the
//! default), the fixed-function lighting model (headlight plus the model's lights: ambient,
//! Lambert diffuse, Blinn-Phong specular, attenuation, spot cones), shadows of directional
//! lights that cast them (a shadow map, 2x2 filtered), alpha-blended translucent geoms drawn
//! after the opaque ones, far to near, a textured floor plane (mip-mapped, trilinear, the
//! texture modulating the lit colour) and the skybox, and 2x2 supersampling standing in for
//! the offscreen buffer's multisampling.
//!
//! Not drawn: shadows of spot and point lights, reflections, fog and haze, height fields and
//! SDF geoms, sites, and triangles that cross the camera's near plane (the scenes fastlewm
//! draws keep their geometry well in front of the camera). Meshes are simplified once, by
//! vertex clustering at a few cell sizes (the one used is about a pixel or finer), and shaded
//! per face rather than per vertex. Checked against MuJoCo's own frames by
//! `crates/env/tests/mujoco_frames.rs` (OGBench's cube-single, camera `front_pixels`).

use std::collections::HashMap;

use mujoco_rs::prelude::{MjData, MjModel, MjtGeomBase, MjtLightType, MjtObjBase, MjtTexture};

use crate::{EnvError, RgbImage};

type V3 = [f32; 3];

/// Supersampling factor per axis (MuJoCo's offscreen buffer is 4x multisampled).
const SAMPLES: usize = 2;
/// Vertex-clustering cell sizes (metres) of the precomputed mesh levels, finest first.
const LOD_CELLS: [f32; 4] = [0.0015, 0.003, 0.006, 0.012];
/// Segments around a tessellated sphere, capsule or cylinder.
const ROUND_SEGMENTS: usize = 24;
/// MuJoCo's default geom rgba: a geom whose rgba still equals it shows its material's.
const DEFAULT_RGBA: [f32; 4] = [0.5, 0.5, 0.5, 1.0];

/// A triangle mesh in its geom's frame, outward faces counter-clockwise.
#[derive(Debug, Clone, Default)]
struct Mesh {
    verts: Vec<V3>,
    tris: Vec<[u32; 3]>,
    /// Largest distance of a vertex from the geom's origin (view culling).
    radius: f32,
}

/// A geom drawn as triangles, at each of [`LOD_CELLS`]'s detail levels.
#[derive(Debug, Clone)]
struct Shape {
    geom: usize,
    lods: Vec<Mesh>,
}

/// A mip pyramid of an RGB texture, linear 0..1 values, level 0 first.
#[derive(Debug, Clone)]
struct Mips {
    levels: Vec<(usize, usize, Vec<V3>)>,
}

/// A plane geom, drawn exactly per pixel by intersecting the camera's rays with it.
#[derive(Debug, Clone)]
struct Plane {
    geom: usize,
    /// Half extents along the plane's x and y; 0 means unbounded (MuJoCo's infinite plane).
    half: [f64; 2],
    texture: Option<Mips>,
    /// Texture repeats over the plane's local unit square (see [`Plane::texcoord`]).
    repeat: [f64; 2],
}

/// The skybox's six square faces (MuJoCo's order: +x, -x, up, down, and the two
/// remaining horizontal faces), RGB bytes.
#[derive(Debug, Clone)]
struct Skybox {
    size: usize,
    data: Vec<u8>,
}

/// One light in the camera's frame, as the fixed-function pipeline evaluates it.
#[derive(Debug, Clone, Copy)]
struct Light {
    /// Unit vector towards the light for a directional light, else None.
    dir: Option<V3>,
    pos: V3,
    /// Unit spot axis and (cos cutoff, exponent) when the light is a spot OpenGL accepts.
    spot: Option<(V3, f32, f32)>,
    ambient: V3,
    diffuse: V3,
    specular: V3,
    attenuation: V3,
    /// Whether this light casts shadows (directional lights only, see [`ShadowMap`]).
    casts_shadow: bool,
}

/// Where a directional light is blocked: the scene's opaque geoms rasterised orthographically
/// along the light, keeping per cell the nearest depth to the light (a shadow map).
struct ShadowMap {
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
    fn build(w: V3, meshes: &[(Vec<V3>, &[[u32; 3]])], cell: f32) -> Option<Self> {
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
    fn light_at(&self, p: V3) -> f32 {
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

/// The lights of one frame and the shadow maps of those that cast shadows.
struct Lighting {
    lights: Vec<Light>,
    shadows: Vec<Option<ShadowMap>>,
}

impl Lighting {
    /// The fixed-function colour of a surface point `p` with unit normal `n`, both in the
    /// camera's frame (the eye at the origin), before clamping to 0..1; a shadowed light
    /// keeps only its ambient part.
    fn shade(&self, s: &Surface, base: V3, p: V3, n: V3) -> V3 {
        let mut c = scale(base, s.emission);
        let view = normalize(scale(p, -1.0));
        for (l, shadow) in self.lights.iter().zip(&self.shadows) {
            let (to_light, mut k) = match l.dir {
                Some(d) => (d, 1.0),
                None => {
                    let d = sub(l.pos, p);
                    let dist = dot(d, d).sqrt();
                    let a = l.attenuation;
                    (
                        scale(d, 1.0 / dist.max(1e-9)),
                        1.0 / (a[0] + a[1] * dist + a[2] * dist * dist).max(1e-9),
                    )
                }
            };
            if let Some((axis, cos_cut, exponent)) = l.spot {
                let c = -dot(to_light, axis);
                k *= if c >= cos_cut { c.max(0.0).powf(exponent) } else { 0.0 };
            }
            if k == 0.0 {
                continue;
            }
            let mut term = [0.0f32; 3];
            for i in 0..3 {
                term[i] = l.ambient[i] * base[i];
            }
            let ndl = dot(n, to_light);
            if ndl > 0.0 {
                let lit = shadow.as_ref().map_or(1.0, |m| m.light_at(p));
                if lit > 0.0 {
                    let mut spec = 0.0;
                    if s.specular > 0.0 && l.specular != [0.0; 3] {
                        let nh = dot(n, normalize(add(to_light, view)));
                        // Below this the highlight is under 1/1000.
                        if nh > s.spec_floor {
                            spec = s.specular * nh.powf(s.exponent);
                        }
                    }
                    for i in 0..3 {
                        term[i] += lit * (l.diffuse[i] * base[i] * ndl + l.specular[i] * spec);
                    }
                }
            }
            c = add(c, scale(term, k));
        }
        c
    }
}

/// Surface properties of one geom for one frame.
#[derive(Debug, Clone, Copy)]
struct Surface {
    rgba: [f32; 4],
    emission: f32,
    specular: f32,
    /// OpenGL's exponent: 128 x MuJoCo's shininess.
    exponent: f32,
    /// The cosine under which the specular highlight is below 1e-3 (skipped).
    spec_floor: f32,
}

/// Precomputed per model: the camera, each visible geom's triangles in its own frame, the
/// planes with their textures, the skybox. Colours, alpha and lights are read per frame from
/// the model (the originals change the target marker's alpha between frames).
#[derive(Debug, Clone)]
pub struct SceneRenderer {
    camera: usize,
    shapes: Vec<Shape>,
    planes: Vec<Plane>,
    skybox: Option<Skybox>,
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt();
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}

/// A rigid transform `x -> rot * x + pos`, `rot` row-major.
#[derive(Debug, Clone, Copy)]
struct Frame3 {
    rot: [f32; 9],
    pos: V3,
}

impl Frame3 {
    fn apply(&self, v: V3) -> V3 {
        let r = &self.rot;
        [
            r[0] * v[0] + r[1] * v[1] + r[2] * v[2] + self.pos[0],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2] + self.pos[1],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2] + self.pos[2],
        ]
    }
    fn rotate(&self, v: V3) -> V3 {
        let r = &self.rot;
        [
            r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
            r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
            r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
        ]
    }
}

/// The camera-from-world transform of camera pose (`xpos`, `xmat`), and the camera-from-geom
/// transform of a geom pose (world-from-geom `xpos`, `xmat`) under it, in f32.
fn camera_from_world(xpos: &[f64; 3], xmat: &[f64; 9]) -> Frame3 {
    // Rows of the inverse rotation are the camera's axes (xmat's columns).
    let mut rot = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            rot[3 * i + j] = xmat[3 * j + i] as f32;
        }
    }
    let p = [xpos[0] as f32, xpos[1] as f32, xpos[2] as f32];
    let f = Frame3 { rot, pos: [0.0; 3] };
    let t = f.rotate(p);
    Frame3 {
        rot,
        pos: [-t[0], -t[1], -t[2]],
    }
}

fn camera_from_geom(cam: &Frame3, xpos: &[f64; 3], xmat: &[f64; 9]) -> Frame3 {
    let mut rot = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            rot[3 * i + j] = (0..3).map(|k| cam.rot[3 * i + k] * xmat[3 * k + j] as f32).sum();
        }
    }
    Frame3 {
        rot,
        pos: cam.apply([xpos[0] as f32, xpos[1] as f32, xpos[2] as f32]),
    }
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

fn mesh(verts: Vec<V3>, tris: Vec<[u32; 3]>) -> Mesh {
    let radius = verts.iter().map(|v| dot(*v, *v).sqrt()).fold(0.0, f32::max);
    Mesh { verts, tris, radius }
}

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
fn box_mesh(h: V3) -> Mesh {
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
fn revolve(profile: &[(f32, f32)], seg: usize) -> Mesh {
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
fn sphere_profile(r: f32, z: f32, half: i32, rows: usize) -> Vec<(f32, f32)> {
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

/// The triangles of geom `g`'s primitive or mesh, at each detail level; None for planes and
/// for what is not drawn.
fn geom_lods(model: &MjModel, g: usize) -> Option<Vec<Mesh>> {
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

/// The texture bound to material `mat` (its RGB role, else its user role).
fn material_texture(model: &MjModel, mat: usize) -> Option<usize> {
    let ids = model.mat_texid()[mat];
    [1, 0].iter().find_map(|&r| usize::try_from(ids[r]).ok())
}

/// A 2-D texture's mip pyramid (box-filtered halvings, as `glGenerateMipmap` builds).
fn mips(model: &MjModel, tex: usize) -> Option<Mips> {
    if model.tex_type()[tex] != MjtTexture::mjTEXTURE_2D {
        return None;
    }
    let (w, h, nc) = (
        model.tex_width()[tex] as usize,
        model.tex_height()[tex] as usize,
        model.tex_nchannel()[tex] as usize,
    );
    let adr = usize::try_from(model.tex_adr()[tex]).ok()?;
    let raw = model.tex_data().get(adr..adr + w * h * nc)?;
    let mut base = Vec::with_capacity(w * h);
    for p in raw.chunks_exact(nc) {
        let c = |k: usize| p[k.min(nc - 1)] as f32 / 255.0;
        base.push([c(0), c(1), c(2)]);
    }
    let mut levels = vec![(w, h, base)];
    loop {
        let (w, h, prev) = levels.last().unwrap();
        let (w, h) = (*w, *h);
        if w == 1 && h == 1 {
            break;
        }
        let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
        let mut next = Vec::with_capacity(nw * nh);
        for y in 0..nh {
            for x in 0..nw {
                let mut s = [0.0f32; 3];
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let p = prev[(2 * y + dy).min(h - 1) * w + (2 * x + dx).min(w - 1)];
                    s = add(s, p);
                }
                next.push(scale(s, 0.25));
            }
        }
        levels.push((nw, nh, next));
    }
    Some(Mips { levels })
}

impl Mips {
    /// Bilinear lookup with wrapping (GL_REPEAT) at level `l`.
    fn bilinear(&self, l: usize, s: f64, t: f64) -> V3 {
        let (w, h, data) = &self.levels[l];
        let (w, h) = (*w, *h);
        let x = (s - s.floor()) * w as f64 - 0.5;
        let y = (t - t.floor()) * h as f64 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        // x0 is in -1..w-1 here.
        let wrap = |v: f64, n: usize| {
            if v < 0.0 {
                n - 1
            } else if v as usize >= n {
                0
            } else {
                v as usize
            }
        };
        let (xa, xb) = (wrap(x0, w), wrap(x0 + 1.0, w));
        let (ya, yb) = (wrap(y0, h), wrap(y0 + 1.0, h));
        let lerp = |a: V3, b: V3, f: f32| add(scale(a, 1.0 - f), scale(b, f));
        let top = lerp(data[ya * w + xa], data[ya * w + xb], fx);
        let bottom = lerp(data[yb * w + xa], data[yb * w + xb], fx);
        lerp(top, bottom, fy)
    }

    /// Trilinear lookup at texture coordinates (s, t) with a footprint of `texels` level-0
    /// texels per pixel.
    fn sample(&self, s: f64, t: f64, texels: f64) -> V3 {
        let lambda = texels.max(1e-9).log2().clamp(0.0, (self.levels.len() - 1) as f64);
        let l0 = lambda.floor() as usize;
        let f = (lambda - l0 as f64) as f32;
        let a = self.bilinear(l0, s, t);
        if f == 0.0 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.bilinear(l0 + 1, s, t);
        add(scale(a, 1.0 - f), scale(b, f))
    }
}

impl Plane {
    /// Texture coordinates of plane-local point (x, y). One repeat spans the plane's local
    /// unit square scaled by its size (a non-uniform material) or two world units (a uniform
    /// one), centred on the plane's origin; t runs against y (image rows go down). Checked for
    /// OGBench's 1 m floor, where both rules agree.
    fn texcoord(&self, x: f64, y: f64) -> (f64, f64) {
        (0.5 + 0.5 * self.repeat[0] * x, 0.5 - 0.5 * self.repeat[1] * y)
    }
}

impl Skybox {
    /// The skybox colour seen along world direction `d` (nearest texel).
    fn colour(&self, d: V3) -> V3 {
        let [x, y, z] = d;
        let (ax, ay, az) = (x.abs(), y.abs(), z.abs());
        // (face, horizontal coordinate, vertical coordinate) in -1..1, vertical down.
        let (face, u, v) = if az >= ax && az >= ay {
            if z > 0.0 {
                (2, y / az, x / az)
            } else {
                (3, y / az, -x / az)
            }
        } else if ax >= ay {
            if x > 0.0 {
                (0, y / ax, -z / ax)
            } else {
                (1, -y / ax, -z / ax)
            }
        } else if y > 0.0 {
            (4, -x / ay, -z / ay)
        } else {
            (5, x / ay, -z / ay)
        };
        let n = self.size;
        let px = (((u + 1.0) * 0.5 * n as f32) as usize).min(n - 1);
        let py = (((v + 1.0) * 0.5 * n as f32) as usize).min(n - 1);
        let i = ((face * n + py) * n + px) * 3;
        [0, 1, 2].map(|k| self.data[i + k] as f32 / 255.0)
    }
}

fn skybox(model: &MjModel) -> Option<Skybox> {
    let tex = (0..model.tex_type().len()).find(|&t| model.tex_type()[t] == MjtTexture::mjTEXTURE_SKYBOX)?;
    let (w, h, nc) = (
        model.tex_width()[tex] as usize,
        model.tex_height()[tex] as usize,
        model.tex_nchannel()[tex] as usize,
    );
    if h != 6 * w || nc < 3 {
        return None;
    }
    let adr = usize::try_from(model.tex_adr()[tex]).ok()?;
    let raw = model.tex_data().get(adr..adr + w * h * nc)?;
    let data = raw.chunks_exact(nc).flat_map(|p| [p[0], p[1], p[2]]).collect();
    Some(Skybox { size: w, data })
}

/// Geom `g`'s colour and material for this frame (MuJoCo's rule: the material's rgba unless
/// the geom's rgba differs from the default).
fn surface(model: &MjModel, g: usize) -> Surface {
    let own = model.geom_rgba()[g];
    let mut s = match usize::try_from(model.geom_matid()[g]) {
        Ok(m) => Surface {
            rgba: if own != DEFAULT_RGBA { own } else { model.mat_rgba()[m] },
            emission: model.mat_emission()[m],
            specular: model.mat_specular()[m],
            exponent: 128.0 * model.mat_shininess()[m],
            spec_floor: 0.0,
        },
        // MuJoCo's material defaults.
        Err(_) => Surface {
            rgba: own,
            emission: 0.0,
            specular: 0.5,
            exponent: 64.0,
            spec_floor: 0.0,
        },
    };
    s.spec_floor = if s.exponent > 0.0 {
        1e-3f32.powf(1.0 / s.exponent)
    } else {
        0.0
    };
    s
}

/// Whether geom `g` is drawn under the default `mjvOption` (groups 0, 1 and 2).
fn visible_group(model: &MjModel, g: usize) -> bool {
    (0..3).contains(&model.geom_group()[g])
}

/// The lights of this frame in the camera's frame: the headlight (directional, from the
/// camera) and the model's active lights.
fn lights(model: &MjModel, data: &MjData<Box<MjModel>>, cam: &Frame3) -> Vec<Light> {
    let mut out = Vec::new();
    let vis = model.vis();
    let head = &vis.headlight;
    if head.active != 0 {
        out.push(Light {
            dir: Some([0.0, 0.0, 1.0]),
            pos: [0.0; 3],
            spot: None,
            ambient: head.ambient,
            diffuse: head.diffuse,
            specular: head.specular,
            attenuation: [1.0, 0.0, 0.0],
            casts_shadow: false,
        });
    }
    for l in 0..model.light_type().len() {
        if !model.light_active()[l] {
            continue;
        }
        let xdir = data.light_xdir()[l].map(|v| v as f32);
        let xpos = data.light_xpos()[l].map(|v| v as f32);
        let dir_c = normalize(cam.rotate(xdir));
        let (dir, spot) = match model.light_type()[l] {
            MjtLightType::mjLIGHT_DIRECTIONAL => (Some(scale(dir_c, -1.0)), None),
            MjtLightType::mjLIGHT_SPOT => {
                // OpenGL takes spot cutoffs of at most 90 degrees (or 180); MuJoCo passes the
                // model's value on, so a wider one leaves the light an unbounded point light.
                let cutoff = model.light_cutoff()[l];
                let spot = (cutoff <= 90.0).then(|| (dir_c, cutoff.to_radians().cos(), model.light_exponent()[l]));
                (None, spot)
            }
            MjtLightType::mjLIGHT_POINT => (None, None),
            _ => continue,
        };
        out.push(Light {
            dir,
            pos: cam.apply(xpos),
            spot,
            ambient: model.light_ambient()[l],
            diffuse: model.light_diffuse()[l],
            specular: model.light_specular()[l],
            attenuation: model.light_attenuation()[l],
            casts_shadow: dir.is_some() && model.light_castshadow()[l],
        });
    }
    out
}

fn clamp01(c: V3) -> V3 {
    c.map(|v| v.clamp(0.0, 1.0))
}

/// Colour, alpha-free, and inverse-depth buffers at the supersampled size.
struct Buffers {
    w: usize,
    h: usize,
    rgb: Vec<V3>,
    /// 1 / depth of the nearest opaque surface (0: none).
    inv_depth: Vec<f32>,
}

/// The camera's projection: pixels of the supersampled buffer from camera-frame points.
#[derive(Debug, Clone, Copy)]
struct Projection {
    /// tan of half the horizontal and vertical fields of view.
    tan_x: f32,
    tan_y: f32,
    w: f32,
    h: f32,
    znear: f32,
}

impl Projection {
    /// (x, y, depth) in buffer pixels of camera-frame point `p`.
    fn project(&self, p: V3) -> [f32; 3] {
        let d = -p[2];
        let x = (p[0] / (d * self.tan_x) + 1.0) * 0.5 * self.w;
        let y = (1.0 - p[1] / (d * self.tan_y)) * 0.5 * self.h;
        [x, y, d]
    }

    /// The camera-frame ray (z = -1) through buffer position (x, y).
    fn ray(&self, x: f32, y: f32) -> V3 {
        [
            (2.0 * x / self.w - 1.0) * self.tan_x,
            (1.0 - 2.0 * y / self.h) * self.tan_y,
            -1.0,
        ]
    }

    /// Whether a sphere at camera-frame `c` of radius `r` may be in view.
    fn sees(&self, c: V3, r: f32) -> bool {
        let out = |nx: f32, ny: f32, t: f32| (nx * c[0] + ny * c[1] + t * c[2]) / (1.0 + t * t).sqrt() > r;
        -c[2] + r >= self.znear
            && !out(1.0, 0.0, self.tan_x)
            && !out(-1.0, 0.0, self.tan_x)
            && !out(0.0, 1.0, self.tan_y)
            && !out(0.0, -1.0, self.tan_y)
    }
}

/// Calls `f(sample index, inverse depth)` for each buffer sample whose centre lies in the
/// projected triangle `s`, which must face the camera (clockwise on the y-down buffer).
fn scan(s: &[[f32; 3]; 3], w: usize, h: usize, mut f: impl FnMut(usize, f32)) {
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

impl SceneRenderer {
    /// Precomputes what `model` draws from camera `camera`. Fails with [`EnvError::Scene`] if
    /// the model has no such camera.
    pub fn new(model: &MjModel, camera: &str) -> Result<Self, EnvError> {
        let camera_id = model.name_to_id(MjtObjBase::mjOBJ_CAMERA, camera).ok_or_else(|| {
            let known: Vec<&str> = (0..model.cam_fovy().len())
                .filter_map(|c| model.id_to_name(MjtObjBase::mjOBJ_CAMERA, c))
                .collect();
            EnvError::Scene {
                path: format!("camera '{camera}'"),
                reason: format!("not in the model (its cameras: {})", known.join(", ")),
            }
        })?;
        let mut shapes = Vec::new();
        let mut planes = Vec::new();
        for g in 0..model.geom_type().len() {
            if !visible_group(model, g) {
                continue;
            }
            if model.geom_type()[g] == MjtGeomBase::mjGEOM_PLANE {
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
                planes.push(Plane {
                    geom: g,
                    half: [size[0], size[1]],
                    texture,
                    repeat,
                });
            } else if let Some(lods) = geom_lods(model, g) {
                shapes.push(Shape { geom: g, lods });
            }
        }
        Ok(SceneRenderer {
            camera: camera_id,
            shapes,
            planes,
            skybox: skybox(model),
        })
    }

    /// Triangles of each detail level summed over the drawn geoms (for reports).
    pub fn triangle_counts(&self) -> Vec<usize> {
        (0..LOD_CELLS.len())
            .map(|l| self.shapes.iter().map(|s| s.lods[l].tris.len()).sum())
            .collect()
    }

    /// Draws the scene as `data` holds it (after `mj_forward` or a step: geom and camera
    /// poses) into `img`, at `img`'s size.
    pub fn draw(&self, model: &MjModel, data: &MjData<Box<MjModel>>, img: &mut RgbImage) {
        let (w, h) = (img.width * SAMPLES, img.height * SAMPLES);
        if w == 0 || h == 0 {
            return;
        }
        let cam = camera_from_world(&data.cam_xpos()[self.camera], &data.cam_xmat()[self.camera]);
        let fovy = (model.cam_fovy()[self.camera] as f32).to_radians();
        let tan_y = (0.5 * fovy).tan();
        let proj = Projection {
            tan_x: tan_y * img.width as f32 / img.height as f32,
            tan_y,
            w: w as f32,
            h: h as f32,
            znear: model.vis().map.znear * model.stat().extent as f32,
        };
        // Finest level whose cells are no larger than a pixel at half a metre; shadows from
        // the next coarser one.
        let pixel = 2.0 * tan_y * 0.5 / img.height as f32;
        let lod = LOD_CELLS.iter().rposition(|&c| c <= pixel).unwrap_or(0);
        let shadow_lod = (lod + 1).min(LOD_CELLS.len() - 1);
        // This frame's colours and camera-frame poses of the drawn geoms.
        let placed: Vec<(&Shape, Frame3, Surface)> = self
            .shapes
            .iter()
            .filter_map(|shape| {
                let g = shape.geom;
                let surf = surface(model, g);
                (surf.rgba[3] > 0.0).then(|| {
                    (
                        shape,
                        camera_from_geom(&cam, &data.geom_xpos()[g], &data.geom_xmat()[g]),
                        surf,
                    )
                })
            })
            .collect();
        let lights = lights(model, data, &cam);
        let shadows = lights
            .iter()
            .map(|l| {
                if !l.casts_shadow {
                    return None;
                }
                let occluders: Vec<(Vec<V3>, &[[u32; 3]])> = placed
                    .iter()
                    .filter(|(_, _, surf)| surf.rgba[3] >= 1.0)
                    .map(|(shape, f, _)| {
                        let m = &shape.lods[shadow_lod];
                        (m.verts.iter().map(|&v| f.apply(v)).collect(), &m.tris[..])
                    })
                    .collect();
                ShadowMap::build(scale(l.dir?, -1.0), &occluders, 2.0 * pixel)
            })
            .collect();
        let lighting = Lighting { lights, shadows };
        let mut buf = Buffers {
            w,
            h,
            rgb: vec![[0.0; 3]; w * h],
            inv_depth: vec![0.0; w * h],
        };
        self.background(model, data, &cam, &proj, &lighting, &mut buf);
        let mut translucent = Vec::new();
        let mut scratch = Vec::new();
        for (shape, to_cam, surf) in &placed {
            let m = &shape.lods[lod];
            if !proj.sees(to_cam.pos, m.radius) {
                continue;
            }
            if surf.rgba[3] < 1.0 {
                translucent.push((to_cam.pos[2], m, to_cam, surf));
                continue;
            }
            draw_mesh(m, to_cam, surf, &proj, &lighting, &mut buf, &mut scratch, false);
        }
        // Far to near, blended over what is there, depth tested but not written.
        translucent.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, m, to_cam, surf) in translucent {
            draw_mesh(m, to_cam, surf, &proj, &lighting, &mut buf, &mut scratch, true);
        }
        resolve(&buf, img);
    }

    /// Skybox and planes: per sample depth, per output pixel colour (multisampling shades a
    /// surface once per pixel).
    fn background(
        &self,
        model: &MjModel,
        data: &MjData<Box<MjModel>>,
        cam: &Frame3,
        proj: &Projection,
        lighting: &Lighting,
        buf: &mut Buffers,
    ) {
        let (out_w, out_h) = (buf.w / SAMPLES, buf.h / SAMPLES);
        let sp = SAMPLES as f32;
        let placed: Vec<(&Plane, Frame3, Surface)> = self
            .planes
            .iter()
            .filter_map(|plane| {
                let g = plane.geom;
                let surf = surface(model, g);
                (surf.rgba[3] > 0.0).then(|| {
                    (
                        plane,
                        camera_from_geom(cam, &data.geom_xpos()[g], &data.geom_xmat()[g]),
                        surf,
                    )
                })
            })
            .collect();
        // Opaque planes go first and the sky fills what they leave (the skybox texture is
        // large, so its lookups are costly); a translucent plane needs the sky behind it.
        let sky_first = placed.iter().any(|(_, _, surf)| surf.rgba[3] < 1.0);
        let sky = |buf: &mut Buffers| {
            let Some(sb) = &self.skybox else {
                return;
            };
            // A camera-frame vector's world direction is cam.rot^T times it.
            let r = &cam.rot;
            for y in 0..out_h {
                for x in 0..out_w {
                    let rows = (0..SAMPLES).map(|dy| (y * SAMPLES + dy) * buf.w + x * SAMPLES);
                    if !sky_first
                        && rows
                            .clone()
                            .all(|i| buf.inv_depth[i..i + SAMPLES].iter().all(|&d| d > 0.0))
                    {
                        continue;
                    }
                    let c = proj.ray((x as f32 + 0.5) * sp, (y as f32 + 0.5) * sp);
                    let d = [0, 1, 2].map(|i| r[i] * c[0] + r[3 + i] * c[1] + r[6 + i] * c[2]);
                    let colour = sb.colour(d);
                    for i in rows {
                        for j in i..i + SAMPLES {
                            if buf.inv_depth[j] == 0.0 {
                                buf.rgb[j] = colour;
                            }
                        }
                    }
                }
            }
        };
        if sky_first {
            sky(buf);
        }
        for (plane, f, surf) in &placed {
            self.draw_plane(plane, f, surf, proj, lighting, buf);
        }
        if !sky_first {
            sky(buf);
        }
    }

    /// One plane placed by `f` (camera from plane), exactly: each sample's ray meets it.
    fn draw_plane(
        &self,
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
}

/// Rasterises one mesh placed by `to_cam`, flat-shaded per face; translucent meshes blend
/// over the buffer without writing depth.
#[allow(clippy::too_many_arguments)]
fn draw_mesh(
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

/// Averages each pixel's samples into `img` (8-bit, rounded).
fn resolve(buf: &Buffers, img: &mut RgbImage) {
    let n = (SAMPLES * SAMPLES) as f32;
    for y in 0..img.height {
        for x in 0..img.width {
            let mut s = [0.0f32; 3];
            for dy in 0..SAMPLES {
                for dx in 0..SAMPLES {
                    s = add(s, buf.rgb[(y * SAMPLES + dy) * buf.w + x * SAMPLES + dx]);
                }
            }
            let i = (y * img.width + x) * 3;
            for (out, c) in img.data[i..i + 3].iter_mut().zip(s) {
                *out = (c / n * 255.0).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}
