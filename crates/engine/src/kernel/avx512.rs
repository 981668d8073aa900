//! The AVX-512 walk of [`super::matmul_part`]: a `6 x 64` register tile (24 accumulators, four
//! panel loads and six broadcasts per k-step) over each panel block, every row tile streaming
//! past the block while it sits in L1.

use std::arch::x86_64::*;

use super::prefetch::{Issuer, Lines};
use super::{Lhs, MR, Out, Part, Start};
use crate::gelu::{Activation, wide};
use crate::packed::{NR, PackedMatrix};
/// AVX-512 registers per panel row.
const NV: usize = NR / 16;
/// k-steps per unrolled group of the tile's loop.
const GROUP: usize = 4;

/// # Safety
/// AVX-512F, DQ and FMA present; the operands as checked by [`super::matmul_part`].
#[target_feature(enable = "avx512f,avx512dq,fma")]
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
            let mask = if width == NR { u64::MAX } else { (1u64 << width) - 1 };
            let b = w.block(p, k0, kc).as_ptr();
            let init = match (k0 == ks.start, start) {
                (true, Start::Bias(bias)) => Some(bias[c0..].as_ptr()),
                _ => None,
            };
            // The activation once the sums are complete: after the last k-block.
            let act = if k0 + kcb >= ks.end { act } else { None };
            // The block the next pass needs, a slice per row tile.
            let next = Lines::after(w, &panels, p, k0, kc, kcb, ks.end, then);
            for (ti, t0) in (0..rows).step_by(MR).enumerate() {
                let pf = next.share(ti, tiles);
                let (a, lda) = (x[t0 * ldx + k0 - ks.start..].as_ptr(), ldx);
                // SAFETY: rows t0..t0 + r of y exist (checked by the caller) and columns
                // c0 - cols.start + width <= cols.len() <= ldy; the mask keeps every access
                // inside them.
                let c = unsafe { yp.add(t0 * ldy + c0 - cols.start) };
                // SAFETY: a: r rows of kc floats at stride ldx (checked by the caller), b: kc * NR
                // floats; see above for c.
                unsafe {
                    match MR.min(rows - t0) {
                        6 => tile::<6>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                        5 => tile::<5>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                        4 => tile::<4>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                        3 => tile::<3>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                        2 => tile::<2>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                        _ => tile::<1>(a, lda, b, kc, c, ldy, init, act, mask, pf),
                    }
                }
            }
        }
    }
}

/// One `R x NR` tile: `c = act(init + a b)` (`init` the bias row, or `c` itself when `None`;
/// no activation when `act` is `None`).
///
/// # Safety
/// AVX-512F, DQ and FMA present; `a` holds `R` rows of `kc` floats at stride `lda`, `b` `kc * NR`; `c` rows
/// `0..R` at stride `ldc` are valid for the columns set in `mask`, as is `init`. `prefetch`:
/// lines to fetch into L2 on the way.
#[target_feature(enable = "avx512f,avx512dq,fma")]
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
    mask: u64,
    prefetch: Lines,
) {
    let lane: [u16; NV] = std::array::from_fn(|j| (mask >> (16 * j)) as u16);
    let mut acc = [[_mm512_setzero_ps(); NV]; R];
    // SAFETY (all blocks below): the pointer ranges are those the contract names; masked
    // loads and stores touch only the columns in `mask` (a fully masked register's address may
    // lie past the buffer: `wrapping_add`).
    match init {
        Some(bias) => unsafe {
            let bv: [__m512; NV] = std::array::from_fn(|j| _mm512_maskz_loadu_ps(lane[j], bias.wrapping_add(16 * j)));
            acc.iter_mut().for_each(|row| *row = bv);
        },
        None => unsafe {
            for (i, row) in acc.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = _mm512_maskz_loadu_ps(lane[j], c.wrapping_add(i * ldc + 16 * j));
                }
            }
        },
    }
    // One pointer per row, so each broadcast addresses `row + 4 kk + displacement`.
    let rows: [*const f32; R] = std::array::from_fn(|i| unsafe { a.add(i * lda) });
    // k-step `kk`: one panel row against every row's `a[kk]` (a macro: a closure here
    // does not inherit the AVX-512 target features).
    macro_rules! step {
        ($kk:expr) => {
            unsafe {
                let kk = $kk;
                let bv: [__m512; NV] = std::array::from_fn(|j| _mm512_loadu_ps(b.add(kk * NR + 16 * j)));
                for (row, p) in acc.iter_mut().zip(&rows) {
                    let av = _mm512_set1_ps(*p.add(kk));
                    for (v, w) in row.iter_mut().zip(&bv) {
                        *v = _mm512_fmadd_ps(av, *w, *v);
                    }
                }
            }
        };
    }
    // Steps in groups of four, the prefetch test once per group: a k-step at a time the
    // row addresses and that test were ~10 scalar instructions per 24 FMAs, competing for
    // the FMA ports.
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
        Some(Activation::Gelu) => acc.iter_mut().flatten().for_each(|v| *v = wide::gelu16(*v)),
        Some(Activation::Silu) => acc.iter_mut().flatten().for_each(|v| *v = wide::silu16(*v)),
        None => {}
    }
    for (i, row) in acc.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            unsafe { _mm512_mask_storeu_ps(c.wrapping_add(i * ldc + 16 * j), lane[j], *v) };
        }
    }
}
