//! Fast-LeWM's pointwise predictor (docs/model.md §2.4) over the wanted prefixes of one task's
//! candidates (the engine runs one share of the candidates per thread): the fusion of each
//! prefix with the anchor, the AdaLN-zero blocks, the final norm and `pred_proj`. Every row is
//! computed on its own, so the rows of a whole task pass each weight matrix together.
//!
//! Two exact refactorings of the release's arithmetic, made once (they change only rounding):
//! a block's value branch is `to_out(to_v(LN_v(h)))` with nothing nonlinear between the three,
//! so it is one `[D, D]` layer; and with one anchor z for every row (CEM), the fusion's first
//! product over `LN([z, p, z * p])` folds z into a `[D, hidden]` matrix ([`AnchorFusion`]).

use fastlewm_model::fast_lewm::FastLewmDynamics;
use gemm::Parallelism;

use crate::bf16::Precision;
use crate::error::EngineError;
use crate::gelu::{gelu_slice, silu_slice};
use crate::gemm::{Mode, ROW_TILE, gelu_mlp, linear, next_block, row_tiles};
use crate::kernel::{Lhs, Out, Then};
use crate::norm::{layer_norm, modulated_row};
use crate::scratch::{Scratch, grow};
use crate::weights::{Affine, Dense, ProjectorWeights};

/// Epsilon of the blocks' parameter-free LayerNorm (the model's constant).
const ADALN_EPS: f32 = fastlewm_model::ADALN_EPS as f32;
/// Epsilon of the affine LayerNorms (fusion, value, MLP, final).
const NORM_EPS: f32 = fastlewm_model::NORM_EPS as f32;

pub struct PointwiseBlockWeights {
    /// SiLU(p) -> shift, scale, gate of the value branch, then of the MLP: `[D, 6D]`.
    pub modulation: Dense,
    /// The value branch's LayerNorm affine, `to_v` and `to_out` as one layer.
    pub value: Dense,
    /// The MLP's LayerNorm affine folded in.
    pub fc1: Dense,
    pub fc2: Dense,
}

pub struct PredictorWeights {
    /// The fusion's LayerNorm affine folded in; input `[z | p | z * p]`.
    pub fusion_fc1: Dense,
    pub fusion_fc2: Dense,
    pub blocks: Vec<PointwiseBlockWeights>,
    /// The final LayerNorm's affine folded into its first linear.
    pub pred_proj: ProjectorWeights,
}

impl PredictorWeights {
    pub fn new(m: &FastLewmDynamics) -> Result<Self, EngineError> {
        let eps = fastlewm_model::NORM_EPS;
        let p = &m.predictor;
        let fusion_norm = Affine::from_layer_norm("predictor.fusion_norm", &p.fusion_norm, eps)?;
        let blocks = p
            .blocks
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let name = format!("predictor.blocks.{i}");
                let value_norm = Affine::from_layer_norm(&name, &b.value_norm, eps)?;
                let to_v = Dense::from_linear(&name, &b.to_v)?.after_affine(&value_norm);
                Ok(PointwiseBlockWeights {
                    modulation: Dense::from_linear(&name, &b.modulation)?,
                    value: to_v.then(&Dense::from_linear(&name, &b.to_out)?),
                    fc1: Dense::from_linear(&name, &b.mlp.fc1)?.after_affine(&Affine::from_layer_norm(
                        &name,
                        &b.mlp_norm,
                        eps,
                    )?),
                    fc2: Dense::from_linear(&name, &b.mlp.fc2)?,
                })
            })
            .collect::<Result<_, EngineError>>()?;
        let norm = Affine::from_layer_norm("predictor.norm", &p.norm, eps)?;
        Ok(Self {
            fusion_fc1: Dense::from_linear("predictor.fusion_fc1", &p.fusion_fc1)?.after_affine(&fusion_norm),
            fusion_fc2: Dense::from_linear("predictor.fusion_fc2", &p.fusion_fc2)?,
            blocks,
            pred_proj: ProjectorWeights::new("pred_proj", &m.pred_proj, Some(&norm))?,
        })
    }

    /// Widest hidden layer here (sizes the scratch).
    pub fn widest(&self) -> usize {
        self.blocks
            .iter()
            .map(|b| b.fc1.d_out.max(b.modulation.d_out))
            .chain([self.fusion_fc1.d_out, self.pred_proj.fc1.d_out])
            .max()
            .unwrap_or(0)
    }
}

