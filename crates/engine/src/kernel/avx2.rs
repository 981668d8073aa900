//! The walk of [`super::matmul_part`] for CPUs with AVX2 and FMA but not AVX-512 (Haswell to Zen 3): sixteen 256-bit
//! registers hold a `6 x 16` tile (12 accumulators, two panel loads, one broadcast), so each
//! 64-column panel block is computed as four 16-column strips, every strip streaming all row
//! tiles past its `KC x 16` slice of the block (8 KiB, in L1 with room to spare). The k-blocks,
//! the bias start, the stored activation and the prefetch of the next block (spread over the
//! strips' tiles) are those of the AVX-512 kernel; edge columns use AVX2's masked loads and
//! stores.

use std::arch::x86_64::*;

use super::prefetch::{Issuer, Lines};
use super::{Lhs, MR, Out, Part, Start};
use crate::gelu::{Activation, narrow};
use crate::packed::{NR, PackedMatrix};
/// Columns per strip: two 256-bit registers.
const SW: usize = 16;
/// k-steps per unrolled group of the tile's loop.
const GROUP: usize = 4;

/// # Safety
/// AVX2 and FMA present; the operands as checked by [`super::matmul_part`].
#[target_feature(enable = "avx2,fma")]
pub unsafe fn matmul(a: Lhs, w: &PackedMatrix, part: &Part, y: Out) {
    let (x, rows, ldx) = (a.x, a.rows, a.ld);
    let (y, ldy) = (y.y, y.ld);
    let (cols, ks, start, act, then) = (part.cols.clone(), part.ks.clone(), part.start, part.act, part.then);
    let (p0, p1) = (cols.start / NR, cols.end.div_ceil(NR));
    let yp = y.as_mut_ptr();
    let tiles = rows.div_ceil(MR);
    let kcb = super::k_block(ks.len());
    let panels = p0..p1;
    for k0 in ks.clone().step_by(kcb) {
        let kc = kcb.min(ks.end - k0);
        for p in panels.clone() {
            let c0 = p * NR;
            let width = NR.min(cols.end - c0);
            let strips = width.div_ceil(SW);
            let block = w.block(p, k0, kc).as_ptr();
            let act = if k0 + kcb >= ks.end { act } else { None };
            // The block the next pass needs, a slice per tile of each strip.
            let next = Lines::after(w, &panels, p, k0, kc, kcb, ks.end, then);
            let units = strips * tiles;
            for s in 0..strips {
                let cs = c0 + s * SW;
                let live = SW.min(width - s * SW);
                let init = match (k0 == ks.start, start) {
                    (true, Start::Bias(bias)) => Some(bias[cs..].as_ptr()),
                    _ => None,
                };
                // SAFETY: s * SW < NR: inside the block's first row.
                let b = unsafe { block.add(s * SW) };
                for (ti, t0) in (0..rows).step_by(MR).enumerate() {
                    let pf = next.share(s * tiles + ti, units);
                    let a = x[t0 * ldx + k0 - ks.start..].as_ptr();
                    // SAFETY: rows t0..t0 + r of y exist (checked by the caller) and columns
                    // cs - cols.start + live <= cols.len() <= ldy; only `live` columns are
                    // touched.
                    let c = unsafe { yp.add(t0 * ldy + cs - cols.start) };
                    // SAFETY: a: r rows of kc floats at stride ldx (checked by the caller), b:
                    // kc rows of the panel at stride NR; see above for c.
                    unsafe {
                        match MR.min(rows - t0) {
                            6 => tile::<6>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                            5 => tile::<5>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                            4 => tile::<4>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                            3 => tile::<3>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                            2 => tile::<2>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                            _ => tile::<1>(a, ldx, b, kc, c, ldy, init, act, live, pf),
                        }
                    }
                }
            }
        }
    }
}

