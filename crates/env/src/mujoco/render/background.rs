//! What lies behind the geoms: the skybox and the planes, drawn before the meshes, in the
//! order that spares skybox lookups.

use mujoco_rs::prelude::{MjData, MjModel};

use super::SceneRenderer;
use super::buffer::{Buffers, SAMPLES};
use super::frame::{Frame3, camera_from_geom};
use super::lighting::Lighting;
use super::plane::{Plane, draw_plane};
use super::projection::Projection;
use super::surface::{Surface, surface};

impl SceneRenderer {
    /// Skybox and planes: per sample depth, per output pixel colour (multisampling shades a
    /// surface once per pixel).
    pub(super) fn background(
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
            draw_plane(plane, f, surf, proj, lighting, buf);
        }
        if !sky_first {
            sky(buf);
        }
    }
}
