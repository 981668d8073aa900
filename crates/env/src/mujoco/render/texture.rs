//! 2-D textures of materials (the floor's): the mip pyramid and its trilinear lookups.

use mujoco_rs::prelude::{MjModel, MjtTexture};

use super::vec3::{V3, add, scale};

/// A mip pyramid of an RGB texture, linear 0..1 values, level 0 first.
#[derive(Debug, Clone)]
pub(super) struct Mips {
    pub(super) levels: Vec<(usize, usize, Vec<V3>)>,
}

/// The texture bound to material `mat` (its RGB role, else its user role).
pub(super) fn material_texture(model: &MjModel, mat: usize) -> Option<usize> {
    let ids = model.mat_texid()[mat];
    [1, 0].iter().find_map(|&r| usize::try_from(ids[r]).ok())
}

/// A 2-D texture's mip pyramid (box-filtered halvings, as `glGenerateMipmap` builds).
pub(super) fn mips(model: &MjModel, tex: usize) -> Option<Mips> {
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
    pub(super) fn sample(&self, s: f64, t: f64, texels: f64) -> V3 {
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
