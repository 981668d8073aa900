//! Element-wise activations without libm: a polynomial `exp`, a rational `erf` accurate to
//! ~3e-7 (absolute), exact-form GELU `x/2 (1 + erf(x/sqrt 2))` and SiLU. The slice versions run the
//! same formulas in AVX-512 or AVX2 intrinsics when the CPU has them (chosen at run time), the
//! scalar ones elsewhere. They use `mul_add`, one instruction with FMA; elsewhere libm's exact fma
//! (slow, correct).

/// e^x in f32: x = n ln2 + r with |r| <= ln2/2, e^r by its degree-7 Taylor polynomial
/// (truncation < 6e-9 relative), 2^n put into the exponent bits.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n * LN2_HI is exact for |n| < 2^11.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding 1.5 * 2^23 rounds to the nearest integer in the FPU itself and leaves that
    // integer in the low mantissa bits (`f32::round` and `as i32` stop the loop vectorising).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x.mul_add(LOG2E, ROUND);
    let n = t - ROUND;
    let r = n.mul_add(-LN2_LO, n.mul_add(-LN2_HI, x));
    let p = (1.0f32 / 5040.0).mul_add(r, 1.0 / 720.0);
    let p = p.mul_add(r, 1.0 / 120.0);
    let p = p.mul_add(r, 1.0 / 24.0);
    let p = p.mul_add(r, 1.0 / 6.0);
    let p = p.mul_add(r, 0.5);
    let p = p.mul_add(r, 1.0);
    let p = p.mul_add(r, 1.0);
    let int = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let scale = f32::from_bits((int.wrapping_add(127) as u32) << 23);
    p * scale
}

/// erf(x) in f32, as `x P(x^2) / Q(x^2)` on |x| <= 4 (clamped beyond, where erf is 1 to
/// f32): P and Q of degree 5, fitted here by least squares against f64 erf (max error 8.6e-8
/// in exact arithmetic, 3.4e-7 absolute evaluated in f32). Fewer operations than the A&S 7.1.26
/// form used before, with its `exp`, reciprocal and polynomial (18 against ~28 per 16 lanes),
/// and GELU is evaluated in the stores of every MLP's first product, where each vector
/// operation takes an FMA port slot from the product.
pub(crate) const ERF_P: [f32; 6] = [
    std::f32::consts::FRAC_2_SQRT_PI,
    0.207_025_45,
    0.054_931_264,
    0.004_470_561,
    0.000_299_136_15,
    1.903_043_1e-6,
];
pub(crate) const ERF_Q: [f32; 6] = [
    1.0,
    0.516_801_6,
    0.120_963_22,
    0.016_386_96,
    0.001_330_227,
    3.731_057_6e-5,
];
/// Where [`erf_rational`] clamps its argument.
pub(crate) const ERF_CLAMP: f32 = 4.0;

#[inline(always)]
pub fn erf_rational(x: f32) -> f32 {
    // NaN stays NaN.
    let x = x.clamp(-ERF_CLAMP, ERF_CLAMP);
    let t = x * x;
    let p = ERF_P[1..].iter().rev().fold(0.0f32, |acc, &c| acc.mul_add(t, c));
    let p = p.mul_add(t, ERF_P[0]);
    let q = ERF_Q[1..].iter().rev().fold(0.0f32, |acc, &c| acc.mul_add(t, c));
    let q = q.mul_add(t, ERF_Q[0]);
    x * p / q
}

