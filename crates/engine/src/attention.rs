//! Scaled dot-product attention. The dynamics attend over a handful of tokens per candidate
//! (at most history or H + 1), so they use a direct loop over the keys of one query; the ViT
//! attends over all patches of a frame and goes through GEMM per head.

use std::ops::Range;

use crate::gemm::product;

/// Most keys one dynamics query may see.
pub const MAX_KEYS: usize = 32;
/// Most heads of a dynamics attention (LeWM's predictor has 16).
const MAX_HEADS: usize = 32;

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..16 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// One query row `q` ([heads * head_dim]) against `n` keys: `kv(j)` gives key j's (k, v) rows
/// of the same width. Writes the per-head contexts side by side into `ctx`.
pub fn attend_one<'a>(
    q: &[f32],
    heads: usize,
    head_dim: usize,
    n: usize,
    kv: impl Fn(usize) -> (&'a [f32], &'a [f32]),
    ctx: &mut [f32],
) {
    assert!((1..=MAX_KEYS).contains(&n), "attention over {n} keys");
    #[cfg(target_arch = "x86_64")]
    if has_fma() && head_dim.is_multiple_of(16) && heads <= MAX_HEADS {
        let width = heads * head_dim;
        assert!(
            q.len() >= width && ctx.len() >= width,
            "attention: query or context narrower than the heads"
        );
        let mut keys = [std::ptr::null(); MAX_KEYS];
        let mut values = [std::ptr::null(); MAX_KEYS];
        for j in 0..n {
            let (k, v) = kv(j);
            assert!(
                k.len() >= width && v.len() >= width,
                "attention: key {j} narrower than the heads"
            );
            (keys[j], values[j]) = (k.as_ptr(), v.as_ptr());
        }
        // SAFETY: the CPU has AVX-512F; q, ctx and every key/value row hold `width` floats.
        unsafe { simd::attend_one(q.as_ptr(), heads, head_dim, &keys[..n], &values[..n], ctx.as_mut_ptr()) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has the features the function was compiled for.
        unsafe { attend_one_fma(q, heads, head_dim, n, kv, ctx) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::avx2() {
        // SAFETY: the CPU has AVX2 and FMA.
        unsafe { attend_one_avx2(q, heads, head_dim, n, kv, ctx) };
        return;
    }
    attend_one_body(q, heads, head_dim, n, kv, ctx);
}

// `exp` is written with `mul_add`: one instruction with FMA enabled, a libm call without it
// (measured: 30% of a paper-size encode went to software `fmaf` before this dispatch).
#[cfg(target_arch = "x86_64")]
use crate::cpu::wide as has_fma;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
fn attend_one_fma<'a>(
    q: &[f32],
    heads: usize,
    head_dim: usize,
    n: usize,
    kv: impl Fn(usize) -> (&'a [f32], &'a [f32]),
    ctx: &mut [f32],
) {
    attend_one_body(q, heads, head_dim, n, kv, ctx);
}

/// The portable body auto-vectorised for AVX2 (the dynamics' few keys per query make it a small
/// share of a plan; the 16-lane path above is for AVX-512 only).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn attend_one_avx2<'a>(
    q: &[f32],
    heads: usize,
    head_dim: usize,
    n: usize,
    kv: impl Fn(usize) -> (&'a [f32], &'a [f32]),
    ctx: &mut [f32],
) {
    attend_one_body(q, heads, head_dim, n, kv, ctx);
}

/// [`attend_one`] with 16-lane heads: each score a chain of FMAs and a tree reduction (the
/// portable body sums its 16 partial lanes one after another, and LLVM may not reassociate
/// them), each context vector accumulated in a register over the keys.
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    use super::{MAX_HEADS, MAX_KEYS};

    /// # Safety
    /// AVX-512F present; `q`, `ctx` and every row of `keys`/`values` hold `heads * head_dim`
    /// floats; `head_dim` is a multiple of 16; 1 <= keys.len() == values.len() <= MAX_KEYS,
    /// heads <= MAX_HEADS.
    #[target_feature(enable = "avx512f,fma")]
    pub unsafe fn attend_one(
        q: *const f32,
        heads: usize,
        head_dim: usize,
        keys: &[*const f32],
        values: &[*const f32],
        ctx: *mut f32,
    ) {
        let n = keys.len();
        let scale = 1.0 / (head_dim as f32).sqrt();
        let hv = head_dim / 16;
        let mut w = [0f32; MAX_HEADS * MAX_KEYS];
        let w = &mut w[..heads * n];
        for (j, &k) in keys.iter().enumerate() {
            for h in 0..heads {
                let mut acc = _mm512_setzero_ps();
                for v in 0..hv {
                    let o = (h * hv + v) * 16;
                    // SAFETY: o + 16 <= heads * head_dim.
                    acc = unsafe { _mm512_fmadd_ps(_mm512_loadu_ps(q.add(o)), _mm512_loadu_ps(k.add(o)), acc) };
                }
                w[h * n + j] = _mm512_reduce_add_ps(acc) * scale;
            }
        }
        super::softmax_rows(w, n);
        for h in 0..heads {
            let p = &w[h * n..(h + 1) * n];
            for v in 0..hv {
                let o = (h * hv + v) * 16;
                let mut acc = _mm512_setzero_ps();
                for (&pj, &vj) in p.iter().zip(values) {
                    // SAFETY: as above.
                    acc = unsafe { _mm512_fmadd_ps(_mm512_set1_ps(pj), _mm512_loadu_ps(vj.add(o)), acc) };
                }
                // SAFETY: as above.
                unsafe { _mm512_storeu_ps(ctx.add(o), acc) };
            }
        }
    }
}

