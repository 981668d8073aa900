//! The fp32 matrix product `y = x W + b` against a [`PackedMatrix`], with an AVX-512 register
//! tile of `MR x NR` (6 x 64: 24 accumulators) and a portable fallback.
//!
//! Why 6 x 64 and not 12 x 32 (the same 24 accumulators): each k-step is four panel loads and
//! six broadcasts for 24 FMAs instead of two and twelve, and the broadcasts come from rows of
//! `x` in L2. Measured, interleaved builds on the paper preset (`predict_time paper`, medians of
//! 6 runs): Fast-LeWM 168 -> 187 GFLOP/s, LeWM 154 -> 177; `kernel_bench` all shapes 157 -> 169.
//!
//! Blocking, for the dynamics' shapes (a few hundred rows, K = 192 .. 2048, N = 192 .. 2048):
//! K in blocks of `KC` so one panel block (`KC x NR`, 32 KiB) stays in L1 while every row tile
//! of the call streams past it (KC = 192 or 256 at every depth measured 5% slower in `kernel_bench`;
//! a product no deeper than `ONE_BLOCK` runs as one block). Each
//! step of the kernel reads the panel and broadcasts straight from the rows of `x` (packing `x`
//! as well measured slower: it is read only `N / NR` times). The bias initialises the
//! accumulators of the first k-block; later blocks add onto `y`. While one panel block
//! computes, the next is prefetched into L2 a slice per row tile: the dynamics' weights come
//! from L3 (a plan cycles through ~30 MiB of them), and without it the first tile of every
//! block waited on them (`kernel_bench`: the 1.5 MiB matrices 110 -> 135 GFLOP/s on one core).
//! The slice is spread through the tile's k-loop, a line per group of four k-steps: issued as a burst it
//! stalled the tile on the fill buffers (all shapes 140 -> 158 GFLOP/s). Edge columns are
//! masked, edge rows use a narrower tile of the same kernel.

use std::cell::Cell;
use std::ops::Range;

use crate::gelu::Activation;
use crate::packed::{NR, PackedMatrix};

/// Rows per register tile.
pub const MR: usize = 6;
/// Depth of one k-block.
pub const KC: usize = 128;
/// Deepest product run as a single k-block: the latent width, 192. Its 48 KiB panel block
/// overfills L1 a little, but split as 128 + 64 the short block paid a whole pass of loading
/// and storing the accumulators for half the work (in-process A/B, bitwise the same latents:
/// LeWM 3% less time per call, Fast-LeWM the same; `kernel_bench` K = 192 shapes +2-5%).
const ONE_BLOCK: usize = 192;

/// How a product's accumulators start.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// `y = bias + x W`; the bias spans the matrix's full width (indexed by absolute column).
    Bias(&'a [f32]),
    /// `y += x W`: a partial sum over another range of k continues.
    Add,
}

/// `y[r, j] = bias[j] + sum_k x[r * ldx + k] W[k, j]` for `rows` rows, `y` row `r` at `r * ldy`.
pub fn matmul_bias(x: &[f32], rows: usize, ldx: usize, w: &PackedMatrix, bias: &[f32], y: &mut [f32], ldy: usize) {
    assert_eq!(bias.len(), w.n(), "matmul: bias width");
    matmul_part(x, rows, ldx, w, 0..w.n(), 0..w.k(), Start::Bias(bias), None, y, ldy);
}

