//! Matrix products: layers through our packed-weight kernel (`kernel`), the encoder's strided
//! attention products through the `gemm` crate, and the MLP blocked so its wide hidden
//! activations stay in cache between the two products.

use gemm::Parallelism;
use rayon::prelude::*;

use std::ops::Range;

use crate::bf16::{self, Precision};
use crate::kernel::{Lhs, MR, Out, Part, Start, Then, first_block, matmul_bias, matmul_part};

use crate::gelu::Activation;
use crate::weights::Dense;

/// Rows of the MLP's hidden layer kept live at once (192 x 2048 floats = 1.5 MiB, in the 2 MiB
/// L2). A Fast-LeWM chunk of 38 candidates x 5 prefixes is one tile, so every weight matrix is
/// streamed once per chunk.
pub const ROW_TILE: usize = 192;

/// How one product (or one MLP) runs: its number format, and what it prefetches on its last
/// pass for the product that follows it on this thread ([`Then`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct Mode {
    pub precision: Precision,
    pub then: Then,
}

impl Mode {
    /// Products in `precision`, nothing known to follow.
    pub fn new(precision: Precision) -> Self {
        Mode {
            precision,
            then: Then::NONE,
        }
    }

    /// The same, with `then` read right after.
    pub fn then(self, then: Then) -> Self {
        Mode { then, ..self }
    }
}

/// The first weights a product over `layer`'s columns from `col` (a panel boundary) and inputs
/// `ks` reads, as a prefetch hint for the product before it; none in bf16 (AMX products read
/// their own packing and take no hint).
pub fn next_block(layer: &Dense, col: usize, ks: Range<usize>, precision: Precision) -> Then {
    if precision.on_amx() {
        Then::NONE
    } else {
        first_block(layer.packed(), col, &ks)
    }
}

/// `y[r, ..] = x[r, ..] W + b` for every row of `a`. `par` splits the rows over threads in one
/// contiguous share each (encoder); the dynamics split candidates instead and pass
/// `Parallelism::None`.
pub fn linear(a: Lhs, layer: &Dense, y: Out, mode: Mode, par: Parallelism) {
    let threads = match par {
        Parallelism::Rayon(n) => n.max(1),
        _ => 1,
    };
    if mode.precision.on_amx() {
        // Dynamics only (one thread per candidate chunk), so no row split here.
        bf16::matmul_bias(a, layer.packed_bf16(), &layer.b, y);
        return;
    }
    let w = layer.packed();
    let (rows, ldx) = (a.rows, a.ld);
    if threads == 1 || rows < 2 * MR {
        matmul_bias(a, w, &layer.b, y, mode.then);
        return;
    }
    let share = rows.div_ceil(threads).next_multiple_of(MR);
    let ldy = y.ld;
    let ys = &mut y.y[..(rows - 1) * ldy + layer.d_out];
    ys.par_chunks_mut(share * ldy).enumerate().for_each(|(i, ys)| {
        let r0 = i * share;
        let n = share.min(rows - r0);
        matmul_bias(
            Lhs::new(&a.x[r0 * ldx..], n, ldx),
            w,
            &layer.b,
            Out::new(ys, ldy),
            Then::NONE,
        );
    });
}

/// [`linear`] restricted to `part` of `layer` (columns, inputs from `x`'s column 0 =
/// `part.ks.start`, start, activation, hint), on this thread, in `precision`
/// ([`crate::kernel::matmul_part`]; the bf16 product applies the activation in a pass after).
pub fn linear_part(a: Lhs, layer: &Dense, part: &Part, y: Out, precision: Precision) {
    if precision.on_amx() {
        let (n, ldy) = (part.cols.len(), y.ld);
        let yr: &mut [f32] = y.y;
        bf16::matmul_part(a, layer.packed_bf16(), part, Out::new(yr, ldy));
        if let Some(act) = part.act {
            act.rows(yr, a.rows, n, ldy);
        }
    } else {
        matmul_part(a, layer.packed(), part, y);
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
pub fn gelu_mlp(x: &[f32], rows: usize, fc1: &Dense, fc2: &Dense, hidden: &mut [f32], y: &mut [f32], mode: Mode) {
    mlp(Lhs::new(x, rows, fc1.d_in), fc1, Activation::Gelu, fc2, hidden, y, mode);
}

/// Hidden units per step of a blocked MLP: fc1's columns and fc2's matching rows (256 x 192
/// floats each, 192 KiB) and the step's hidden slice stay in L2 together.
const HIDDEN_STEP: usize = 256;
/// Most rows of one blocked-MLP tile (the slice is 384 x 256 floats, 384 KiB).
const MLP_TILE: usize = 384;

/// `y = act(x W1 + b1) W2 + b2` over the contiguous rows of `a` (`a.ld` = fc1's input width),
/// on this thread, in `mode.precision`; `mode.then` is what follows the whole MLP. `hidden` is
/// scratch of at least `HIDDEN_STEP` floats (up to `MLP_TILE * HIDDEN_STEP` are used).
///
/// The hidden layer is never materialised whole: per row tile, a step of HIDDEN_STEP hidden
/// units runs fc1 on those columns with the activation applied as they are stored, and fc2 on
/// the matching rows, summed into `y`. The whole hidden layer of a tile (150 rows x 2048 = 1.2
/// MiB) next to the weights streaming through L2 evicted both. Each product hints the next one's first weights.
pub fn mlp(a: Lhs, fc1: &Dense, act: Activation, fc2: &Dense, hidden: &mut [f32], y: &mut [f32], mode: Mode) {
    let (d, h, o) = (fc1.d_in, fc1.d_out, fc2.d_out);
    assert_eq!(a.ld, d, "mlp: rows must be contiguous");
    let (x, rows, p) = (a.x, a.rows, mode.precision);
    let step = HIDDEN_STEP.min(h).max(1);
    let tile = MLP_TILE.min(hidden.len() / step).max(1);
    let tiles = rows.div_ceil(tile).max(1);
    for (ti, (start, r)) in tiles_of(rows, tile).enumerate() {
        let (xt, yt) = (&x[start * d..(start + r) * d], &mut y[start * o..(start + r) * o]);
        for h0 in (0..h).step_by(step) {
            let hs = h0..(h0 + step).min(h);
            let w = hs.len();
            let hid = &mut hidden[..r * w];
            let first = Part {
                cols: hs.clone(),
                ks: 0..d,
                start: Start::Bias(&fc1.b),
                act: Some(act),
                then: next_block(fc2, 0, hs.clone(), p),
            };
            linear_part(Lhs::new(xt, r, d), fc1, &first, Out::new(hid, w), p);
            // Next: fc1's next step, the next tile's first, or whatever follows the MLP.
            let then = if h0 + step < h {
                next_block(fc1, h0 + step, 0..d, p)
            } else if ti + 1 < tiles {
                next_block(fc1, 0, 0..d, p)
            } else {
                mode.then
            };
            let second = Part {
                cols: 0..o,
                ks: hs,
                start: if h0 == 0 { Start::Bias(&fc2.b) } else { Start::Add },
                act: None,
                then,
            };
            linear_part(Lhs::new(hid, r, w), fc2, &second, Out::new(yt, o), p);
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
