//! Fast-LeWM dynamics as the release builds them (docs/model.md §2.4): the weights, and the
//! action tokens -> causal prefix encoder part for a chunk of candidates; the pointwise
//! predictor over the whole call is `predictor`.
//!
//! The latent token (position 0) only ever attends to itself, so its path through the prefix
//! encoder is a per-row function of z_t; with one anchor for all candidates (CEM) it is run
//! once per call and its keys/values shared by every candidate.

use fastlewm_model::WorldModel;
use fastlewm_model::fast_lewm::FastLewmDynamics;
use gemm::Parallelism;

use crate::action::ActionWeights;
use crate::attention::{MAX_KEYS, attend_one};
use crate::bf16::Precision;
use crate::error::EngineError;
use crate::gemm::{Mode, ROW_TILE, gelu_mlp, linear, next_block};
use crate::kernel::{Lhs, Out, Then};
use crate::norm::{double_norm, layer_norm_affine};
use crate::predictor::PredictorWeights;
use crate::scratch::{Scratch, grow};
use crate::transformer::PreNormBlock;
use crate::weights::{Affine, Dense};

/// Epsilon of the prefix encoder's affine LayerNorms (the model's constant).
const PREFIX_EPS: f64 = fastlewm_model::NORM_EPS;
/// Epsilon of the parameter-free norm in front of each prefix branch.
const PLAIN_EPS: f32 = fastlewm_model::ADALN_EPS as f32;

pub struct FastLewmWeights {
    /// The latent token's MLP (GELU), absent in the no-state-token ablation.
    pub latent: Option<(Dense, Dense)>,
    pub action: ActionWeights,
    /// Sinusoidal positions 0..=MAX_KEYS, `[MAX_KEYS + 1, D]`, as burn computes them.
    pub positions: Vec<f32>,
    pub prefix: Vec<PreNormBlock>,
    /// The last prefix layer's qkv split into its queries and keys/values: under the planner's
    /// terminal cost only the wanted prefixes need a query there.
    last_qkv_split: Option<Box<(Dense, Dense)>>,
    /// The transformer's final norm, then the encoder's output norm.
    pub prefix_norm: Affine,
    pub out_norm: Affine,
    pub predictor: PredictorWeights,
    pub d: usize,
    /// Widest hidden layer of any MLP here (sizes the scratch).
    widest: usize,
}

/// burn's `sinusoidal_positions`: even channels sin(pos / 10000^(2i/d)), odd cos, in f64.
fn sinusoidal(n: usize, d: usize) -> Vec<f32> {
    let mut t = vec![0f32; n * d];
    for pos in 0..n {
        for i in 0..d / 2 {
            let angle = pos as f64 / 10000f64.powf(2.0 * i as f64 / d as f64);
            t[pos * d + 2 * i] = angle.sin() as f32;
            t[pos * d + 2 * i + 1] = angle.cos() as f32;
        }
    }
    t
}

impl FastLewmWeights {
    pub fn new(model: &WorldModel, m: &FastLewmDynamics) -> Result<Self, EngineError> {
        let c = model.config();
        let d = c.latent_dim;
        let pe = &m.prefix_encoder;
        let latent = match &pe.latent {
            Some(l) => Some((
                Dense::from_linear("prefix.latent.fc1", &l.fc1)?,
                Dense::from_linear("prefix.latent.fc2", &l.fc2)?,
            )),
            None => None,
        };
        let prefix: Vec<PreNormBlock> = pe
            .blocks
            .iter()
            .enumerate()
            .map(|(i, b)| {
                PreNormBlock::from_prefix_block(&format!("prefix.blocks.{i}"), b, c.fast.prefix_heads, PREFIX_EPS)
            })
            .collect::<Result<_, _>>()?;
        let predictor = PredictorWeights::new(m)?;
        let widest = prefix
            .iter()
            .map(|b: &PreNormBlock| b.fc1.d_out)
            .chain(latent.iter().map(|(fc1, _)| fc1.d_out))
            .chain([predictor.widest()])
            .max()
            .unwrap_or(0);
        let last_qkv_split = prefix.last().map(|b| {
            let inner = b.inner();
            Box::new((
                b.qkv.columns(&(0..inner).collect::<Vec<_>>()),
                b.qkv.columns(&(inner..3 * inner).collect::<Vec<_>>()),
            ))
        });
        Ok(Self {
            widest,
            last_qkv_split,
            latent,
            action: ActionWeights::new("prefix.tokens", &pe.tokens)?,
            positions: sinusoidal(MAX_KEYS + 1, d),
            prefix,
            prefix_norm: Affine::from_layer_norm("prefix.norm", &pe.norm, PREFIX_EPS)?,
            out_norm: Affine::from_layer_norm("prefix.out_norm", &pe.out_norm, PREFIX_EPS)?,
            predictor,
            d,
        })
    }

