//! LeWM dynamics (docs/model.md §2.3) rolled out for a chunk of candidates exactly as burn's
//! `LewmDynamics::rollout`: step `len` runs the predictor on the window of the last `history`
//! (latent, action) pairs, positions 0.. by place in the window, and appends
//! `pred_proj(last token)`.
//!
//! What is reused, because it is truly unchanged:
//! - the AdaLN modulation of each action (it depends on the action alone, not its position),
//!   computed once per candidate for all blocks in one wide GEMM;
//! - while the window still grows from the start (`len <= history`), every earlier token keeps
//!   its latent, action and position, and attention is causal, so its keys/values at every
//!   layer are those of the previous step: only the new token is run. Once the window slides,
//!   every token's position changes and the whole window is recomputed, so its keys/values
//!   live only for their layer's attention, in an L2-sized buffer: written into the 22 MiB
//!   cache they came back from L3;
//! - in the last layer only the last token's output is read, so the other tokens stop after
//!   their keys/values.
//!
//! The attention sublayer runs a group of heads at a time (keys/values written straight into
//! the cache, queries, attention, that group's share of the output projection), so no whole
//! `[rows, 3 x 1024]` projection passes through L2 beside the streaming weights.

use fastlewm_model::WorldModel;
use fastlewm_model::lewm::{ConditionalBlock, LewmDynamics};
use gemm::Parallelism;

use crate::action::ActionWeights;
use crate::attention::{MAX_KEYS, attend_one};
use crate::bf16::Precision;
use crate::error::EngineError;
use crate::gelu::silu_slice;
use crate::gemm::{Mode, ROW_TILE, gelu_mlp, linear, linear_part, next_block};
use crate::kernel::{Lhs, Out, Part, Start, Then};
use crate::norm::{layer_norm, modulated_row};
use crate::packed::NR;
use crate::scratch::{Scratch, grow};
use crate::weights::{Affine, Dense, ProjectorWeights, param};

/// Epsilon of the parameter-free LayerNorm the modulation applies to (the model's constant).
const ADALN_EPS: f32 = fastlewm_model::ADALN_EPS as f32;
/// Epsilon of the affine LayerNorms (attn_norm, mlp_norm, the predictor's final norm).
const NORM_EPS: f64 = fastlewm_model::NORM_EPS;

pub struct ConditionalBlockWeights {
    /// The qkv projection with attn_norm's affine folded in, split: the queries `[D, inner]`,
    /// and keys/values `[D, 2 inner]` with their columns regrouped by head group,
    /// `[k_g0 | v_g0 | k_g1 | v_g1 | ...]`, the key/value cache's row layout.
    pub q: Dense,
    pub kv: Dense,
    pub out: Dense,
    /// mlp_norm's affine folded in.
    pub fc1: Dense,
    pub fc2: Dense,
    pub heads: usize,
    pub head_dim: usize,
    /// Heads per group x head_dim: the width of one group's q, k, v and context.
    pub group: usize,
}

/// Most columns of one head group: its q, k, v and context slices for 150-450 rows and its
/// weight slices stay in L2 together.
const GROUP_WIDTH: usize = 256;

/// How many groups the attention's heads run in: the fewest whose width fits GROUP_WIDTH,
/// divides the heads evenly and keeps each group's columns on the kernels' panel
/// boundaries; else one group of all heads.
pub fn head_groups(heads: usize, head_dim: usize) -> usize {
    let per_group = (1..=heads)
        .rev()
        .find(|&g| heads.is_multiple_of(g) && g * head_dim <= GROUP_WIDTH && (g * head_dim).is_multiple_of(NR))
        .unwrap_or(heads);
    heads / per_group
}

