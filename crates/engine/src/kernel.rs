//! The fp32 matrix product `y = x W + b` against a [`PackedMatrix`]: an AVX-512 register tile of
//! `MR x NR` (6 x 64: 24 accumulators, `kernel/avx512.rs`), an AVX2 one of `MR x 16` (12
//! accumulators, a quarter panel at a time: `kernel/avx2.rs`; on the 2-core Zen 3 it took the
//! Fast-LeWM paper plan from the portable body's to 76% of the fp32 peak) and a portable
//! fallback, with the next block's prefetch shared by both SIMD walks (`kernel/prefetch.rs`).
//!
//! Why 6 x 64 and not 12 x 32 (the same 24 accumulators): each k-step is four panel loads and
//! six broadcasts for 24 FMAs instead of two and twelve, and the broadcasts come from rows of
//! `x` in L2 (about 10% more GFLOP/s on the dynamics).
//!
//! Blocking, for the dynamics' shapes (a few hundred rows, K = 192 .. 2048, N = 192 .. 2048):
//! K in blocks of `KC` so one panel block (`KC x NR`, 32 KiB) stays in L1 while every row tile
//! of the call streams past it (deeper blocks spill L1; a product no deeper than `ONE_BLOCK` runs
//! as one block). Each
//! step of the kernel reads the panel and broadcasts straight from the rows of `x` (packing `x`
//! as well measured slower: it is read only `N / NR` times). The bias initialises the
//! accumulators of the first k-block; later blocks add onto `y`. While one panel block
//! computes, the next is prefetched into L2 a slice per row tile (`prefetch`). Edge columns
//! are masked, edge rows use a narrower tile of the same kernel.

use std::ops::Range;

use crate::gelu::Activation;
use crate::packed::{NR, PackedMatrix};

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod prefetch;

/// Rows per register tile.
pub const MR: usize = 6;
/// Depth of one k-block.
pub const KC: usize = 128;
/// Deepest product run as a single k-block: the latent width, 192. Its 48 KiB panel block
/// overfills L1 a little, but split as 128 + 64 the short block paid a whole pass of loading
/// and storing the accumulators for half the work.
const ONE_BLOCK: usize = 192;

/// How a product's accumulators start.
#[derive(Clone, Copy, Debug)]
pub enum Start<'a> {
    /// `y = bias + x W`; the bias spans the matrix's full width (indexed by absolute column).
    Bias(&'a [f32]),
    /// `y += x W`: a partial sum over another range of k continues.
    Add,
}

/// The left operand of a product: `rows` rows of `x`, row `r` starting at `r * ld`.
#[derive(Clone, Copy, Debug)]
pub struct Lhs<'a> {
    pub x: &'a [f32],
    pub rows: usize,
    pub ld: usize,
}

impl<'a> Lhs<'a> {
    pub fn new(x: &'a [f32], rows: usize, ld: usize) -> Self {
        Lhs { x, rows, ld }
    }
}

/// Where a product writes: row `r` of `y` starting at `r * ld`.
#[derive(Debug)]
pub struct Out<'a> {
    pub y: &'a mut [f32],
    pub ld: usize,
}

impl<'a> Out<'a> {
    pub fn new(y: &'a mut [f32], ld: usize) -> Self {
        Out { y, ld }
    }
}

/// The first weights of whatever this thread reads right after a product, so that the
/// product's last pass prefetches them into L2 with its own next blocks and the following
/// product's first tiles do not wait on L3 (a plan cycles through ~30 MiB of weights, LeWM's
/// ~70). Only an address to prefetch: a stale or unused one costs a wasted fetch, never a read.
#[derive(Clone, Copy, Debug, Default)]
pub struct Then(Option<(*const f32, usize)>);

impl Then {
    /// Nothing known follows.
    pub const NONE: Then = Then(None);

    /// `block` is read next.
    pub fn block(block: &[f32]) -> Then {
        Then(Some((block.as_ptr(), block.len())))
    }
}

/// Which part of `W` a product covers, how its accumulators start, the activation applied as
/// they are stored, and what it prefetches for its successor.
#[derive(Clone, Debug)]
pub struct Part<'a> {
    /// Output columns: start on a panel boundary, end on one or at `W`'s width.
    pub cols: Range<usize>,
    /// Inner indices; the left operand's column 0 is `ks.start`.
    pub ks: Range<usize>,
    pub start: Start<'a>,
    pub act: Option<Activation>,
    pub then: Then,
}

impl<'a> Part<'a> {
    /// All of a `k x n` matrix from `bias`, no activation.
    pub fn whole(k: usize, n: usize, bias: &'a [f32], then: Then) -> Self {
        Part {
            cols: 0..n,
            ks: 0..k,
            start: Start::Bias(bias),
            act: None,
            then,
        }
    }
}

/// `y[r, j] = bias[j] + sum_k x[r * ld + k] W[k, j]` for every row of `a`.
pub fn matmul_bias(a: Lhs, w: &PackedMatrix, bias: &[f32], y: Out, then: Then) {
    assert_eq!(bias.len(), w.n(), "matmul: bias width");
    matmul_part(a, w, &Part::whole(w.k(), w.n(), bias, then), y);
}