    /// Scratch length for hidden activations of `rows` rows (whole rows or one row tile).
    fn hidden_len(&self, rows: usize) -> usize {
        (rows * self.action.first.d_out).max(ROW_TILE * self.widest)
    }

    fn pos(&self, p: usize) -> &[f32] {
        &self.positions[p * self.d..(p + 1) * self.d]
    }

    /// Width of one latent-token key/value record: every layer's `[k | v]`.
    pub fn state_kv_len(&self) -> usize {
        self.prefix.iter().map(|b| 2 * b.inner()).sum()
    }

    /// Keys/values of the latent token at every prefix layer for `n` anchors `z` (`[n, D]`),
    /// into `kv` (`[n, state_kv_len]`). Position 0 sees only itself, so its attention output is
    /// its own value row.
    pub fn state_kv(&self, z: &[f32], n: usize, s: &mut Scratch, kv: &mut [f32], p: Precision) {
        let Some((fc1, fc2)) = &self.latent else {
            return;
        };
        let d = self.d;
        let hid = grow(&mut s.e, self.hidden_len(n).max(n * fc1.d_out));
        let x = grow(&mut s.a, n * d);
        let mode = Mode::new(p);
        gelu_mlp(&z[..n * d], n, fc1, fc2, hid, x, mode);
        for row in x.chunks_exact_mut(d) {
            row.iter_mut().zip(self.pos(0)).for_each(|(v, p)| *v += p);
        }
        let width = self.state_kv_len();
        let mut off = 0;
        for (l, b) in self.prefix.iter().enumerate() {
            let inner = b.inner();
            let normed = grow(&mut s.b, n * d);
            double_norm(x, d, PLAIN_EPS, b.eps, normed);
            let qkv = grow(&mut s.c, n * 3 * inner);
            linear(
                Lhs::new(normed, n, d),
                &b.qkv,
                Out::new(qkv, 3 * inner),
                mode,
                Parallelism::None,
            );
            for r in 0..n {
                kv[r * width + off..r * width + off + 2 * inner]
                    .copy_from_slice(&qkv[r * 3 * inner + inner..(r + 1) * 3 * inner]);
            }
            off += 2 * inner;
            if l + 1 == self.prefix.len() {
                break;
            }
            // Attention over the one key: the context is v itself.
            let ctx = grow(&mut s.d, n * inner);
            for r in 0..n {
                ctx[r * inner..(r + 1) * inner].copy_from_slice(&qkv[r * 3 * inner + 2 * inner..(r + 1) * 3 * inner]);
            }
            let h = grow(&mut s.f, n * d);
            linear(Lhs::new(ctx, n, inner), &b.out, Out::new(h, d), mode, Parallelism::None);
            x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
            double_norm(x, d, PLAIN_EPS, b.eps, normed);
            gelu_mlp(normed, n, &b.fc1, &b.fc2, hid, h, mode);
            x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
        }
    }