/// Softmax over each row of `n` scores in `w` (one row per head), the exponentials as one
/// vector pass over all of them.
#[inline(always)]
fn softmax_rows(w: &mut [f32], n: usize) {
    for row in w.chunks_exact_mut(n) {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, s| m.max(*s));
        row.iter_mut().for_each(|s| *s -= max);
    }
    crate::gelu::exp_slice(w);
    for row in w.chunks_exact_mut(n) {
        let inv = 1.0 / row.iter().sum::<f32>();
        row.iter_mut().for_each(|s| *s *= inv);
    }
}

#[inline(always)]
fn attend_one_body<'a>(
    q: &[f32],
    heads: usize,
    head_dim: usize,
    n: usize,
    kv: impl Fn(usize) -> (&'a [f32], &'a [f32]),
    ctx: &mut [f32],
) {
    assert!(heads <= MAX_HEADS, "attention with {heads} heads");
    let scale = 1.0 / (head_dim as f32).sqrt();
    // Every head's scores first, so the exponentials run as one vector pass over heads x n.
    let mut w = [0f32; MAX_HEADS * MAX_KEYS];
    let w = &mut w[..heads * n];
    for j in 0..n {
        let k = kv(j).0;
        for h in 0..heads {
            let span = h * head_dim..(h + 1) * head_dim;
            w[h * n + j] = dot(&q[span.clone()], &k[span]) * scale;
        }
    }
    softmax_rows(w, n);
    ctx.fill(0.0);
    for j in 0..n {
        let v = kv(j).1;
        for h in 0..heads {
            let p = w[h * n + j];
            let span = h * head_dim..(h + 1) * head_dim;
            ctx[span.clone()]
                .iter_mut()
                .zip(&v[span])
                .for_each(|(o, v)| *o += p * v);
        }
    }
}