/// The fusion's first product for one anchor z shared by every row. With `u = [z, p, z * p]`
/// (width 3D), mean `mu` and deviation `sigma`, and the affine-folded layer `W`, `b`:
/// `W^T LN(u) + b = (c0 + M^T p - mu g) / sigma + b`, where `M = W_p + diag(z) W_zp` (`[D, F]`),
/// `c0 = W_z^T z` and `g = W^T 1`. One `[D, F]` product per row then replaces the `[3D, F]`
/// one; `mu` and `sigma` come from z's and each row's sums. Made once per anchor (per plan).
pub struct AnchorFusion {
    pub m: Dense,
    c0: Vec<f32>,
    g: Vec<f32>,
    z: Vec<f32>,
}

impl AnchorFusion {
    pub fn new(fc1: &Dense, z: &[f32]) -> Self {
        let (d, f) = (z.len(), fc1.d_out);
        assert_eq!(fc1.d_in, 3 * d, "predictor: fusion input width");
        let row = |i: usize| &fc1.w[i * f..(i + 1) * f];
        let mut c0 = vec![0f32; f];
        let mut g = vec![0f32; f];
        let mut m = Vec::with_capacity(d * f);
        for (j, &zj) in z.iter().enumerate() {
            let (wz, wp, wzp) = (row(j), row(d + j), row(2 * d + j));
            for k in 0..f {
                c0[k] += wz[k] * zj;
                g[k] += wz[k] + wp[k] + wzp[k];
            }
            m.extend(wp.iter().zip(wzp).map(|(p, zp)| p + zj * zp));
        }
        Self {
            m: Dense::new(m, vec![0.0; f], d, f),
            c0,
            g,
            z: z.to_vec(),
        }
    }

    /// `hidden = GELU((hidden + c0 - mu g) / sigma + b)` for rows whose `hidden` holds `M^T p`;
    /// `prefixes` the same rows' p.
    fn finish(&self, prefixes: &[f32], hidden: &mut [f32], b: &[f32]) {
        let (d, f) = (self.z.len(), self.g.len());
        for (p, h) in prefixes.chunks_exact(d).zip(hidden.chunks_exact_mut(f)) {
            let (mean, inv) = fusion_stats(&self.z, p);
            for (k, h) in h.iter_mut().enumerate() {
                *h = (*h + self.c0[k] - mean * self.g[k]) * inv + b[k];
            }
            gelu_slice(h);
        }
    }
}

/// Mean and 1 / sqrt(var + eps) of `[z, p, z * p]`, in f64 (3D values; two passes).
fn fusion_stats(z: &[f32], p: &[f32]) -> (f32, f32) {
    let n = 3.0 * z.len() as f64;
    let values = || {
        z.iter()
            .map(|&v| v as f64)
            .chain(p.iter().map(|&v| v as f64))
            .chain(z.iter().zip(p).map(|(&a, &b)| (a * b) as f64))
    };
    let mean = values().sum::<f64>() / n;
    let var = values().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean as f32, (1.0 / (var + NORM_EPS as f64).sqrt()) as f32)
}

