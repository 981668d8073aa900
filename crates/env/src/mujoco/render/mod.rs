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

mod background;
mod buffer;
mod frame;
mod lighting;
mod mesh;
mod plane;
mod primitives;
mod projection;
mod raster;
mod shadow;
mod skybox;
mod surface;
mod texture;
mod vec3;

use mujoco_rs::prelude::{MjData, MjModel, MjtGeomBase, MjtObjBase};

use crate::{EnvError, RgbImage};

use buffer::{Buffers, SAMPLES, resolve};
use frame::{Frame3, camera_from_geom, camera_from_world};
use lighting::{Lighting, lights};
use mesh::{LOD_CELLS, Shape, geom_lods};
use plane::Plane;
use projection::Projection;
use raster::draw_mesh;
use shadow::ShadowMap;
use skybox::{Skybox, skybox};
use surface::{Surface, surface};
use vec3::{V3, scale};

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

/// Whether geom `g` is drawn under the default `mjvOption` (groups 0, 1 and 2).
fn visible_group(model: &MjModel, g: usize) -> bool {
    (0..3).contains(&model.geom_group()[g])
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
                planes.push(Plane::new(model, g));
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
}
