//! Fast-LeWM's parallel predictor (docs/model.md §2.4) over the wanted prefixes of one task's candidates
//! (the engine runs one share of the candidates per thread).
//!
//! Why the rows of a whole task and not those of one prefix chunk: the predictor's ~33 MiB of
//! weights are the largest stream a plan reads from L3, and under the planner's terminal cost a
//! chunk holds one row per candidate (38 rows); each weight matrix should pass as many rows as a
//! thread has. (Splitting each MLP by hidden units over the threads instead, so the whole
//! population shares one pass, measured no faster: its partial sums and modulations cross
//! between the cores' caches, and it synchronises the threads at every block.)

use crate::bf16::Precision;
use crate::fast_lewm::ModulatedBlockWeights;
use crate::gelu::Activation;
use crate::gemm::{Mode, ROW_TILE, gelu_mlp, mlp, next_block, row_tiles};
use crate::kernel::{Lhs, Then};
use crate::norm::{layer_norm, modulated_row};
use crate::scratch::{Scratch, grow};
use crate::weights::Dense;

/// Epsilon of the predictor's parameter-free LayerNorm (the model's constant).
const ADALN_EPS: f32 = fastlewm_model::ADALN_EPS as f32;

/// The first block's modulation head for an anchor `z` shared by every row, giving the MLP's
/// input and the gate (`[.., 2D]`) instead of shift, scale and gate (`[.., 3D]`).
///
/// Why: with `a = norm(z)` the same for every candidate, the modulated input
/// `a (1 + scale) + shift` is itself affine in the modulation hidden layer `h`:
/// `h (Ws diag(a) + Wt) + a (1 + bs) + bt`. One `[hidden, D]` product then replaces the two
/// that gave scale and shift, and the norm and modulation pass go (~1% of a Fast-LeWM plan's
/// FLOPs). Made once per anchor, i.e. once per plan.
pub fn shared_anchor_head(block: &ModulatedBlockWeights, z: &[f32]) -> Dense {
    let m = &block.mod_fc2;
    let d = z.len();
    assert_eq!(m.d_out, 3 * d, "predictor: modulation head width");
    let mut a = vec![0f32; d];
    layer_norm(z, d, ADALN_EPS, &mut a);
    let mut w = Vec::with_capacity(m.d_in * 2 * d);
    for row in m.w.chunks_exact(m.d_out) {
        let (shift, scale, gate) = (&row[..d], &row[d..2 * d], &row[2 * d..]);
        w.extend(a.iter().zip(scale).zip(shift).map(|((a, sc), sh)| a * sc + sh));
        w.extend_from_slice(gate);
    }
    let (shift, scale, gate) = (&m.b[..d], &m.b[d..2 * d], &m.b[2 * d..]);
    let mut b: Vec<f32> = a
        .iter()
        .zip(scale)
        .zip(shift)
        .map(|((a, sc), sh)| a * (1.0 + sc) + sh)
        .collect();
    b.extend_from_slice(gate);
    Dense::new(w, b, m.d_in, 2 * d)
}

/// The predictor on one task's rows: `prefixes` `[rows, D]` are the prefix encoder's outputs in
/// the form the modulation heads read (normed, SiLU'd); `z` `[rows, D]` is the residual stream,
/// each row's anchor latent on entry and its predicted latent on return. Block by block in row
/// tiles (modulation head, LN + modulate, MLP, gated residual) that stay in cache. `first`:
/// the first block's [`shared_anchor_head`] when every row starts at the same anchor;
/// `precision` the products' number format.
pub fn run(
    blocks: &[ModulatedBlockWeights],
    first: Option<&Dense>,
    d: usize,
    prefixes: &[f32],
    z: &mut [f32],
    s: &mut Scratch,
    precision: Precision,
) {
    let rows = z.len() / d;
    for (i, b) in blocks.iter().enumerate() {
        let folded = first.filter(|_| i == 0);
        let head = folded.unwrap_or(&b.mod_fc2);
        let width = head.d_out;
        let hidden_len = ROW_TILE * b.fc1.d_out.max(b.mod_fc1.d_out);
        let tiles = row_tiles(rows).count();
        for (ti, (start, n)) in row_tiles(rows).enumerate() {
            // Each MLP's last product prefetches the first weights of what follows it.
            let mode = Mode::new(precision).then(next_block(&b.fc1, 0, 0..d, precision));
            let m = grow(&mut s.d, n * width);
            let hidden = grow(&mut s.e, hidden_len);
            let p = Lhs::new(&prefixes[start * d..(start + n) * d], n, d);
            mlp(p, &b.mod_fc1, Activation::Silu, head, hidden, m, mode);
            let zt = &mut z[start * d..(start + n) * d];
            let u = grow(&mut s.g, n * d);
            for ((zi, mi), ui) in zt.chunks_exact(d).zip(m.chunks_exact(width)).zip(u.chunks_exact_mut(d)) {
                if folded.is_some() {
                    ui.copy_from_slice(&mi[..d]);
                } else {
                    modulated_row(zi, &mi[..d], &mi[d..2 * d], ADALN_EPS, ui);
                }
            }
            let y = grow(&mut s.f, n * d);
            let hidden = grow(&mut s.e, hidden_len);
            let then = match (ti + 1 < tiles, blocks.get(i + 1)) {
                (true, _) => next_block(&b.mod_fc1, 0, 0..d, precision),
                (false, Some(next)) => next_block(&next.mod_fc1, 0, 0..d, precision),
                (false, None) => Then::NONE,
            };
            gelu_mlp(u, n, &b.fc1, &b.fc2, hidden, y, Mode::new(precision).then(then));
            for ((zi, mi), yi) in zt.chunks_exact_mut(d).zip(m.chunks_exact(width)).zip(y.chunks_exact(d)) {
                let gate = &mi[width - d..];
                zi.iter_mut().zip(gate).zip(yi).for_each(|((z, g), y)| *z += g * y);
            }
        }
    }
}
