//! Matrix products: layers through our packed-weight kernel (`kernel`), the encoder's strided
//! attention products through the `gemm` crate, and the MLP blocked so its wide hidden
//! activations stay in cache between the two products.

use gemm::Parallelism;
use rayon::prelude::*;

use std::ops::Range;

use crate::bf16::{self, Precision};
use crate::kernel::{MR, Start, first_block, matmul_bias, matmul_part, set_then, take_then, then_prefetch};
use crate::packed::NR;

use crate::gelu::Activation;
use crate::weights::Dense;

/// Rows of the MLP's hidden layer kept live at once (192 x 2048 floats = 1.5 MiB, in the 2 MiB
/// L2). A Fast-LeWM chunk of 38 candidates x 5 prefixes is one tile, so every weight matrix is
/// streamed once per chunk (measured 3-4% faster than 160 on both dynamics, `predict_time`).
pub const ROW_TILE: usize = 192;

/// `y[r, ..] = x[r, ..] W + b` for `rows` rows; row `r` of `x` starts at `r * ldx`, of `y` at
/// `r * ldy`. `par` splits the rows over threads in one contiguous share each (encoder); the
/// dynamics split candidates instead and pass `Parallelism::None`.
pub fn linear(x: &[f32], rows: usize, ldx: usize, layer: &Dense, y: &mut [f32], ldy: usize, par: Parallelism) {
    let threads = match par {
        Parallelism::Rayon(n) => n.max(1),
        _ => 1,
    };
    if bf16::current() == Precision::Bf16 && bf16::amx_available() {
        // Dynamics only (one thread per candidate chunk), so no row split here.
        bf16::matmul_bias(x, rows, ldx, layer.packed_bf16(), &layer.b, y, ldy);
        return;
    }
    let w = layer.packed();
    if threads == 1 || rows < 2 * MR {
        matmul_bias(x, rows, ldx, w, &layer.b, y, ldy);
        return;
    }
    let share = rows.div_ceil(threads).next_multiple_of(MR);
    let y = &mut y[..(rows - 1) * ldy + layer.d_out];
    y.par_chunks_mut(share * ldy).enumerate().for_each(|(i, ys)| {
        let r0 = i * share;
        let n = share.min(rows - r0);
        matmul_bias(&x[r0 * ldx..], n, ldx, w, &layer.b, ys, ldy);
    });
}

/// [`linear`] restricted to `layer`'s output columns `cols` and inputs `ks` (`x` starting at
/// input `ks.start`), then `act` on the outputs, on this thread, in the thread's precision
/// ([`crate::kernel::matmul_part`]; the bf16 product applies `act` in a pass after).
#[allow(clippy::too_many_arguments)]
pub fn linear_part(
    x: &[f32],
    rows: usize,
    ldx: usize,
    layer: &Dense,
    cols: Range<usize>,
    ks: Range<usize>,
    start: Start,
    act: Option<Activation>,
    y: &mut [f32],
    ldy: usize,
) {
    if bf16::current() == Precision::Bf16 && bf16::amx_available() {
        let n = cols.len();
        bf16::matmul_part(x, rows, ldx, layer.packed_bf16(), cols, ks, start, y, ldy);
        if let Some(act) = act {
            act.rows(y, rows, n, ldy);
        }
    } else {
        matmul_part(x, rows, ldx, layer.packed(), cols, ks, start, act, y, ldy);
    }
}

/// Tells this thread's next product (an MLP: its last) that `layer`'s columns from `col` (a
/// panel boundary) over inputs `ks` are read right after it ([`then_prefetch`]); fp32 only.
pub fn read_next(layer: &Dense, col: usize, ks: Range<usize>) {
    if !(bf16::current() == Precision::Bf16 && bf16::amx_available()) {
        then_prefetch(first_block(layer.packed(), &(col..col + NR), &ks));
    }
}