/// The product restricted to columns `cols` and inner indices `ks` of `W`, then `act` on every
/// output: `y[r, j - cols.start] = act((start) + sum_{k in ks} x[r * ldx + k - ks.start] W[k, j])`.
/// An MLP blocked by hidden units runs its first product on a range of columns and its second
/// on the matching range of k. `cols` starts on a panel boundary and ends on one or at `W`'s
/// width. `act` is applied to the accumulators before they are stored, so an MLP's hidden
/// layer is written once, already activated (a separate pass read and wrote it again).
#[allow(clippy::too_many_arguments)]
pub fn matmul_part(
    x: &[f32],
    rows: usize,
    ldx: usize,
    w: &PackedMatrix,
    cols: Range<usize>,
    ks: Range<usize>,
    start: Start,
    act: Option<Activation>,
    y: &mut [f32],
    ldy: usize,
) {
    let (n, kw) = (cols.len(), ks.len());
    if rows == 0 || n == 0 {
        return;
    }
    assert!(
        cols.start.is_multiple_of(NR) && (cols.end.is_multiple_of(NR) || cols.end == w.n()) && cols.end <= w.n(),
        "matmul: columns {cols:?} of {}",
        w.n()
    );
    assert!(ks.end <= w.k(), "matmul: k range {ks:?} of {}", w.k());
    check_operands(x, rows, ldx, kw, y, ldy, &cols, start);
    if kw == 0 {
        if let Start::Bias(b) = start {
            for r in 0..rows {
                y[r * ldy..r * ldy + n].copy_from_slice(&b[cols.clone()]);
            }
        }
        if let Some(act) = act {
            act.rows(y, rows, n, ldy);
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU has AVX-512F, DQ and FMA; the asserts above bound every row and
        // column the kernel reads from x or writes to y.
        unsafe { avx512::matmul(x, rows, ldx, w, cols, ks, start, act, y, ldy) };
        return;
    }
    portable(x, rows, ldx, w, cols, ks, start, y, ldy);
    if let Some(act) = act {
        act.rows(y, rows, n, ldy);
    }
}

thread_local! {
    /// The first panel block of what this thread reads after its next product, if known.
    static THEN: Cell<Option<(*const f32, usize)>> = const { Cell::new(None) };
}

/// Depth of the k-blocks of a product over `depth` inputs.
fn k_block(depth: usize) -> usize {
    if depth <= ONE_BLOCK { depth } else { KC }
}

/// The first panel block a product over columns `cols` and inputs `ks` of `w` reads.
pub fn first_block<'a>(w: &'a PackedMatrix, cols: &Range<usize>, ks: &Range<usize>) -> &'a [f32] {
    w.block(cols.start / NR, ks.start, k_block(ks.len()).min(ks.len()))
}

/// Tells this thread's next product (or [`crate::gemm::mlp`], its last product) that `block`
/// is read right after it: its last pass then prefetches `block` into L2 with its own next
/// blocks, so the following product's first tiles do not wait on L3. Products follow each other
/// through ~30 MiB of weights per plan iteration (LeWM's ~70). Every product of the dynamics
/// hints its successor: in-process A/B against no hints, 3 runs each, Fast-LeWM 0.5-3.9% and
/// LeWM 1.8-3.1% less time per call. Only an address to prefetch: a hint that is stale or
/// never used costs a wasted fetch.
pub fn then_prefetch(block: &[f32]) {
    THEN.with(|t| t.set(Some((block.as_ptr(), block.len()))));
}

/// The pending [`then_prefetch`] hint, cleared.
pub(crate) fn take_then() -> Option<(*const f32, usize)> {
    THEN.with(Cell::take)
}

/// Re-arms a hint taken with [`take_then`] (an MLP passes its caller's on to its last product).
pub(crate) fn set_then(hint: Option<(*const f32, usize)>) {
    THEN.with(|t| t.set(hint));
}

#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("fma")
}

/// The bounds every part product checks before its unchecked kernel: the bias covers the
/// columns, and `rows` rows of `kw` inputs in `x` and of `cols.len()` outputs in `y` exist at
/// their strides. `rows` is at least 1.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check_operands(
    x: &[f32],
    rows: usize,
    ldx: usize,
    kw: usize,
    y: &[f32],
    ldy: usize,
    cols: &Range<usize>,
    start: Start,
) {
    let n = cols.len();
    if let Start::Bias(b) = start {
        assert!(b.len() >= cols.end, "matmul: bias shorter than the columns");
    }
    assert!(ldx >= kw && ldy >= n);
    assert!(x.len() >= (rows - 1) * ldx + kw, "matmul: x too short");
    assert!(y.len() >= (rows - 1) * ldy + n, "matmul: y too short");
}