impl ConditionalBlockWeights {
    fn new(name: &str, b: &ConditionalBlock, heads: usize) -> Result<Self, EngineError> {
        let attn_norm = Affine::from_layer_norm(name, &b.attn_norm, NORM_EPS)?;
        let mlp_norm = Affine::from_layer_norm(name, &b.mlp_norm, NORM_EPS)?;
        let qkv = Dense::from_linear(name, &b.attn.qkv)?.after_affine(&attn_norm);
        let inner = qkv.d_out / 3;
        let head_dim = inner / heads;
        let group = inner / head_groups(heads, head_dim);
        let kv_cols: Vec<usize> = (0..inner / group)
            .flat_map(|g| (0..2).flat_map(move |part| (0..group).map(move |j| (1 + part) * inner + g * group + j)))
            .collect();
        Ok(Self {
            head_dim,
            group,
            q: qkv.columns(&(0..inner).collect::<Vec<_>>()),
            kv: qkv.columns(&kv_cols),
            out: Dense::from_linear(name, &b.attn.out)?,
            fc1: Dense::from_linear(name, &b.mlp.fc1)?.after_affine(&mlp_norm),
            fc2: Dense::from_linear(name, &b.mlp.fc2)?,
            heads,
        })
    }

    fn inner(&self) -> usize {
        self.heads * self.head_dim
    }
}

pub struct LewmWeights {
    pub action: ActionWeights,
    /// Every block's `Linear(D, 6D)` side by side: `[D, depth * 6D]`, read after SiLU.
    pub adaln: Dense,
    /// Learned positions `[history, D]`.
    pub pos: Vec<f32>,
    pub blocks: Vec<ConditionalBlockWeights>,
    /// The predictor's final LayerNorm folded into pred_proj's first linear.
    pub pred_proj: ProjectorWeights,
    pub history: usize,
    pub d: usize,
}

impl LewmWeights {
    pub fn new(model: &WorldModel, m: &LewmDynamics) -> Result<Self, EngineError> {
        let c = model.config();
        let blocks = m
            .predictor
            .blocks
            .iter()
            .enumerate()
            .map(|(i, b)| ConditionalBlockWeights::new(&format!("predictor.blocks.{i}"), b, c.lewm.heads))
            .collect::<Result<Vec<_>, _>>()?;
        let adaln = m
            .predictor
            .blocks
            .iter()
            .map(|b| Dense::from_linear("predictor.adaln", &b.adaln))
            .collect::<Result<Vec<_>, _>>()?;
        let norm = Affine::from_layer_norm("predictor.norm", &m.predictor.norm, NORM_EPS)?;
        Ok(Self {
            action: ActionWeights::new("action_encoder", &m.action_encoder)?,
            adaln: Dense::concat_outputs(&adaln),
            pos: param("predictor.pos_embed", &m.predictor.pos_embed)?,
            blocks,
            pred_proj: ProjectorWeights::new("pred_proj", &m.pred_proj, Some(&norm))?,
            history: c.history,
            d: c.latent_dim,
        })
    }