/// Exact GELU, `x/2 (1 + erf(x / sqrt 2))`, as burn's `gelu`, with [`erf_rational`]. erf
/// enters as `1 + erf`, so its absolute error is what counts: GELU stays within 2e-7 of
/// max(1, |x|).
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf_rational(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// SiLU, `x sigmoid(x)`.
#[inline(always)]
pub fn silu(x: f32) -> f32 {
    x / (1.0 + exp(-x))
}

/// A slice version of a scalar activation: the AVX-512 code in `wide` or the AVX2 code in
/// `narrow` where the CPU has it.
macro_rules! slice_fn {
    ($(#[$doc:meta])* $name:ident, $wide:ident, $scalar:ident) => {
        $(#[$doc])*
        pub fn $name(xs: &mut [f32]) {
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::wide() {
                // SAFETY: the CPU has AVX-512F and DQ.
                unsafe { wide::$wide(xs) };
                return;
            }
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::avx2() {
                // SAFETY: the CPU has AVX2 and FMA.
                unsafe { narrow::$wide(xs) };
                return;
            }
            xs.iter_mut().for_each(|v| *v = $scalar(*v));
        }
    };
}

slice_fn!(
    /// GELU in place over a slice.
    gelu_slice, gelu, gelu
);
slice_fn!(
    /// e^x in place over a slice (attention's softmax weights).
    exp_slice, exp_all, exp
);
slice_fn!(
    /// SiLU in place over a slice.
    silu_slice, silu, silu
);

/// An activation a product can apply to its outputs as it stores them (`kernel::matmul_part`),
/// or over a slice afterwards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Gelu,
    Silu,
}

impl Activation {
    /// In place over a slice.
    pub fn slice(self, xs: &mut [f32]) {
        match self {
            Self::Gelu => gelu_slice(xs),
            Self::Silu => silu_slice(xs),
        }
    }

    /// Over `rows` rows of `n` values at stride `ld`.
    pub fn rows(self, y: &mut [f32], rows: usize, n: usize, ld: usize) {
        if n == ld {
            self.slice(&mut y[..rows * n]);
        } else {
            (0..rows).for_each(|r| self.slice(&mut y[r * ld..r * ld + n]));
        }
    }
}

/// The slice versions written with AVX-512 intrinsics: the same formulas as the scalar ones,
/// but the divisions become a reciprocal estimate refined by one Newton step (relative error
/// ~1e-8; `vdivps` alone cost more than the rest of GELU) and `2^n` is `vscalefps`. The
/// auto-vectorised scalar code ran ~60 instructions per 16 lanes, reloading its constants;
/// this is ~25, and GELU was 5% of a plan.
#[cfg(target_arch = "x86_64")]
pub(crate) mod wide {
    use std::arch::x86_64::*;

    /// 1 / d: `vrcp14ps` (relative error 2^-14) and one Newton step.
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn recip(d: __m512) -> __m512 {
        let t = _mm512_rcp14_ps(d);
        _mm512_fmadd_ps(t, _mm512_fnmadd_ps(d, t, _mm512_set1_ps(1.0)), t)
    }

    /// e^x as [`super::exp`]: n = round(x log2 e), r = x - n ln 2 in two parts, the degree-7
    /// polynomial, scaled by 2^n (which underflows to 0 where the scalar version clamps).
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    fn exp(x: __m512) -> __m512 {
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm512_mul_ps(
            x,
            _mm512_set1_ps(std::f32::consts::LOG2_E),
        ));
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693_145_75), x);
        let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(1.428_606_8e-6), r);
        let mut p = _mm512_set1_ps(1.0 / 5040.0);
        for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(c));
        }
        _mm512_scalef_ps(p, n)
    }

    /// GELU of 16 lanes, as [`super::gelu`] (the division a reciprocal and a Newton step).
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    pub(crate) fn gelu16(x: __m512) -> __m512 {
        use super::{ERF_CLAMP, ERF_P, ERF_Q};
        let xs = _mm512_mul_ps(x, _mm512_set1_ps(std::f32::consts::FRAC_1_SQRT_2));
        // min/max return their second operand when either is NaN: NaN stays NaN.
        let c = _mm512_max_ps(_mm512_set1_ps(-ERF_CLAMP), _mm512_min_ps(_mm512_set1_ps(ERF_CLAMP), xs));
        let t = _mm512_mul_ps(c, c);
        let mut p = _mm512_set1_ps(ERF_P[5]);
        let mut q = _mm512_set1_ps(ERF_Q[5]);
        for i in (0..5).rev() {
            p = _mm512_fmadd_ps(p, t, _mm512_set1_ps(ERF_P[i]));
            q = _mm512_fmadd_ps(q, t, _mm512_set1_ps(ERF_Q[i]));
        }
        let erf = _mm512_mul_ps(_mm512_mul_ps(c, p), recip(q));
        let half = _mm512_mul_ps(x, _mm512_set1_ps(0.5));
        _mm512_fmadd_ps(half, erf, half)
    }

    /// SiLU of 16 lanes, as [`super::silu`].
    #[target_feature(enable = "avx512f,avx512dq")]
    #[inline]
    pub(crate) fn silu16(x: __m512) -> __m512 {
        let e = exp(_mm512_sub_ps(_mm512_setzero_ps(), x));
        _mm512_mul_ps(x, recip(_mm512_add_ps(e, _mm512_set1_ps(1.0))))
    }

    /// `$f` over the slice, 16 lanes at a time, the tail masked.
    macro_rules! map {
        ($xs:expr, $f:ident) => {{
            let mut chunks = $xs.chunks_exact_mut(16);
            for c in &mut chunks {
                // SAFETY: c holds 16 floats.
                unsafe { _mm512_storeu_ps(c.as_mut_ptr(), $f(_mm512_loadu_ps(c.as_ptr()))) };
            }
            let rest = chunks.into_remainder();
            let mask = ((1u32 << rest.len()) - 1) as u16;
            // SAFETY: the mask covers the rest.len() < 16 floats that exist.
            unsafe {
                let v = _mm512_maskz_loadu_ps(mask, rest.as_ptr());
                _mm512_mask_storeu_ps(rest.as_mut_ptr(), mask, $f(v));
            }
        }};
    }

    /// # Safety
    /// AVX-512F and DQ present.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub unsafe fn gelu(xs: &mut [f32]) {
        map!(xs, gelu16)
    }

    /// # Safety
    /// AVX-512F and DQ present.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub unsafe fn exp_all(xs: &mut [f32]) {
        map!(xs, exp)
    }

    /// # Safety
    /// AVX-512F and DQ present.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub unsafe fn silu(xs: &mut [f32]) {
        map!(xs, silu16)
    }
}