    /// The prefix encoder for `c` candidates, to the prefix tokens the predictor reads:
    /// `state_kv` holds the latent token's keys/values for one anchor per candidate or one
    /// shared row (from [`Self::state_kv`]; empty without a latent token); `blocks`
    /// `[c, h, block_dim]`. Writes `prefixes` `[c, outputs.len(), D]`: the prefix tokens
    /// `outputs` (ascending, below `h`; `0..h` for all of them), which
    /// [`crate::predictor::run`] turns into latents.
    #[allow(clippy::too_many_arguments)]
    pub fn prefix_chunk(
        &self,
        state_kv: &[f32],
        shared: bool,
        blocks: &[f32],
        c: usize,
        h: usize,
        outputs: &[usize],
        prefixes: &mut [f32],
        s: &mut Scratch,
        p: Precision,
    ) {
        let d = self.d;
        let rows = c * h;
        let has_state = self.latent.is_some();
        let offset = usize::from(has_state);
        assert!(h + offset <= MAX_KEYS, "horizon {h} too long");

        // Action tokens + positions: 1..=h after the latent token, 0..h without it.
        let x = grow(&mut s.a, rows * d);
        let hidden = grow(&mut s.e, self.hidden_len(rows));
        self.action.embed(blocks, rows, hidden, x, p);
        for (i, row) in x.chunks_exact_mut(d).enumerate() {
            let p = i % h + offset;
            row.iter_mut().zip(self.pos(p)).for_each(|(v, q)| *v += q);
        }

        // Causal prefix encoder over the action tokens, the latent token's keys in front. Its
        // last layer feeds only the prefix norm, so past its keys/values it runs on the wanted
        // prefixes alone (the planner's terminal cost: one token in five).
        let w = outputs.len();
        let all: [usize; MAX_KEYS] = std::array::from_fn(|i| i);
        let width = self.state_kv_len();
        let mut off = 0;
        let mut rows = c * h;
        for (l, b) in self.prefix.iter().enumerate() {
            let last = l + 1 == self.prefix.len();
            let queries: &[usize] = if last { outputs } else { &all[..h] };
            let inner = b.inner();
            let normed = grow(&mut s.b, rows * d);
            double_norm(x, d, PLAIN_EPS, b.eps, normed);
            let qkv = grow(&mut s.c, rows * 3 * inner);
            match self.last_qkv_split.as_deref() {
                Some((q, kv)) if last && w < h => {
                    // Keys/values of every token; queries of the wanted prefixes alone.
                    let mode = Mode::new(p).then(next_block(q, 0, 0..d, p));
                    let out = Out::new(&mut qkv[inner..], 3 * inner);
                    linear(Lhs::new(normed, rows, d), kv, out, mode, Parallelism::None);
                    let mode = Mode::new(p).then(next_block(&b.out, 0, 0..inner, p));
                    for &j in outputs {
                        let y = Out::new(&mut qkv[j * 3 * inner..], h * 3 * inner);
                        linear(Lhs::new(&normed[j * d..], c, h * d), q, y, mode, Parallelism::None);
                    }
                }
                _ => {
                    let mode = Mode::new(p).then(next_block(&b.out, 0, 0..inner, p));
                    let out = Out::new(qkv, 3 * inner);
                    linear(Lhs::new(normed, rows, d), &b.qkv, out, mode, Parallelism::None)
                }
            }
            let ctx = grow(&mut s.d, rows * inner);
            for cand in 0..c {
                let st = if has_state {
                    let r = if shared { 0 } else { cand };
                    &state_kv[r * width + off..r * width + off + 2 * inner]
                } else {
                    &[][..]
                };
                let toks = &qkv[cand * h * 3 * inner..(cand + 1) * h * 3 * inner];
                for (jj, &j) in queries.iter().enumerate() {
                    let key = |k: usize| -> (&[f32], &[f32]) {
                        if k < offset {
                            (&st[..inner], &st[inner..])
                        } else {
                            let t = &toks[(k - offset) * 3 * inner..(k - offset + 1) * 3 * inner];
                            (&t[inner..2 * inner], &t[2 * inner..])
                        }
                    };
                    let q = &toks[j * 3 * inner..j * 3 * inner + inner];
                    let r = cand * queries.len() + jj;
                    attend_one(
                        q,
                        b.heads,
                        b.head_dim,
                        j + 1 + offset,
                        key,
                        &mut ctx[r * inner..(r + 1) * inner],
                    );
                }
            }
            off += 2 * inner;
            if last && w < h {
                // The wanted rows of the residual stream, packed to the front (ascending
                // outputs: every row moves to an index at or below its own, after the rows
                // before it).
                for cand in 0..c {
                    for (j, &o) in outputs.iter().enumerate() {
                        let (from, to) = ((cand * h + o) * d, (cand * w + j) * d);
                        x.copy_within(from..from + d, to);
                    }
                }
                rows = c * w;
            }
            let x = &mut x[..rows * d];
            let normed = &mut normed[..rows * d];
            let hbuf = grow(&mut s.f, rows * d);
            let mode = Mode::new(p).then(next_block(&b.fc1, 0, 0..d, p));
            linear(
                Lhs::new(ctx, rows, inner),
                &b.out,
                Out::new(hbuf, d),
                mode,
                Parallelism::None,
            );
            x.iter_mut().zip(hbuf.iter()).for_each(|(x, h)| *x += h);
            double_norm(x, d, PLAIN_EPS, b.eps, normed);
            // The next layer's first product (its keys/values when its queries are split off).
            let then = match (self.prefix.get(l + 1), self.last_qkv_split.as_deref()) {
                (Some(_), Some((_, kv))) if l + 2 == self.prefix.len() && w < h => next_block(kv, 0, 0..d, p),
                (Some(next), _) => next_block(&next.qkv, 0, 0..d, p),
                (None, _) => Then::NONE,
            };
            gelu_mlp(normed, rows, &b.fc1, &b.fc2, hidden, hbuf, Mode::new(p).then(then));
            x.iter_mut().zip(hbuf.iter()).for_each(|(x, h)| *x += h);
        }
        // The final norm, then the output norm.
        let normed = grow(&mut s.b, rows * d);
        let (pn, on) = (&self.prefix_norm, &self.out_norm);
        layer_norm_affine(&x[..rows * d], d, &pn.gamma, &pn.beta, pn.eps, normed);
        layer_norm_affine(normed, d, &on.gamma, &on.beta, on.eps, &mut prefixes[..rows * d]);
    }
}
