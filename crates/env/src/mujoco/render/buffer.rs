//! The supersampled frame buffer (colour and inverse depth) and its resolve into the output
//! image.

use crate::RgbImage;

use super::vec3::{V3, add};

/// Supersampling factor per axis (MuJoCo's offscreen buffer is 4x multisampled).
pub(super) const SAMPLES: usize = 2;

/// Colour, alpha-free, and inverse-depth buffers at the supersampled size.
pub(super) struct Buffers {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) rgb: Vec<V3>,
    /// 1 / depth of the nearest opaque surface (0: none).
    pub(super) inv_depth: Vec<f32>,
}

/// Averages each pixel's samples into `img` (8-bit, rounded).
pub(super) fn resolve(buf: &Buffers, img: &mut RgbImage) {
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
