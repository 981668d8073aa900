//! Fast-LeWM's parallel predictor (SPEC §2.4) over the wanted prefixes of one task's candidates
//! (the engine runs one share of the candidates per thread).
//!
//! Why the rows of a whole task and not those of one prefix chunk: the predictor's ~33 MiB of
//! weights are the largest stream a plan reads from L3, and under the planner's terminal cost a
//! chunk holds one row per candidate (38 rows); each weight matrix should pass as many rows as a
//! thread has. (Splitting each MLP by hidden units over the threads instead, so the whole
//! population shares one pass, measured no faster: its partial sums and modulations cross
//! between the cores' caches, and it synchronises the threads at every block.)

use crate::fast_lewm::ModulatedBlockWeights;
use crate::gelu::Activation;
use crate::gemm::{ROW_TILE, gelu_mlp, mlp, row_tiles};
use crate::norm::modulated_row;
use crate::scratch::{Scratch, grow};

/// Epsilon of the predictor's parameter-free LayerNorm.
const ADALN_EPS: f32 = 1e-6;

/// The predictor on one task's rows: `prefixes` `[rows, D]` are the prefix encoder's outputs in
/// the form the modulation heads read (normed, SiLU'd); `z` `[rows, D]` is the residual stream,
/// each row's anchor latent on entry and its predicted latent on return. Block by block in row
/// tiles (modulation head, LN + modulate, MLP, gated residual) that stay in cache.
pub fn run(blocks: &[ModulatedBlockWeights], d: usize, prefixes: &[f32], z: &mut [f32], s: &mut Scratch) {
    let rows = z.len() / d;
    for b in blocks {
        let hidden_len = ROW_TILE * b.fc1.d_out.max(b.mod_fc1.d_out);
        for (start, n) in row_tiles(rows) {
            let m = grow(&mut s.d, n * 3 * d);
            let hidden = grow(&mut s.e, hidden_len);
            let p = &prefixes[start * d..(start + n) * d];
            mlp(p, n, &b.mod_fc1, Activation::Silu, &b.mod_fc2, hidden, m);
            let zt = &mut z[start * d..(start + n) * d];
            let u = grow(&mut s.g, n * d);
            for ((zi, mi), ui) in zt.chunks_exact(d).zip(m.chunks_exact(3 * d)).zip(u.chunks_exact_mut(d)) {
                modulated_row(zi, &mi[..d], &mi[d..2 * d], ADALN_EPS, ui);
            }
            let y = grow(&mut s.f, n * d);
            let hidden = grow(&mut s.e, hidden_len);
            gelu_mlp(u, n, &b.fc1, &b.fc2, hidden, y);
            for ((zi, mi), yi) in zt.chunks_exact_mut(d).zip(m.chunks_exact(3 * d)).zip(y.chunks_exact(d)) {
                let gate = &mi[2 * d..];
                zi.iter_mut().zip(gate).zip(yi).for_each(|((z, g), y)| *z += g * y);
            }
        }
    }
}
