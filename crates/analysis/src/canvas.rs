//! An RGB raster with the few primitives the charts and image strips need (dots, thick and
//! dashed lines, 8x8 bitmap text, pasted images), and an atomic PNG writer, so no system
//! fonts or image libraries are needed.

use std::path::Path;

use font8x8::UnicodeFonts;

/// Series colours of the charts, in order (matplotlib's first six).
pub const COLOURS: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

/// RGB pixels, row-major `[h, w, 3]`, white to start with.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<u8>,
}

impl Canvas {
    pub fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    pub fn dot(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A line `width` px thick; `dash` = (on, off) lengths in px, or None.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: [u8; 3], width: i64, dash: Option<(f64, f64)>) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt().max(1.0);
        let steps = (len * 2.0) as usize;
        for k in 0..=steps {
            let u = k as f64 / steps.max(1) as f64;
            if let Some((on, off)) = dash
                && (u * len) % (on + off) > on
            {
                continue;
            }
            let (x, y) = (a.0 + (b.0 - a.0) * u, a.1 + (b.1 - a.1) * u);
            for dx in 0..width {
                for dy in 0..width {
                    self.dot(x as i64 + dx - width / 2, y as i64 + dy - width / 2, c);
                }
            }
        }
    }

    /// Text with its top-left corner at (x, y), 8 px per character.
    pub fn text(&mut self, s: &str, x: f64, y: f64, c: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            if let Some(g) = font8x8::BASIC_FONTS.get(ch) {
                for (row, bits) in g.iter().enumerate() {
                    for col in 0..8 {
                        if bits >> col & 1 == 1 {
                            self.dot(x as i64 + 8 * i as i64 + col, y as i64 + row as i64, c);
                        }
                    }
                }
            }
        }
    }

    /// Text centred on x.
    /// A legend entry: a short thick line in `c` from `x + 14` to `x + 28` at height `y`, and
    /// `label` after it.
    pub fn legend_entry(&mut self, label: &str, x: f64, y: f64, c: [u8; 3]) {
        self.line((x + 14.0, y), (x + 28.0, y), c, 3, None);
        self.text(label, x + 34.0, y - 4.0, [0, 0, 0]);
    }

    pub fn text_mid(&mut self, s: &str, x: f64, y: f64, c: [u8; 3]) {
        self.text(s, x - 4.0 * s.chars().count() as f64, y, c);
    }

    /// Pastes an RGB image `[h, w, 3]` with its top-left corner at (x, y), scaled up by an
    /// integer factor (nearest neighbour), clipped at the canvas border.
    pub fn paste(&mut self, img: &[u8], w: usize, h: usize, x: usize, y: usize, scale: usize) {
        assert_eq!(img.len(), w * h * 3, "image is not {w}x{h} RGB");
        for r in 0..h * scale {
            for c in 0..w * scale {
                let (cx, cy) = (x + c, y + r);
                if cx < self.w && cy < self.h {
                    let src = ((r / scale) * w + c / scale) * 3;
                    let dst = (cy * self.w + cx) * 3;
                    self.px[dst..dst + 3].copy_from_slice(&img[src..src + 3]);
                }
            }
        }
    }
}

/// Writes RGB pixels `[h, w, 3]` as an 8-bit PNG, whole or not at all (fastlewm-files).
pub fn write_png(path: &Path, w: usize, h: usize, px: &[u8]) -> Result<(), String> {
    fastlewm_files::write_with(path, |out| {
        let mut enc = png::Encoder::new(out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer.write_image_data(px).map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })
    .map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paste_scales_and_clips() {
        let mut cv = Canvas::new(5, 3);
        let img = [10, 20, 30, 40, 50, 60]; // 2x1: two pixels
        cv.paste(&img, 2, 1, 2, 1, 2);
        let at = |x: usize, y: usize| &cv.px[(y * 5 + x) * 3..][..3];
        assert_eq!(at(2, 1), &[10, 20, 30]);
        assert_eq!(at(3, 2), &[10, 20, 30]);
        assert_eq!(at(4, 1), &[40, 50, 60]); // the second pixel's left half; its right is clipped
        assert_eq!(at(1, 1), &[255, 255, 255]);
        assert_eq!(at(2, 0), &[255, 255, 255]);
    }
}
