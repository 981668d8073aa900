//! Row-wise normalisations over the last dimension: LayerNorm (biased variance, as burn) with an
//! optional affine, and the DiT `modulate(LN(x), shift, scale) = LN(x) (1 + scale) + shift` in the
//! same pass.
//!
//! Each runs its body compiled for AVX-512, or else AVX2, where the CPU has it (the crate is
//! built for the baseline x86-64, where these loops get 4-lane SSE), and sums in a tree over 16 lanes (a
//! plain sum of the lanes is a chain LLVM may not reassociate).

/// Mean and biased variance of a row, summed in 16 independent lanes so it vectorises.
#[inline(always)]
fn mean_var(x: &[f32]) -> (f32, f32) {
    let n = x.len() as f32;
    let sum = lane_sum(x, |v| v);
    let mean = sum / n;
    let var = lane_sum(x, |v| (v - mean) * (v - mean)) / n;
    (mean, var)
}

#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = x.chunks_exact(16);
    let rest = chunks.remainder();
    for c in chunks {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += f(*v);
        }
    }
    let mut half = 8;
    while half > 0 {
        let (lo, hi) = acc.split_at_mut(half);
        lo.iter_mut().zip(&hi[..half]).for_each(|(a, b)| *a += b);
        half /= 2;
    }
    acc[0] + rest.iter().map(|v| f(*v)).sum::<f32>()
}

/// Defines `pub fn $name` running `$body` through an AVX-512 build of it, or an AVX2 one, when
/// the CPU has one.
macro_rules! dispatched {
    ($(#[$doc:meta])* $name:ident, $wide:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,fma")]
                fn $wide($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn narrow($($arg: $ty),*) {
                    $body($($arg),*)
                }
                if crate::cpu::wide() {
                    // SAFETY: the CPU has the features `$wide` is compiled for.
                    unsafe { $wide($($arg),*) };
                    return;
                }
                if crate::cpu::avx2() {
                    // SAFETY: the CPU has AVX2 and FMA.
                    unsafe { narrow($($arg),*) };
                    return;
                }
            }
            $body($($arg),*)
        }
    };
}

dispatched!(
    /// `out = (x - mean) / sqrt(var + eps)` per row of width `d` (no affine).
    layer_norm, layer_norm_wide, layer_norm_body, (x: &[f32], d: usize, eps: f32, out: &mut [f32])
);

#[inline(always)]
fn layer_norm_body(x: &[f32], d: usize, eps: f32, out: &mut [f32]) {
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let (mean, var) = mean_var(row);
        let inv = 1.0 / (var + eps).sqrt();
        o.iter_mut().zip(row).for_each(|(o, v)| *o = (v - mean) * inv);
    }
}

dispatched!(
    /// `LN(LN(x, inner), outer)` per row of width `d`, neither with affine, in one pass. The inner
    /// norm's output has mean 0 and variance `var / (var + inner)`, so the outer one only
    /// rescales it (the release's prefix blocks normalise twice before each branch).
    double_norm, double_norm_wide, double_norm_body, (x: &[f32], d: usize, inner: f32, outer: f32, out: &mut [f32])
);

#[inline(always)]
fn double_norm_body(x: &[f32], d: usize, inner: f32, outer: f32, out: &mut [f32]) {
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let (mean, var) = mean_var(row);
        let first = 1.0 / (var + inner).sqrt();
        let inv = first / (var * first * first + outer).sqrt();
        o.iter_mut().zip(row).for_each(|(o, v)| *o = (v - mean) * inv);
    }
}

dispatched!(
    /// LayerNorm with affine: `out = norm(x) * gamma + beta`.
    layer_norm_affine, layer_norm_affine_wide, layer_norm_affine_body,
    (x: &[f32], d: usize, gamma: &[f32], beta: &[f32], eps: f32, out: &mut [f32])
);

#[inline(always)]
fn layer_norm_affine_body(x: &[f32], d: usize, gamma: &[f32], beta: &[f32], eps: f32, out: &mut [f32]) {
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let (mean, var) = mean_var(row);
        let inv = 1.0 / (var + eps).sqrt();
        for (((o, v), g), b) in o.iter_mut().zip(row).zip(gamma).zip(beta) {
            *o = (v - mean) * inv * g + b;
        }
    }
}

dispatched!(
    /// One row: `out = norm(x) * (1 + scale) + shift`.
    modulated_row, modulated_row_wide, modulated_row_body,
    (x: &[f32], shift: &[f32], scale: &[f32], eps: f32, out: &mut [f32])
);

#[inline(always)]
fn modulated_row_body(x: &[f32], shift: &[f32], scale: &[f32], eps: f32, out: &mut [f32]) {
    let (mean, var) = mean_var(x);
    let inv = 1.0 / (var + eps).sqrt();
    for (((o, v), sh), sc) in out.iter_mut().zip(x).zip(shift).zip(scale) {
        *o = (v - mean) * inv * (1.0 + sc) + sh;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_standardised_and_modulated() {
        let x: Vec<f32> = (0..40).map(|i| (i as f32 * 0.7).sin() * 3.0 + 1.0).collect();
        let mut y = vec![0f32; 40];
        layer_norm(&x, 20, 1e-6, &mut y);
        for row in y.chunks(20) {
            let m: f32 = row.iter().sum::<f32>() / 20.0;
            let v: f32 = row.iter().map(|a| (a - m) * (a - m)).sum::<f32>() / 20.0;
            assert!(m.abs() < 1e-6 && (v - 1.0).abs() < 1e-4);
        }
        // Twice: the second norm of a standardised row only removes the first epsilon's shrink.
        let (mut once, mut twice, mut fused) = (vec![0f32; 40], vec![0f32; 40], vec![0f32; 40]);
        layer_norm(&x, 20, 0.3, &mut once);
        layer_norm(&once, 20, 0.2, &mut twice);
        double_norm(&x, 20, 0.3, 0.2, &mut fused);
        for (a, b) in twice.iter().zip(&fused) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        let (shift, scale) = (vec![0.5f32; 20], vec![1.0f32; 20]);
        let mut z = vec![0f32; 20];
        modulated_row(&x[..20], &shift, &scale, 1e-6, &mut z);
        for (z, y) in z.iter().zip(&y[..20]) {
            assert!((z - (2.0 * y + 0.5)).abs() < 1e-5);
        }
    }
}
