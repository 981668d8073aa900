//! A geom's surface for one frame: its colour by MuJoCo's rule and its material's emission
//! and specular terms.

use mujoco_rs::prelude::MjModel;

/// MuJoCo's default geom rgba: a geom whose rgba still equals it shows its material's.
const DEFAULT_RGBA: [f32; 4] = [0.5, 0.5, 0.5, 1.0];

/// Surface properties of one geom for one frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Surface {
    pub(super) rgba: [f32; 4],
    pub(super) emission: f32,
    pub(super) specular: f32,
    /// OpenGL's exponent: 128 x MuJoCo's shininess.
    pub(super) exponent: f32,
    /// The cosine under which the specular highlight is below 1e-3 (skipped).
    pub(super) spec_floor: f32,
}

/// Geom `g`'s colour and material for this frame (MuJoCo's rule: the material's rgba unless
/// the geom's rgba differs from the default).
pub(super) fn surface(model: &MjModel, g: usize) -> Surface {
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