/// Full (non-causal) attention of the tokens `queries` over all `t` tokens whose q, k, v sit
/// side by side in `qkv` rows of width `3 * inner`; writes `ctx` rows (one per query) of width
/// `inner`. `scores` is scratch of `queries.len() * t`.
pub fn attend_all(
    qkv: &[f32],
    t: usize,
    queries: Range<usize>,
    heads: usize,
    head_dim: usize,
    scores: &mut [f32],
    ctx: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if has_fma() {
        // SAFETY: the CPU has the features the function was compiled for.
        unsafe { attend_all_fma(qkv, t, queries, heads, head_dim, scores, ctx) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::avx2() {
        // SAFETY: the CPU has AVX2 and FMA.
        unsafe { attend_all_avx2(qkv, t, queries, heads, head_dim, scores, ctx) };
        return;
    }
    attend_all_body(qkv, t, queries, heads, head_dim, scores, ctx);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn attend_all_avx2(
    qkv: &[f32],
    t: usize,
    queries: Range<usize>,
    heads: usize,
    head_dim: usize,
    scores: &mut [f32],
    ctx: &mut [f32],
) {
    attend_all_body(qkv, t, queries, heads, head_dim, scores, ctx);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
fn attend_all_fma(
    qkv: &[f32],
    t: usize,
    queries: Range<usize>,
    heads: usize,
    head_dim: usize,
    scores: &mut [f32],
    ctx: &mut [f32],
) {
    attend_all_body(qkv, t, queries, heads, head_dim, scores, ctx);
}

#[inline(always)]
fn attend_all_body(
    qkv: &[f32],
    t: usize,
    queries: Range<usize>,
    heads: usize,
    head_dim: usize,
    scores: &mut [f32],
    ctx: &mut [f32],
) {
    let inner = heads * head_dim;
    let ld = 3 * inner;
    let nq = queries.len();
    let q0 = queries.start * ld;
    let scale = 1.0 / (head_dim as f32).sqrt();
    for h in 0..heads {
        let (q, k, v) = (h * head_dim, inner + h * head_dim, 2 * inner + h * head_dim);
        // scores = Q_h K_h^T: K^T's row index is the feature (stride 1), its column the token.
        product(nq, t, head_dim, scores, t, &qkv[q0 + q..], ld, 1, &qkv[k..], 1, ld);
        for row in scores[..nq * t].chunks_exact_mut(t) {
            let max = row.iter().fold(f32::NEG_INFINITY, |m, s| m.max(*s * scale));
            // The exponentials in one pass (it vectorises), their sum in another.
            row.iter_mut().for_each(|s| *s = crate::gelu::exp(*s * scale - max));
            let inv = 1.0 / row.iter().sum::<f32>();
            row.iter_mut().for_each(|s| *s *= inv);
        }
        product(
            nq,
            head_dim,
            t,
            &mut ctx[h * head_dim..],
            inner,
            scores,
            t,
            1,
            &qkv[v..],
            ld,
            1,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u64) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 4.0
            })
            .collect()
    }

    /// Softmax attention of one query per head, in f64.
    fn naive(q: &[f32], keys: &[Vec<f32>], vals: &[Vec<f32>], heads: usize, hd: usize) -> Vec<f64> {
        let mut out = vec![0f64; heads * hd];
        for h in 0..heads {
            let span = h * hd..(h + 1) * hd;
            let s: Vec<f64> = keys
                .iter()
                .map(|k| {
                    let dot: f64 = span.clone().map(|i| q[i] as f64 * k[i] as f64).sum();
                    dot / (hd as f64).sqrt()
                })
                .collect();
            let max = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = s.iter().map(|v| (v - max).exp()).collect();
            let total: f64 = e.iter().sum();
            for (p, v) in e.iter().zip(vals) {
                for i in span.clone() {
                    out[i] += p / total * v[i] as f64;
                }
            }
        }
        out
    }

    #[test]
    fn one_query_matches_a_naive_softmax_for_vector_and_odd_head_widths() {
        // 32 and 64 take the 16-lane path on AVX-512 machines, 24 and 8 the portable body (built
        // for the CPU's level).
        for (heads, hd) in [(6, 32), (16, 64), (3, 24), (5, 8)] {
            for n in [1, 2, 6, 7, MAX_KEYS] {
                let w = heads * hd;
                let q = values(w, (heads * hd + n) as u64);
                let keys: Vec<Vec<f32>> = (0..n).map(|j| values(w, 100 + j as u64)).collect();
                let vals: Vec<Vec<f32>> = (0..n).map(|j| values(w, 200 + j as u64)).collect();
                let mut ctx = vec![f32::NAN; w];
                attend_one(&q, heads, hd, n, |j| (&keys[j][..], &vals[j][..]), &mut ctx);
                let want = naive(&q, &keys, &vals, heads, hd);
                for (i, (g, r)) in ctx.iter().zip(&want).enumerate() {
                    assert!(
                        (*g as f64 - r).abs() < 2e-5,
                        "{heads} x {hd}, {n} keys, [{i}]: {g} vs {r}"
                    );
                }
            }
        }
    }
}