/// The product restricted to `part`: `y[r, j - cols.start] = act((start) + sum_{k in ks}
/// x[r * ld + k - ks.start] W[k, j])`. An MLP blocked by hidden units runs its first product on
/// a range of columns and its second on the matching range of k. The activation is applied to
/// the accumulators before they are stored, so an MLP's hidden layer is written once, already
/// activated (a separate pass read and wrote it again).
pub fn matmul_part(a: Lhs, w: &PackedMatrix, part: &Part, y: Out) {
    let (x, rows, ldx) = (a.x, a.rows, a.ld);
    let (y, ldy) = (y.y, y.ld);
    let (cols, ks, start, act) = (part.cols.clone(), part.ks.clone(), part.start, part.act);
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
    check_operands(a, kw, y, ldy, &cols, start);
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
    if crate::cpu::wide() {
        // SAFETY: the CPU has AVX-512F, DQ and FMA; the asserts above bound every row and
        // column the kernel reads from x or writes to y.
        unsafe { avx512::matmul(Lhs::new(x, rows, ldx), w, part, Out::new(y, ldy)) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::avx2() {
        // SAFETY: the CPU has AVX2 and FMA; the asserts above bound every row and column the
        // kernel reads from x or writes to y.
        unsafe { avx2::matmul(Lhs::new(x, rows, ldx), w, part, Out::new(y, ldy)) };
        return;
    }
    portable(
        a,
        w,
        &Part {
            act: None,
            ..part.clone()
        },
        Out::new(y, ldy),
    );
    if let Some(act) = act {
        act.rows(y, rows, n, ldy);
    }
}

/// Depth of the k-blocks of a product over `depth` inputs.
fn k_block(depth: usize) -> usize {
    if depth <= ONE_BLOCK { depth } else { KC }
}

/// The first panel block a product over columns from `col` (a panel boundary) and inputs `ks`
/// of `w` reads: what to prefetch when that product comes next.
pub fn first_block(w: &PackedMatrix, col: usize, ks: &Range<usize>) -> Then {
    Then::block(w.block(col / NR, ks.start, k_block(ks.len()).min(ks.len())))
}

/// The bounds every part product checks before its unchecked kernel: the bias covers the
/// columns, and `a.rows` rows of `kw` inputs in `a` and of `cols.len()` outputs in `y` exist at
/// their strides. `a.rows` is at least 1.
pub(crate) fn check_operands(a: Lhs, kw: usize, y: &[f32], ldy: usize, cols: &Range<usize>, start: Start) {
    let (x, rows, ldx) = (a.x, a.rows, a.ld);
    let n = cols.len();
    if let Start::Bias(b) = start {
        assert!(b.len() >= cols.end, "matmul: bias shorter than the columns");
    }
    assert!(ldx >= kw && ldy >= n);
    assert!(x.len() >= (rows - 1) * ldx + kw, "matmul: x too short");
    assert!(y.len() >= (rows - 1) * ldy + n, "matmul: y too short");
}

/// The same product without SIMD intrinsics (any CPU; also the kernel's test reference for the
/// panel walk). `part.act` and `part.then` are not applied here: [`matmul_part`] applies the
/// activation after, and there is nothing to prefetch for.
pub fn portable(a: Lhs, w: &PackedMatrix, part: &Part, y: Out) {
    let (x, rows, ldx) = (a.x, a.rows, a.ld);
    let (y, ldy) = (y.y, y.ld);
    let (cols, ks, start) = (part.cols.clone(), part.ks.clone(), part.start);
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
            matmul_bias(Lhs::new(&x, rows, ldx), &packed, &b, Out::new(&mut y, ldy), Then::NONE);
        } else {
            let part = Part::whole(k, n, &b, Then::NONE);
            portable(Lhs::new(&x, rows, ldx), &packed, &part, Out::new(&mut y, ldy));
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
                let part = Part {
                    cols,
                    ks,
                    start,
                    act: None,
                    then: Then::NONE,
                };
                if simd {
                    matmul_part(Lhs::new(x, rows, k), &packed, &part, Out::new(y, ldy))
                } else {
                    portable(Lhs::new(x, rows, k), &packed, &part, Out::new(y, ldy))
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
                matmul_bias(Lhs::new(&x, rows, k), &packed, &b, Out::new(&mut want, n), Then::NONE);
                act.slice(&mut want);
                let mut got = vec![f32::NAN; rows * n];
                let part = Part {
                    act: Some(act),
                    ..Part::whole(k, n, &b, Then::NONE)
                };
                matmul_part(Lhs::new(&x, rows, k), &packed, &part, Out::new(&mut got, n));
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
        matmul_bias(
            Lhs::new(&[], 2, 0),
            &packed,
            &[1.0, 2.0, 3.0],
            Out::new(&mut y, 3),
            Then::NONE,
        );
        assert_eq!(y, [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
    }
}
