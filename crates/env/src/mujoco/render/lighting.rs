//! The fixed-function lighting model: the headlight and the model's lights in the camera's
//! frame, and the shading of a surface point under them (with the shadow maps of those
//! that cast shadows).

use mujoco_rs::prelude::{MjData, MjModel, MjtLightType};

use super::frame::Frame3;
use super::shadow::ShadowMap;
use super::surface::Surface;
use super::vec3::{V3, add, dot, normalize, scale, sub};

/// One light in the camera's frame, as the fixed-function pipeline evaluates it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Light {
    /// Unit vector towards the light for a directional light, else None.
    pub(super) dir: Option<V3>,
    pos: V3,
    /// Unit spot axis and (cos cutoff, exponent) when the light is a spot OpenGL accepts.
    spot: Option<(V3, f32, f32)>,
    ambient: V3,
    diffuse: V3,
    specular: V3,
    attenuation: V3,
    /// Whether this light casts shadows (directional lights only, see [`ShadowMap`]).
    pub(super) casts_shadow: bool,
}

/// The lights of one frame and the shadow maps of those that cast shadows.
pub(super) struct Lighting {
    pub(super) lights: Vec<Light>,
    pub(super) shadows: Vec<Option<ShadowMap>>,
}

impl Lighting {
    /// The fixed-function colour of a surface point `p` with unit normal `n`, both in the
    /// camera's frame (the eye at the origin), before clamping to 0..1; a shadowed light
    /// keeps only its ambient part.
    pub(super) fn shade(&self, s: &Surface, base: V3, p: V3, n: V3) -> V3 {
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

/// The lights of this frame in the camera's frame: the headlight (directional, from the
/// camera) and the model's active lights.
pub(super) fn lights(model: &MjModel, data: &MjData<Box<MjModel>>, cam: &Frame3) -> Vec<Light> {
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