/// `dst = a b` for general strided operands (the encoder's attention products).
#[allow(clippy::too_many_arguments)]
pub fn product(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    a: &[f32],
    a_rs: usize,
    a_cs: usize,
    b: &[f32],
    b_rs: usize,
    b_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(dst.len() >= (m - 1) * dst_rs + n);
    assert!(k == 0 || a.len() > (m - 1) * a_rs + (k - 1) * a_cs);
    assert!(k == 0 || b.len() > (k - 1) * b_rs + (n - 1) * b_cs);
    // SAFETY: bounds checked above for every (row, column) gemm reads or writes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            false,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            0.0f32,
            1.0f32,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// `y = GELU(x W1 + b1) W2 + b2` over `rows` contiguous rows ([`mlp`] with GELU).
pub fn gelu_mlp(x: &[f32], rows: usize, fc1: &Dense, fc2: &Dense, hidden: &mut [f32], y: &mut [f32]) {
    mlp(x, rows, fc1, Activation::Gelu, fc2, hidden, y);
}

/// Hidden units per step of a blocked MLP: fc1's columns and fc2's matching rows (256 x 192
/// floats each, 192 KiB) and the step's hidden slice stay in L2 together.
const HIDDEN_STEP: usize = 256;
/// Most rows of one blocked-MLP tile (the slice is 384 x 256 floats, 384 KiB).
const MLP_TILE: usize = 384;

/// `y = act(x W1 + b1) W2 + b2` over `rows` contiguous rows, on this thread. `hidden` is
/// scratch of at least `HIDDEN_STEP` floats (up to `MLP_TILE * HIDDEN_STEP` are used).
///
/// The hidden layer is never materialised whole: per row tile, a step of HIDDEN_STEP hidden
/// units runs fc1 on those columns with the activation applied as they are stored, and fc2 on
/// the matching rows, summed into `y`. The whole hidden layer of a tile (150 rows x 2048 = 1.2
/// MiB) next to the weights streaming through L2 evicted both; `kernel_bench` loses 13-15% on
/// a product whose output is not in cache.
pub fn mlp(x: &[f32], rows: usize, fc1: &Dense, act: Activation, fc2: &Dense, hidden: &mut [f32], y: &mut [f32]) {
    let (d, h, o) = (fc1.d_in, fc1.d_out, fc2.d_out);
    let step = HIDDEN_STEP.min(h).max(1);
    let tile = MLP_TILE.min(hidden.len() / step).max(1);
    // What follows the whole MLP, if the caller said (see `kernel::then_prefetch`).
    let after = take_then();
    let tiles = rows.div_ceil(tile).max(1);
    for (ti, (start, r)) in tiles_of(rows, tile).enumerate() {
        let (xt, yt) = (&x[start * d..(start + r) * d], &mut y[start * o..(start + r) * o]);
        for h0 in (0..h).step_by(step) {
            let hs = h0..(h0 + step).min(h);
            let w = hs.len();
            let hid = &mut hidden[..r * w];
            read_next(fc2, 0, hs.clone());
            linear_part(xt, r, d, fc1, hs.clone(), 0..d, Start::Bias(&fc1.b), Some(act), hid, w);
            let start = if h0 == 0 { Start::Bias(&fc2.b) } else { Start::Add };
            // Next: fc1's next step, the next tile's first, or whatever follows the MLP.
            if h0 + step < h {
                read_next(fc1, h0 + step, 0..d);
            } else if ti + 1 < tiles {
                read_next(fc1, 0, 0..d);
            } else {
                set_then(after);
            }
            linear_part(hid, r, w, fc2, 0..o, hs, start, None, yt, o);
        }
    }
}

/// `rows` split into near-equal tiles of at most ROW_TILE rows, as (start, rows): 250 rows are
/// two tiles of 125, not 192 + 58 (a short tile reuses each weight panel for few rows).
pub fn row_tiles(rows: usize) -> impl Iterator<Item = (usize, usize)> {
    tiles_of(rows, ROW_TILE)
}

/// `rows` in near-equal tiles of at most `max` rows, as (start, rows).
pub fn tiles_of(rows: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let tiles = rows.div_ceil(max).max(1);
    (0..tiles).map(move |t| {
        let (base, extra) = (rows / tiles, rows % tiles);
        (t * base + t.min(extra), base + usize::from(t < extra))
    })
}

/// Parallelism for a product that should use every rayon thread.
pub fn all_threads() -> Parallelism {
    match rayon::current_num_threads() {
        0 | 1 => Parallelism::None,
        n => Parallelism::Rayon(n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_tiles_cover_the_rows_in_near_equal_pieces() {
        for rows in [0, 1, 95, ROW_TILE, ROW_TILE + 1, 250, 1500] {
            let tiles: Vec<(usize, usize)> = row_tiles(rows).collect();
            let mut next = 0;
            for &(start, n) in &tiles {
                assert_eq!(start, next, "{rows}: {tiles:?}");
                assert!(n <= ROW_TILE);
                next += n;
            }
            assert_eq!(next, rows);
            let (lo, hi) = tiles
                .iter()
                .fold((usize::MAX, 0), |(lo, hi), t| (lo.min(t.1), hi.max(t.1)));
            assert!(hi - lo <= 1, "{rows}: {tiles:?}");
        }
        assert_eq!(row_tiles(250).collect::<Vec<_>>(), [(0, 125), (125, 125)]);
    }
}