    /// Rolls out `c` candidates: `z` is `[c, D]` or one shared row `[1, D]`, `blocks`
    /// `[c, m, block_dim]` (the model's own blocks). Writes the m predicted latents `[c, m, D]`.
    /// Products run in `precision`.
    #[allow(clippy::too_many_arguments)]
    pub fn predict_chunk(
        &self,
        z: &[f32],
        blocks: &[f32],
        c: usize,
        m: usize,
        out: &mut [f32],
        s: &mut Scratch,
        precision: Precision,
    ) {
        let d = self.d;
        let hist = self.history;
        let depth = self.blocks.len();
        assert!(hist <= MAX_KEYS);
        let shared = z.len() == d;
        let mod_w = 6 * d;
        let inner_max = self.blocks.iter().map(|b| b.inner()).max().unwrap_or(0);
        let widest = self
            .blocks
            .iter()
            .map(|b| b.fc1.d_out)
            .chain([self.pred_proj.fc1.d_out])
            .max()
            .unwrap_or(0);

        // Action tokens -> SiLU -> every block's modulation, once per action.
        let hidden = grow(&mut s.e, (c * m * self.action.first.d_out).max(ROW_TILE * widest));
        let act = grow(&mut s.g, c * m * d);
        self.action.embed(blocks, c * m, hidden, act, precision);
        silu_slice(act);
        let mods = grow(&mut s.h, c * m * depth * mod_w);
        let mods_out = Out::new(mods, depth * mod_w);
        linear(
            Lhs::new(act, c * m, d),
            &self.adaln,
            mods_out,
            Mode::new(precision),
            Parallelism::None,
        );

        let kv_row = 2 * inner_max;
        let kv = grow(&mut s.kv, depth * c * hist * kv_row);
        let kv_at = |l: usize, cand: usize, p: usize| ((l * c + cand) * hist + p) * kv_row;
        let x = grow(&mut s.a, c * hist * d);
        let u = grow(&mut s.b, c * hist * d);
        let group_max = self.blocks.iter().map(|b| b.group).max().unwrap_or(0);
        let qs = grow(&mut s.c, c * hist * group_max);
        let ctx = grow(&mut s.d, c * hist * group_max);
        let y = grow(&mut s.f, c * hist * d);
        let window_kv = grow(&mut s.window_kv, c * hist * 2 * group_max);

        let mut prev_start = usize::MAX;
        let mut cached = 0;
        for len in 1..=m {
            let start = len.saturating_sub(hist);
            let t = len - start;
            let first_new = if start == prev_start { cached } else { 0 };
            prev_start = start;
            let nn = t - first_new;
            // Row r: candidate r / nn, window position first_new + r % nn.
            let mut rows = c * nn;
            let row_pos = |r: usize, compact: bool| -> (usize, usize) {
                if compact {
                    (r, t - 1)
                } else {
                    (r / nn, first_new + r % nn)
                }
            };
            for r in 0..rows {
                let (cand, p) = row_pos(r, false);
                let a = start + p;
                let lat: &[f32] = if a == 0 {
                    if shared { z } else { &z[cand * d..(cand + 1) * d] }
                } else {
                    &out[(cand * m + a - 1) * d..(cand * m + a) * d]
                };
                for ((x, l), q) in x[r * d..(r + 1) * d]
                    .iter_mut()
                    .zip(lat)
                    .zip(&self.pos[p * d..(p + 1) * d])
                {
                    *x = l + q;
                }
            }
            let mut compact = false;
            for (l, b) in self.blocks.iter().enumerate() {
                let inner = b.inner();
                let m_at = |cand: usize, p: usize| &mods[((cand * m + start + p) * depth + l) * mod_w..][..mod_w];
                // Attention sublayer: modulate(LN x) -> attn_norm (folded into q, kv) -> attention.
                for r in 0..rows {
                    let (cand, p) = row_pos(r, compact);
                    let mo = m_at(cand, p);
                    modulated_row(
                        &x[r * d..(r + 1) * d],
                        &mo[..d],
                        &mo[d..2 * d],
                        ADALN_EPS,
                        &mut y[r * d..(r + 1) * d],
                    );
                }
                layer_norm(&y[..rows * d], d, NORM_EPS as f32, &mut u[..rows * d]);
                // Keys/values: a growing window's one new token per candidate goes to the cache
                // (each candidate's row at one stride) for the steps after. A sliding window's
                // are read by this layer's attention alone (the next step recomputes them all):
                // they go to a group-sized buffer in L2 instead.
                let kv_rows = rows;
                let window = nn > 1;
                debug_assert!(!window || (first_new == 0 && nn == hist));
                let (kv0, cache_stride) = (kv_at(l, 0, first_new), hist * kv_row);
                // The last layer only feeds the last token onward: its other rows stop after
                // their keys/values (their queries are row nn - 1 of each candidate in u).
                let (q_ld, q_off) = if l + 1 == depth && nn > 1 {
                    for cand in 0..c {
                        x.copy_within((cand * nn + nn - 1) * d..(cand * nn + nn) * d, cand * d);
                    }
                    rows = c;
                    compact = true;
                    (nn * d, (nn - 1) * d)
                } else {
                    (d, 0)
                };
                // A group of heads at a time: its keys/values, queries, attention and share of
                // the output projection (summed into y), so each group's slices stay in cache.
                let gw = b.group;
                for g in 0..inner / gw {
                    let (kc, qc) = (2 * g * gw..2 * (g + 1) * gw, g * gw..(g + 1) * gw);
                    let (kv_out, kv_stride): (&mut [f32], usize) = if window {
                        (&mut window_kv[..], 2 * gw)
                    } else {
                        (&mut kv[kv0 + 2 * g * gw..], cache_stride)
                    };
                    let keys = Part {
                        cols: kc,
                        ks: 0..d,
                        start: Start::Bias(&b.kv.b),
                        act: None,
                        then: next_block(&b.q, qc.start, 0..d, precision),
                    };
                    let kv_dst = Out::new(kv_out, kv_stride);
                    linear_part(Lhs::new(u, kv_rows, d), &b.kv, &keys, kv_dst, precision);
                    let queries = Part {
                        cols: qc.clone(),
                        ks: 0..d,
                        start: Start::Bias(&b.q.b),
                        act: None,
                        then: next_block(&b.out, 0, qc.clone(), precision),
                    };
                    let q_src = Lhs::new(&u[q_off..], rows, q_ld);
                    linear_part(q_src, &b.q, &queries, Out::new(qs, gw), precision);
                    let kv_ref: &[f32] = if window { window_kv } else { kv };
                    for r in 0..rows {
                        let (cand, p) = row_pos(r, compact);
                        let key = |j: usize| -> (&[f32], &[f32]) {
                            let at = if window {
                                (cand * nn + j) * 2 * gw
                            } else {
                                kv_at(l, cand, j) + 2 * g * gw
                            };
                            (&kv_ref[at..at + gw], &kv_ref[at + gw..at + 2 * gw])
                        };
                        let q = &qs[r * gw..(r + 1) * gw];
                        attend_one(
                            q,
                            gw / b.head_dim,
                            b.head_dim,
                            p + 1,
                            key,
                            &mut ctx[r * gw..(r + 1) * gw],
                        );
                    }
                    let then = if (g + 1) * gw < inner {
                        next_block(&b.kv, 2 * (g + 1) * gw, 0..d, precision)
                    } else {
                        next_block(&b.fc1, 0, 0..d, precision)
                    };
                    let share = Part {
                        cols: 0..d,
                        ks: qc,
                        start: if g == 0 { Start::Bias(&b.out.b) } else { Start::Add },
                        act: None,
                        then,
                    };
                    linear_part(Lhs::new(ctx, rows, gw), &b.out, &share, Out::new(y, d), precision);
                }
                for r in 0..rows {
                    let (cand, p) = row_pos(r, compact);
                    let gate = &m_at(cand, p)[2 * d..3 * d];
                    for ((x, g), h) in x[r * d..(r + 1) * d].iter_mut().zip(gate).zip(&y[r * d..(r + 1) * d]) {
                        *x += g * h;
                    }
                }
                // MLP sublayer: modulate(LN x) -> mlp_norm (in fc1) -> GELU MLP, gated.
                for r in 0..rows {
                    let (cand, p) = row_pos(r, compact);
                    let mo = m_at(cand, p);
                    modulated_row(
                        &x[r * d..(r + 1) * d],
                        &mo[3 * d..4 * d],
                        &mo[4 * d..5 * d],
                        ADALN_EPS,
                        &mut y[r * d..(r + 1) * d],
                    );
                }
                layer_norm(&y[..rows * d], d, NORM_EPS as f32, &mut u[..rows * d]);
                let then = match self.blocks.get(l + 1) {
                    Some(next) => next_block(&next.kv, 0, 0..d, precision),
                    None => next_block(&self.pred_proj.fc1, 0, 0..d, precision),
                };
                gelu_mlp(u, rows, &b.fc1, &b.fc2, hidden, y, Mode::new(precision).then(then));
                for r in 0..rows {
                    let (cand, p) = row_pos(r, compact);
                    let gate = &m_at(cand, p)[5 * d..6 * d];
                    for ((x, g), h) in x[r * d..(r + 1) * d].iter_mut().zip(gate).zip(&y[r * d..(r + 1) * d]) {
                        *x += g * h;
                    }
                }
            }
            cached = t;
            // x: the last token of each candidate's window -> final norm (in fc1) -> pred_proj.
            let rows_now = if compact { c } else { rows };
            debug_assert_eq!(rows_now, c);
            layer_norm(&x[..c * d], d, NORM_EPS as f32, &mut u[..c * d]);
            let p = &self.pred_proj;
            let then = match self.blocks.first().filter(|_| len < m) {
                Some(first) => next_block(&first.kv, 0, 0..d, precision),
                None => Then::NONE,
            };
            gelu_mlp(u, c, &p.fc1, &p.fc2, hidden, y, Mode::new(precision).then(then));
            for cand in 0..c {
                out[(cand * m + len - 1) * d..(cand * m + len) * d].copy_from_slice(&y[cand * d..(cand + 1) * d]);
            }
        }
    }
}