/// The slice versions in AVX2 and FMA, 8 lanes: the formulas of `wide`, with the reciprocal
/// from `vrcpps` (relative error 1.5 * 2^-12) refined twice, and `2^n` built in the exponent
/// bits as the scalar [`super::exp`] does (AVX2 has no `vscalefps`). Used by the 256-bit product
/// kernel's stores and the slice passes at the AVX2 level (`crate::cpu`).
#[cfg(target_arch = "x86_64")]
pub(crate) mod narrow {
    use std::arch::x86_64::*;

    /// 1 / d: `vrcpps` and two Newton steps (one leaves ~2e-7, which with erf's own error
    /// came close to GELU's bound; `vrcpps` differs between vendors).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn recip(d: __m256) -> __m256 {
        let one = _mm256_set1_ps(1.0);
        let t = _mm256_rcp_ps(d);
        let t = _mm256_fmadd_ps(t, _mm256_fnmadd_ps(d, t, one), t);
        _mm256_fmadd_ps(t, _mm256_fnmadd_ps(d, t, one), t)
    }

    /// e^x as [`super::exp`], clamped to [-87, 88] so that 2^n stays a normal number.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn exp(x: __m256) -> __m256 {
        let x = _mm256_max_ps(_mm256_set1_ps(-87.0), _mm256_min_ps(_mm256_set1_ps(88.0), x));
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_ps(
            x,
            _mm256_set1_ps(std::f32::consts::LOG2_E),
        ));
        let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693_145_75), x);
        let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(1.428_606_8e-6), r);
        let mut p = _mm256_set1_ps(1.0 / 5040.0);
        for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
        }
        let bits = _mm256_slli_epi32::<23>(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)));
        _mm256_mul_ps(p, _mm256_castsi256_ps(bits))
    }

    /// GELU of 8 lanes, as [`super::gelu`].
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(crate) fn gelu8(x: __m256) -> __m256 {
        use super::{ERF_CLAMP, ERF_P, ERF_Q};
        let xs = _mm256_mul_ps(x, _mm256_set1_ps(std::f32::consts::FRAC_1_SQRT_2));
        // min/max return their second operand when either is NaN: NaN stays NaN.
        let c = _mm256_max_ps(_mm256_set1_ps(-ERF_CLAMP), _mm256_min_ps(_mm256_set1_ps(ERF_CLAMP), xs));
        let t = _mm256_mul_ps(c, c);
        let mut p = _mm256_set1_ps(ERF_P[5]);
        let mut q = _mm256_set1_ps(ERF_Q[5]);
        for i in (0..5).rev() {
            p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(ERF_P[i]));
            q = _mm256_fmadd_ps(q, t, _mm256_set1_ps(ERF_Q[i]));
        }
        let erf = _mm256_mul_ps(_mm256_mul_ps(c, p), recip(q));
        let half = _mm256_mul_ps(x, _mm256_set1_ps(0.5));
        _mm256_fmadd_ps(half, erf, half)
    }

    /// SiLU of 8 lanes, as [`super::silu`].
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(crate) fn silu8(x: __m256) -> __m256 {
        let e = exp(_mm256_sub_ps(_mm256_setzero_ps(), x));
        _mm256_mul_ps(x, recip(_mm256_add_ps(e, _mm256_set1_ps(1.0))))
    }

    /// `$f` over the slice, 8 lanes at a time, the tail through a stack copy.
    macro_rules! map {
        ($xs:expr, $f:ident) => {{
            let mut chunks = $xs.chunks_exact_mut(8);
            for c in &mut chunks {
                // SAFETY: c holds 8 floats.
                unsafe { _mm256_storeu_ps(c.as_mut_ptr(), $f(_mm256_loadu_ps(c.as_ptr()))) };
            }
            let rest = chunks.into_remainder();
            if !rest.is_empty() {
                let mut tail = [0f32; 8];
                tail[..rest.len()].copy_from_slice(rest);
                // SAFETY: tail holds 8 floats.
                unsafe { _mm256_storeu_ps(tail.as_mut_ptr(), $f(_mm256_loadu_ps(tail.as_ptr()))) };
                let n = rest.len();
                rest.copy_from_slice(&tail[..n]);
            }
        }};
    }

    /// # Safety
    /// AVX2 and FMA present.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn gelu(xs: &mut [f32]) {
        map!(xs, gelu8)
    }

    /// # Safety
    /// AVX2 and FMA present.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn exp_all(xs: &mut [f32]) {
        map!(xs, exp)
    }

    /// # Safety
    /// AVX2 and FMA present.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn silu(xs: &mut [f32]) {
        map!(xs, silu8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// erf in f64 by its Maclaurin series (|x| < 3) or continued fraction (beyond), to ~1e-15.
    fn erf64(x: f64) -> f64 {
        let a = x.abs();
        let v = if a < 3.0 {
            let (mut term, mut sum, mut n) = (a, a, 0.0);
            while term.abs() > 1e-17 * sum.abs() {
                n += 1.0;
                term *= -a * a / n;
                sum += term / (2.0 * n + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc(a) = exp(-a^2)/sqrt(pi) * 1/(a + 1/2/(a + 1/(a + 3/2/(a + ...)))) (Lentz-free,
            // evaluated backwards from depth 60).
            let mut f = a;
            for k in (1..60).rev() {
                f = a + (k as f64 / 2.0) / f;
            }
            1.0 - (-a * a).exp() / std::f64::consts::PI.sqrt() / f
        };
        v.copysign(x)
    }

    #[test]
    fn reference_erf_is_right() {
        // Known values: erf(0.5), erf(1), erf(2), erf(3.5).
        let known = [
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (3.5, 0.999_999_256_901_627_7),
        ];
        for (x, want) in known {
            assert!((erf64(x) - want).abs() < 1e-13, "erf64({x})");
        }
    }

    #[test]
    fn erf_and_gelu_match_f64_to_a_few_ulp() {
        let (mut worst_erf, mut worst_gelu) = (0f64, 0f64);
        let mut xs: Vec<f32> = (-120_000..=120_000).map(|i| i as f32 * 1e-4).collect();
        xs.extend([-30.0, -9.0, 9.0, 30.0, 1e-30, -1e-7]);
        for &x in &xs {
            let e = (erf_rational(x) as f64 - erf64(x as f64)).abs();
            worst_erf = worst_erf.max(e);
            let xd = x as f64;
            let g64 = 0.5 * xd * (1.0 + erf64(xd / std::f64::consts::SQRT_2));
            // Relative to max(1, |x|): GELU's own scale.
            worst_gelu = worst_gelu.max((gelu(x) as f64 - g64).abs() / xd.abs().max(1.0));
        }
        assert!(worst_erf < 4e-7, "erf max error {worst_erf:e}");
        assert!(worst_gelu < 4e-7, "gelu max error {worst_gelu:e}");
        // Near zero erf keeps its relative accuracy.
        assert!(((erf_rational(1e-6) as f64) / (erf64(1e-6)) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn exp_and_silu_are_accurate() {
        for i in -800..=800 {
            let x = i as f32 * 0.1;
            let rel = ((exp(x) as f64) / (x as f64).exp() - 1.0).abs();
            assert!(rel < 5e-7, "exp({x}) rel error {rel:e}");
            let s64 = x as f64 / (1.0 + (-(x as f64)).exp());
            assert!(
                (silu(x) as f64 - s64).abs() < 1e-6 * (x.abs() as f64).max(1.0),
                "silu({x})"
            );
        }
    }

    /// The vector slice versions (their own exp, reciprocal and scaling) to the same bounds as
    /// the scalar functions, against f64, on a dense grid, huge inputs and a masked tail.
    #[test]
    fn slice_versions_are_as_accurate_as_the_scalar_ones() {
        let mut xs: Vec<f32> = (-120_000..=120_000).map(|i| i as f32 * 1e-4).collect();
        xs.extend([-100.0, -30.0, -9.0, 9.0, 30.0, 100.0, 1e-30, -1e-7]);
        let mut g = xs.clone();
        gelu_slice(&mut g);
        let mut s = xs.clone();
        silu_slice(&mut s);
        let mut e = xs.clone();
        exp_slice(&mut e);
        let (mut worst_gelu, mut worst_silu) = (0f64, 0f64);
        for (x, e) in xs.iter().zip(&e).filter(|(x, _)| x.abs() < 80.0) {
            let rel = (*e as f64 / (*x as f64).exp() - 1.0).abs();
            assert!(rel < 5e-7, "exp_slice({x}) rel error {rel:e}");
        }
        for ((x, g), s) in xs.iter().zip(&g).zip(&s) {
            let xd = *x as f64;
            let g64 = 0.5 * xd * (1.0 + erf64(xd / std::f64::consts::SQRT_2));
            let s64 = xd / (1.0 + (-xd).exp());
            worst_gelu = worst_gelu.max((*g as f64 - g64).abs() / xd.abs().max(1.0));
            worst_silu = worst_silu.max((*s as f64 - s64).abs() / xd.abs().max(1.0));
        }
        assert!(worst_gelu < 4e-7, "gelu_slice max error {worst_gelu:e}");
        assert!(worst_silu < 1e-6, "silu_slice max error {worst_silu:e}");
    }
}
