//! Square RGB frame resizing for dataset import (`--image-size`): separable pixel-area
//! averaging when shrinking (each output pixel is the mean of the source area it covers, so
//! no aliasing from 224 -> 64), bilinear when growing.

/// Weights of the source pixels that make output pixel `i` of `dst` (from `src` pixels).
fn taps(src: usize, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|i| {
            if scale >= 1.0 {
                let (lo, hi) = (i as f64 * scale, (i + 1) as f64 * scale);
                let mut w = Vec::new();
                let mut j = lo.floor() as usize;
                while (j as f64) < hi && j < src {
                    let cover = (hi.min(j as f64 + 1.0) - lo.max(j as f64)) / scale;
                    if cover > 0.0 {
                        w.push((j, cover as f32));
                    }
                    j += 1;
                }
                w
            } else {
                let x = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f64);
                let j = x.floor() as usize;
                let f = (x - j as f64) as f32;
                if j + 1 < src {
                    vec![(j, 1.0 - f), (j + 1, f)]
                } else {
                    vec![(j, 1.0)]
                }
            }
        })
        .collect()
}

/// Resizes `frames` (`n` frames of `src` x `src` x 3 bytes) to `dst` x `dst`, frames in parallel.
pub fn resize_frames(frames: &[u8], n: usize, src: usize, dst: usize) -> Vec<u8> {
    use rayon::prelude::*;
    if src == dst {
        return frames[..n * src * src * 3].to_vec();
    }
    let t = taps(src, dst);
    let mut out = vec![0u8; n * dst * dst * 3];
    out.par_chunks_exact_mut(dst * dst * 3)
        .zip(frames.par_chunks_exact(src * src * 3))
        .for_each(|(o, f)| resize_one(f, o, src, dst, &t));
    out
}

/// One frame: rows first (src -> dst columns per source row), then columns.
fn resize_one(f: &[u8], out: &mut [u8], src: usize, dst: usize, t: &[Vec<(usize, f32)>]) {
    let mut rows = vec![0f32; src * dst * 3];
    for y in 0..src {
        for (x, taps) in t.iter().enumerate() {
            for c in 0..3 {
                rows[(y * dst + x) * 3 + c] = taps.iter().map(|(j, w)| f[(y * src + j) * 3 + c] as f32 * w).sum();
            }
        }
    }
    for (y, taps) in t.iter().enumerate() {
        for x in 0..dst {
            for c in 0..3 {
                let v: f32 = taps.iter().map(|(j, w)| rows[(j * dst + x) * 3 + c] * w).sum();
                out[(y * dst + x) * 3 + c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shrinking_averages_areas() {
        // 4x4 -> 2x2: each output is the mean of one 2x2 quadrant.
        let mut f = vec![0u8; 4 * 4 * 3];
        for y in 0..4 {
            for x in 0..4 {
                let v = if x < 2 { 0 } else { 200 } + if y < 2 { 0 } else { 40 } + (x % 2) as u8 * 10;
                f[(y * 4 + x) * 3..][..3].fill(v);
            }
        }
        let out = resize_frames(&f, 1, 4, 2);
        assert_eq!(out.iter().step_by(3).copied().collect::<Vec<_>>(), [5, 205, 45, 245]);
        // 3 -> 2 covers fractional pixels: weights per output sum to 1.
        for w in taps(224, 64) {
            assert!((w.iter().map(|(_, w)| w).sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn constant_frames_stay_constant() {
        let f = vec![77u8; 5 * 5 * 3 * 2];
        assert!(resize_frames(&f, 2, 5, 8).iter().all(|v| *v == 77));
        assert!(resize_frames(&f, 2, 5, 3).iter().all(|v| *v == 77));
        assert_eq!(resize_frames(&f, 2, 5, 3).len(), 2 * 3 * 3 * 3);
    }
}
