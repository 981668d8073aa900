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
    if has_fma() {
        // SAFETY: the CPU has the features the function was compiled for.
        unsafe { attend_one_fma(q, heads, head_dim, n, kv, ctx) };
        return;
    }
    attend_one_body(q, heads, head_dim, n, kv, ctx);
}

/// `exp` is written with `mul_add`: one instruction with FMA enabled, a libm call without it
/// (measured: 30% of a paper-size encode went to software `fmaf` before this dispatch).
#[cfg(target_arch = "x86_64")]
fn has_fma() -> bool {
    std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma")
}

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
    for row in w.chunks_exact_mut(n) {
        let max = row.iter().fold(f32::NEG_INFINITY, |m, s| m.max(*s));
        row.iter_mut().for_each(|s| *s -= max);
    }
    crate::gelu::exp_slice(w);
    for row in w.chunks_exact_mut(n) {
        let inv = 1.0 / row.iter().sum::<f32>();
        row.iter_mut().for_each(|s| *s *= inv);
    }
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