/// The predictor on one task's rows: `prefixes` `[rows, D]` the prefix tokens, `z` `[rows, D]`
/// each row's anchor; writes the predicted latents into `out` `[rows, D]`. Block by block in
/// row tiles (modulation, the value branch, the MLP) that stay in cache. `anchor`: the
/// [`AnchorFusion`] when every row starts at the same z.
#[allow(clippy::too_many_arguments)]
pub fn run(
    w: &PredictorWeights,
    anchor: Option<&AnchorFusion>,
    d: usize,
    prefixes: &[f32],
    z: &[f32],
    out: &mut [f32],
    s: &mut Scratch,
    precision: Precision,
) {
    let rows = out.len() / d;
    let mode = Mode::new(precision);
    let hidden_len = ROW_TILE * w.widest();
    let x = grow(&mut s.a, rows * d);
    // The fusion: x = z + MLP(LN([z, p, z * p])).
    for (start, n) in row_tiles(rows) {
        let (p, zt) = (&prefixes[start * d..(start + n) * d], &z[start * d..(start + n) * d]);
        let y = grow(&mut s.f, n * d);
        let hidden = grow(&mut s.e, hidden_len);
        let f = w.fusion_fc1.d_out;
        match anchor {
            Some(a) => {
                let h = &mut hidden[..n * f];
                linear(Lhs::new(p, n, d), &a.m, Out::new(h, f), mode, Parallelism::None);
                a.finish(p, h, &w.fusion_fc1.b);
                let then = next_block(&w.blocks[0].modulation, 0, 0..d, precision);
                linear(
                    Lhs::new(h, n, f),
                    &w.fusion_fc2,
                    Out::new(y, d),
                    mode.then(then),
                    Parallelism::None,
                );
            }
            None => {
                let u = grow(&mut s.c, n * 3 * d);
                for ((ur, zr), pr) in u.chunks_exact_mut(3 * d).zip(zt.chunks_exact(d)).zip(p.chunks_exact(d)) {
                    ur[..d].copy_from_slice(zr);
                    ur[d..2 * d].copy_from_slice(pr);
                    ur[2 * d..]
                        .iter_mut()
                        .zip(zr.iter().zip(pr))
                        .for_each(|(o, (a, b))| *o = a * b);
                }
                let normed = grow(&mut s.g, n * 3 * d);
                layer_norm(u, 3 * d, NORM_EPS, normed);
                gelu_mlp(normed, n, &w.fusion_fc1, &w.fusion_fc2, hidden, y, mode);
            }
        }
        let xt = &mut x[start * d..(start + n) * d];
        xt.iter_mut()
            .zip(zt.iter().zip(y.iter()))
            .for_each(|(x, (z, y))| *x = z + y);
    }
    // SiLU(p): every block's modulation reads it.
    let sp = grow(&mut s.b, rows * d);
    sp.copy_from_slice(&prefixes[..rows * d]);
    silu_slice(sp);
    for (i, b) in w.blocks.iter().enumerate() {
        let tiles = row_tiles(rows).count();
        for (ti, (start, n)) in row_tiles(rows).enumerate() {
            let width = b.modulation.d_out;
            let m = grow(&mut s.d, n * width);
            let then = next_block(&b.value, 0, 0..d, precision);
            let spt = Lhs::new(&sp[start * d..(start + n) * d], n, d);
            linear(
                spt,
                &b.modulation,
                Out::new(m, width),
                mode.then(then),
                Parallelism::None,
            );
            let xt = &mut x[start * d..(start + n) * d];
            let (u, v) = (grow(&mut s.g, n * d), grow(&mut s.h, n * d));
            // Value branch: x += gate_v * value(LN(modulate(LN(x), shift_v, scale_v))).
            for ((xi, mi), ui) in xt.chunks_exact(d).zip(m.chunks_exact(width)).zip(u.chunks_exact_mut(d)) {
                modulated_row(xi, &mi[..d], &mi[d..2 * d], ADALN_EPS, ui);
            }
            layer_norm(u, d, NORM_EPS, v);
            let y = grow(&mut s.f, n * d);
            let then = next_block(&b.fc1, 0, 0..d, precision);
            linear(
                Lhs::new(v, n, d),
                &b.value,
                Out::new(y, d),
                mode.then(then),
                Parallelism::None,
            );
            for ((xi, mi), yi) in xt.chunks_exact_mut(d).zip(m.chunks_exact(width)).zip(y.chunks_exact(d)) {
                let gate = &mi[2 * d..3 * d];
                xi.iter_mut().zip(gate).zip(yi).for_each(|((x, g), y)| *x += g * y);
            }
            // MLP branch: x += gate_m * MLP(LN(modulate(LN(x), shift_m, scale_m))).
            for ((xi, mi), ui) in xt.chunks_exact(d).zip(m.chunks_exact(width)).zip(u.chunks_exact_mut(d)) {
                modulated_row(xi, &mi[3 * d..4 * d], &mi[4 * d..5 * d], ADALN_EPS, ui);
            }
            layer_norm(u, d, NORM_EPS, v);
            let hidden = grow(&mut s.e, hidden_len);
            let then = match (ti + 1 < tiles, w.blocks.get(i + 1)) {
                (true, _) => next_block(&b.modulation, 0, 0..d, precision),
                (false, Some(next)) => next_block(&next.modulation, 0, 0..d, precision),
                (false, None) => next_block(&w.pred_proj.fc1, 0, 0..d, precision),
            };
            gelu_mlp(v, n, &b.fc1, &b.fc2, hidden, y, mode.then(then));
            for ((xi, mi), yi) in xt.chunks_exact_mut(d).zip(m.chunks_exact(width)).zip(y.chunks_exact(d)) {
                let gate = &mi[5 * d..6 * d];
                xi.iter_mut().zip(gate).zip(yi).for_each(|((x, g), y)| *x += g * y);
            }
        }
    }
    // The final norm (its affine in pred_proj's first linear), then pred_proj.
    for (start, n) in row_tiles(rows) {
        let v = grow(&mut s.h, n * d);
        layer_norm(&x[start * d..(start + n) * d], d, NORM_EPS, v);
        let hidden = grow(&mut s.e, hidden_len);
        let p = &w.pred_proj;
        gelu_mlp(
            v,
            n,
            &p.fc1,
            &p.fc2,
            hidden,
            &mut out[start * d..(start + n) * d],
            mode.then(Then::NONE),
        );
    }
}