/// Lane masks for the first `live` of 16 columns (all-ones lanes are loaded and stored).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn masks(live: usize) -> [__m256i; 2] {
    let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let n = live as i32;
    [
        _mm256_cmpgt_epi32(_mm256_set1_epi32(n), idx),
        _mm256_cmpgt_epi32(_mm256_set1_epi32(n - 8), idx),
    ]
}

/// One `R x 16` tile: `c = act(init + a b)` over the strip's `live` columns (`init` the bias
/// row, or `c` itself when `None`).
///
/// # Safety
/// AVX2 and FMA present; `a` holds `R` rows of `kc` floats at stride `lda`, `b` `kc` rows of
/// 16 floats at stride `NR`; `c` rows `0..R` at stride `ldc` are valid for `live <= 16`
/// columns, as is `init`. `prefetch`: lines to fetch into L2 on the way.
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize>(
    a: *const f32,
    lda: usize,
    b: *const f32,
    kc: usize,
    c: *mut f32,
    ldc: usize,
    init: Option<*const f32>,
    act: Option<Activation>,
    live: usize,
    prefetch: Lines,
) {
    let full = live == SW;
    let mask = masks(live);
    // Registers holding live columns: the second half is skipped when `live <= 8` (its mask
    // is empty, and a masked store is slow on Zen).
    let halves = live.div_ceil(8);
    // SAFETY (all blocks below): the pointer ranges are those the contract names; with
    // `full` false only the masked lanes are loaded or stored, and the addresses of a masked
    // half are formed with `wrapping_add` since they may lie past the buffer's end.
    macro_rules! load {
        ($p:expr, $j:expr) => {
            unsafe {
                if full {
                    _mm256_loadu_ps($p.add(8 * $j))
                } else if $j < halves {
                    _mm256_maskload_ps($p.wrapping_add(8 * $j), mask[$j])
                } else {
                    _mm256_setzero_ps()
                }
            }
        };
    }
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    match init {
        Some(bias) => {
            let bv = [load!(bias, 0), load!(bias, 1)];
            acc.iter_mut().for_each(|row| *row = bv);
        }
        None => {
            for (i, row) in acc.iter_mut().enumerate() {
                // SAFETY: row i of c exists.
                let ci = unsafe { c.add(i * ldc) };
                *row = [load!(ci, 0), load!(ci, 1)];
            }
        }
    }
    let rows: [*const f32; R] = std::array::from_fn(|i| unsafe { a.add(i * lda) });
    macro_rules! step {
        ($kk:expr) => {
            unsafe {
                let kk = $kk;
                let b0 = _mm256_loadu_ps(b.add(kk * NR));
                let b1 = _mm256_loadu_ps(b.add(kk * NR + 8));
                for (row, p) in acc.iter_mut().zip(&rows) {
                    let av = _mm256_broadcast_ss(&*p.add(kk));
                    row[0] = _mm256_fmadd_ps(av, b0, row[0]);
                    row[1] = _mm256_fmadd_ps(av, b1, row[1]);
                }
            }
        };
    }
    let mut prefetch = Issuer::new(prefetch, kc / GROUP);
    let mut kk = 0;
    while kk + GROUP <= kc {
        prefetch.group();
        for u in 0..GROUP {
            step!(kk + u);
        }
        kk += GROUP;
    }
    while kk < kc {
        step!(kk);
        kk += 1;
    }
    prefetch.rest();
    match act {
        Some(Activation::Gelu) => acc.iter_mut().flatten().for_each(|v| *v = narrow::gelu8(*v)),
        Some(Activation::Silu) => acc.iter_mut().flatten().for_each(|v| *v = narrow::silu8(*v)),
        None => {}
    }
    for (i, row) in acc.iter().enumerate() {
        for (j, v) in row.iter().enumerate().take(halves) {
            // SAFETY: row i of c exists; masked lanes only when not full.
            unsafe {
                let p = c.wrapping_add(i * ldc + 8 * j);
                if full {
                    _mm256_storeu_ps(p, *v)
                } else {
                    _mm256_maskstore_ps(p, mask[j], *v)
                }
            }
        }
    }
}