/// The same product without SIMD intrinsics (any CPU; also the kernel's test reference for the
/// panel walk).
#[allow(clippy::too_many_arguments)]
pub fn portable(
    x: &[f32],
    rows: usize,
    ldx: usize,
    w: &PackedMatrix,
    cols: Range<usize>,
    ks: Range<usize>,
    start: Start,
    y: &mut [f32],
    ldy: usize,
) {
    let n = cols.len();
    if let Start::Bias(b) = start {
        for r in 0..rows {
            y[r * ldy..r * ldy + n].copy_from_slice(&b[cols.clone()]);
        }
    }
    for p in cols.start / NR..cols.end.div_ceil(NR) {
        let c0 = p * NR - cols.start;
        let width = NR.min(cols.end - p * NR);
        let panel = w.block(p, ks.start, ks.len());
        for r in 0..rows {
            let mut acc = [0f32; NR];
            for (kk, wrow) in panel.chunks_exact(NR).enumerate() {
                let a = x[r * ldx + kk];
                acc.iter_mut().zip(wrow).for_each(|(acc, w)| *acc = a.mul_add(*w, *acc));
            }
            y[r * ldy + c0..r * ldy + c0 + width]
                .iter_mut()
                .zip(&acc)
                .for_each(|(y, a)| *y += a);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use std::ops::Range;

    use super::{MR, Start};
    use crate::gelu::{Activation, wide};
    use crate::packed::{NR, PackedMatrix};
    /// AVX-512 registers per panel row.
    const NV: usize = NR / 16;
    /// k-steps per unrolled group of the tile's loop.
    const GROUP: usize = 4;

    /// # Safety
    /// AVX-512F, DQ and FMA present; `x`, `y`, `cols`, `ks`, `start` as checked by
    /// [`super::matmul_part`].
    #[target_feature(enable = "avx512f,avx512dq,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn matmul(
        x: &[f32],
        rows: usize,
        ldx: usize,
        w: &PackedMatrix,
        cols: Range<usize>,
        ks: Range<usize>,
        start: Start,
        act: Option<Activation>,
        y: &mut [f32],
        ldy: usize,
    ) {
        let (p0, p1) = (cols.start / NR, cols.end.div_ceil(NR));
        let yp = y.as_mut_ptr();
        let tiles = rows.div_ceil(MR);
        let kcb = super::k_block(ks.len());
        // After the last pass: the next product's first block, where the caller said.
        let then = super::take_then();
        for k0 in ks.clone().step_by(kcb) {
            let kc = kcb.min(ks.end - k0);
            for p in p0..p1 {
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
                // The block the next pass needs: fetched into L2 a slice per row tile while
                // this one computes (from L3 the first tile would otherwise wait on it).
                let at = |b: &[f32]| Some((b.as_ptr(), b.len()));
                let next = if p + 1 < p1 {
                    at(w.block(p + 1, k0, kc))
                } else if k0 + kcb < ks.end {
                    at(w.block(p0, k0 + kcb, kcb.min(ks.end - k0 - kcb)))
                } else {
                    then
                };
                let lines = next.map_or(0, |(_, len)| len / 16);
                let per_tile = lines.div_ceil(tiles);
                for (ti, t0) in (0..rows).step_by(MR).enumerate() {
                    // This tile's slice of the next block, issued through its k-loop (a burst
                    // of ~40 prefetches at the tile's start stalled on the fill buffers).
                    let pf = match next {
                        Some((nb, _)) => {
                            let first = (ti * per_tile).min(lines);
                            // first * 16 <= the block's length.
                            (nb.wrapping_add(first * 16), ((ti + 1) * per_tile).min(lines) - first)
                        }
                        None => (std::ptr::null(), 0),
                    };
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
    /// (first line, lines) of 16 floats to fetch into L2 on the way.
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
        prefetch: (*const f32, usize),
    ) {
        let (pf, lines) = prefetch;
        let lane: [u16; NV] = std::array::from_fn(|j| (mask >> (16 * j)) as u16);
        let mut acc = [[_mm512_setzero_ps(); NV]; R];
        // SAFETY (all blocks below): the pointer ranges are those the contract names; masked
        // loads and stores touch only the columns in `mask`.
        match init {
            Some(bias) => unsafe {
                let bv: [__m512; NV] = std::array::from_fn(|j| _mm512_maskz_loadu_ps(lane[j], bias.add(16 * j)));
                acc.iter_mut().for_each(|row| *row = bv);
            },
            None => unsafe {
                for (i, row) in acc.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = _mm512_maskz_loadu_ps(lane[j], c.add(i * ldc + 16 * j));
                    }
                }
            },
        }
        // One pointer per row, so each broadcast addresses `row + 4 kk + displacement`.
        let rows: [*const f32; R] = std::array::from_fn(|i| unsafe { a.add(i * lda) });
        // k-step `kk`: one panel row against every row's `a[kk]` (a macro: a closure here
        // does not inherit the AVX-512 target features and measured 3% slower).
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
        // the FMA ports (`predict_time paper 40 fast-lewm f32 terminal`, alternated: 1.288 ->
        // 1.254 s, medians of 8; groups of two or eight measured slower in `kernel_bench`).
        let groups = kc / GROUP;
        let per_group = lines.div_ceil(groups.max(1));
        let (mut issued, mut kk) = (0, 0);
        while kk + GROUP <= kc {
            for _ in 0..per_group {
                if issued < lines {
                    // A prefetch never faults; `wrapping_add`, as a hint's block may be one a
                    // caller named for a product that never came.
                    _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(issued * 16).cast());
                    issued += 1;
                }
            }
            for u in 0..GROUP {
                step!(kk + u);
            }
            kk += GROUP;
        }
        while kk < kc {
            step!(kk);
            kk += 1;
        }
        for line in issued..lines {
            _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(line * 16).cast());
        }
        match act {
            Some(Activation::Gelu) => acc.iter_mut().flatten().for_each(|v| *v = wide::gelu16(*v)),
            Some(Activation::Silu) => acc.iter_mut().flatten().for_each(|v| *v = wide::silu16(*v)),
            None => {}
        }
        for (i, row) in acc.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                unsafe { _mm512_mask_storeu_ps(c.add(i * ldc + 16 * j), lane[j], *v) };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32) - 0.5
            })
            .collect()
    }

    /// `x W + b` in f64, row-major, for strided x.
    fn naive(x: &[f32], rows: usize, ldx: usize, w: &[f32], b: &[f32], k: usize, n: usize) -> Vec<f64> {
        let mut y = vec![0f64; rows * n];
        for r in 0..rows {
            for j in 0..n {
                let s: f64 = (0..k).map(|t| x[r * ldx + t] as f64 * w[t * n + j] as f64).sum();
                y[r * n + j] = s + b[j] as f64;
            }
        }
        y
    }

    fn check(rows: usize, k: usize, n: usize, ldx: usize, ldy: usize, simd: bool) {
        let x = values(rows.max(1) * ldx, 1 + rows as u32);
        let w = values(k * n, 7 + k as u32);
        let b = values(n, 3 + n as u32);
        let packed = PackedMatrix::new(&w, k, n);
        // Poison the gaps between rows: they must survive untouched.
        let mut y = vec![f32::NAN; rows.max(1) * ldy];
        if simd {
            matmul_bias(&x, rows, ldx, &packed, &b, &mut y, ldy);
        } else {
            portable(&x, rows, ldx, &packed, 0..n, 0..k, Start::Bias(&b), &mut y, ldy);
        }
        let want = naive(&x, rows, ldx, &w, &b, k, n);
        for r in 0..rows {
            for j in 0..ldy {
                let got = y[r * ldy + j];
                if j < n {
                    let e = (got as f64 - want[r * n + j]).abs();
                    assert!(
                        e <= 1e-5 * (k as f64).sqrt().max(1.0),
                        "[{rows}x{k}x{n}] ({r}, {j}): {got} vs {}",
                        want[r * n + j]
                    );
                } else {
                    assert!(got.is_nan(), "[{rows}x{k}x{n}] wrote past the row at ({r}, {j})");
                }
            }
        }
    }

    #[test]
    fn odd_shapes_edge_tiles_and_k_blocks_match_a_naive_product() {
        for simd in [true, false] {
            for (rows, k, n) in [
                (1, 1, 1),
                (13, 7, 33),
                (12, 192, 32),
                (25, 300, 70),
                (5, 513, 31),
                (37, 256, 64),
                (11, 257, 96),
                (24, 40, 17),
                (110, 192, 576),
                (7, 129, 150),
            ] {
                check(rows, k, n, k, n, simd);
                check(rows, k, n, k + 5, n + 3, simd);
            }
        }
    }

    /// An MLP blocked by hidden units: column ranges of one product, then k ranges of the next
    /// summed into one output (`Bias` then `Add`), give the whole product.
    #[test]
    fn column_and_k_ranges_compose_to_the_whole_product() {
        let (rows, k, n) = (29, 300, 2 * NR + 6);
        let x = values(rows * k, 5);
        let w = values(k * n, 9);
        let b = values(n, 13);
        let packed = PackedMatrix::new(&w, k, n);
        let want = naive(&x, rows, k, &w, &b, k, n);
        for simd in [true, false] {
            let run = |x: &[f32], cols: Range<usize>, ks: Range<usize>, start: Start, y: &mut [f32], ldy: usize| {
                if simd {
                    matmul_part(x, rows, k, &packed, cols, ks, start, None, y, ldy)
                } else {
                    portable(x, rows, k, &packed, cols, ks, start, y, ldy)
                }
            };
            // Columns: the first panel, then the rest (a full and a masked panel) into one output.
            let mut y = vec![f32::NAN; rows * n];
            run(&x, 0..NR, 0..k, Start::Bias(&b), &mut y, n);
            run(&x, NR..n, 0..k, Start::Bias(&b), &mut y[NR..], n);
            // k: [0, 100) from the bias, then [100, 300) added, x offset to each range's start.
            let mut z = vec![f32::NAN; rows * n];
            run(&x, 0..n, 0..100, Start::Bias(&b), &mut z, n);
            run(&x[100..], 0..n, 100..k, Start::Add, &mut z, n);
            for r in 0..rows {
                for j in 0..n {
                    let e = 1e-5 * (k as f64).sqrt();
                    assert!((y[r * n + j] as f64 - want[r * n + j]).abs() <= e, "cols ({r}, {j})");
                    assert!((z[r * n + j] as f64 - want[r * n + j]).abs() <= e, "ks ({r}, {j})");
                }
            }
        }
    }

    /// The fused activation equals the product followed by the slice activation, over k-blocks
    /// (applied once, after the last), masked edge columns and edge row tiles.
    #[test]
    fn fused_activations_match_a_separate_pass() {
        for (rows, k, n) in [(29, 300, 70), (12, 192, 32), (5, 10, 768)] {
            let x = values(rows * k, 21);
            let w = values(k * n, 23);
            let b = values(n, 29);
            let packed = PackedMatrix::new(&w, k, n);
            for act in [Activation::Gelu, Activation::Silu] {
                // Scaled up so GELU and SiLU see their curved range, not just near 0.
                let x: Vec<f32> = x.iter().map(|v| 4.0 * v).collect();
                let mut want = vec![0f32; rows * n];
                matmul_bias(&x, rows, k, &packed, &b, &mut want, n);
                act.slice(&mut want);
                let mut got = vec![f32::NAN; rows * n];
                matmul_part(
                    &x,
                    rows,
                    k,
                    &packed,
                    0..n,
                    0..k,
                    Start::Bias(&b),
                    Some(act),
                    &mut got,
                    n,
                );
                for (i, (g, e)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        (g - e).abs() <= 1e-5 * e.abs().max(1.0),
                        "{act:?} [{rows}x{k}x{n}] {i}: {g} vs {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn empty_inner_dimension_gives_the_bias() {
        let packed = PackedMatrix::new(&[], 0, 3);
        let mut y = vec![0f32; 6];
        matmul_bias(&[], 2, 0, &packed, &[1.0, 2.0, 3.0], &mut y, 3);
        assert_eq!(y, [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
    }
}
