//! The skybox: its six faces read from the model's skybox texture, and its colour along a
//! view direction.

use mujoco_rs::prelude::{MjModel, MjtTexture};

use super::vec3::V3;

/// The skybox's six square faces (MuJoCo's order: +x, -x, up, down, and the two
/// remaining horizontal faces), RGB bytes.
#[derive(Debug, Clone)]
pub(super) struct Skybox {
    size: usize,
    data: Vec<u8>,
}

impl Skybox {
    /// The skybox colour seen along world direction `d` (nearest texel).
    pub(super) fn colour(&self, d: V3) -> V3 {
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

pub(super) fn skybox(model: &MjModel) -> Option<Skybox> {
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
