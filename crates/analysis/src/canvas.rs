//! An RGB raster with the few primitives the image strips and episode videos need (dots, thick
//! and dashed lines, anti-aliased text in the embedded font, pasted images), and an atomic PNG
//! writer, so no system fonts or image libraries are needed. Charts are drawn with plotters
//! (crate::style).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::style::{FAMILY, ensure_font};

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

    /// Text in the embedded font (anti-aliased), `size` px high, anchored at (x, y) as `h`
    /// says (its left, centre or right) and at the top of its capitals.
    fn text_at(&mut self, s: &str, x: f64, y: f64, size: f64, c: [u8; 3], h: HPos) {
        if ensure_font().is_err() || s.is_empty() {
            return;
        }
        let style = (FAMILY, size)
            .into_font()
            .color(&RGBColor(c[0], c[1], c[2]))
            .pos(Pos::new(h, VPos::Top));
        let area = BitMapBackend::with_buffer(&mut self.px, (self.w as u32, self.h as u32)).into_drawing_area();
        // Only a failing font could fail here, and ensure_font has checked it.
        // plotters' ab_glyph text puts capitals' tops ~0.13 em above a top anchor.
        let _ = area.draw_text(s, &style, (x.round() as i32, (y + 0.13 * size).round() as i32));
        let _ = area.present();
    }

    /// Text with its top-left corner at (x, y), `size` px high.
    pub fn text(&mut self, s: &str, x: f64, y: f64, size: f64, c: [u8; 3]) {
        self.text_at(s, x, y, size, c, HPos::Left);
    }

    /// Text centred on x, its top at y.
    pub fn text_mid(&mut self, s: &str, x: f64, y: f64, size: f64, c: [u8; 3]) {
        self.text_at(s, x, y, size, c, HPos::Center);
    }

    /// Text ending at x, its top at y.
    pub fn text_right(&mut self, s: &str, x: f64, y: f64, size: f64, c: [u8; 3]) {
        self.text_at(s, x, y, size, c, HPos::Right);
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

/// The width in px of `s` in the embedded font at `size` px (0 when the font fails).
pub fn text_width(s: &str, size: f64) -> f64 {
    if ensure_font().is_err() {
        return 0.0;
    }
    (FAMILY, size).into_font().box_size(s).map_or(0.0, |(w, _)| w as f64)
}

/// `s` cut (with an ellipsis) to at most `max_w` px at `size` px.
pub fn fit_text(s: &str, size: f64, max_w: f64) -> String {
    if text_width(s, size) <= max_w {
        return s.to_string();
    }
    let chars: Vec<char> = s.chars().collect();
    (0..chars.len())
        .rev()
        .map(|n| chars[..n].iter().collect::<String>() + "…")
        .find(|t| text_width(t, size) <= max_w)
        .unwrap_or_default()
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

/// Reads an 8-bit RGB PNG back: width, height and pixels `[h, w, 3]` (tests and checks of
/// written figures).
pub fn read_png(path: &Path) -> Result<(usize, usize, Vec<u8>), String> {
    let fail = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::open(path).map_err(|e| fail(&e))?;
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| fail(&e))?;
    let size = reader.output_buffer_size().ok_or_else(|| fail(&"image too large"))?;
    let mut px = vec![0; size];
    let info = reader.next_frame(&mut px).map_err(|e| fail(&e))?;
    if (info.color_type, info.bit_depth) != (png::ColorType::Rgb, png::BitDepth::Eight) {
        return Err(fail(&format!(
            "{:?} {:?}, not 8-bit RGB",
            info.color_type, info.bit_depth
        )));
    }
    px.truncate(info.buffer_size());
    Ok((info.width as usize, info.height as usize, px))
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

    #[test]
    fn text_is_anti_aliased_and_fits_its_width() {
        let mut cv = Canvas::new(200, 40);
        cv.text("step 12", 4.0, 4.0, 20.0, [0, 0, 0]);
        let dark = cv.px.chunks_exact(3).filter(|p| p[0] < 60).count();
        let grey = cv.px.chunks_exact(3).filter(|p| p[0] > 60 && p[0] < 200).count();
        assert!(dark > 50 && grey > 20, "{dark} dark, {grey} grey pixels");
        // Nothing above the anchor's top or left of its x.
        assert!((0..4 * 200).all(|i| cv.px[i * 3] == 255));
        let w = text_width("step 12", 20.0);
        assert!(w > 40.0 && w < 120.0, "{w}");
        let cut = fit_text("a very long label indeed", 20.0, 80.0);
        assert!(cut.ends_with('…') && text_width(&cut, 20.0) <= 80.0, "{cut}");
    }
}
