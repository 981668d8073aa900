//! The image encoder (ViT + projector) of docs/model.md §2.1: uint8 frames -> ImageNet normalisation ->
//! patch rows -> pre-norm blocks -> CLS token -> final LayerNorm (folded into the projector's
//! first linear) -> projector with its eval BatchNorm folded in. Runs once or twice per plan:
//! each thread takes a share of the token rows through every block, attention by GEMM per head.

use fastlewm_model::WorldModel;
use fastlewm_model::encoder::{IMAGENET_MEAN, IMAGENET_STD};

use std::ops::Range;

use gemm::Parallelism;
use rayon::prelude::*;

use crate::attention::attend_all;
use crate::error::EngineError;
use crate::gemm::{Mode, all_threads, gelu_mlp, linear, tiles_of};
use crate::kernel::{Lhs, Out};
use crate::norm::layer_norm;
use crate::schedule::split_rows;
use crate::scratch::{Scratch, ScratchPool, grow};
use crate::transformer::PreNormBlock;
use crate::weights::{Affine, Dense, ProjectorWeights, param};

pub struct VitWeights {
    pub patch_embed: Dense,
    /// CLS token + its position, `[width]`.
    pub cls: Vec<f32>,
    /// Positions of the patches, `[patches, width]`.
    pub pos: Vec<f32>,
    pub blocks: Vec<PreNormBlock>,
    pub eps: f32,
    /// Final LayerNorm affine folded into `projector.fc1`.
    pub projector: ProjectorWeights,
    pub image_size: usize,
    pub patch_size: usize,
    pub width: usize,
}

impl VitWeights {
    pub fn new(model: &WorldModel) -> Result<Self, EngineError> {
        let c = &model.config().encoder;
        let e = &model.encoder;
        let width = c.width;
        let cls = param("encoder.cls_token", &e.cls_token)?;
        let pos_all = param("encoder.pos_embed", &e.pos_embed)?;
        let cls = cls.iter().zip(&pos_all[..width]).map(|(a, b)| a + b).collect();
        let blocks = e
            .blocks
            .iter()
            .enumerate()
            .map(|(i, b)| PreNormBlock::new(&format!("encoder.blocks.{i}"), b, c.heads, c.layer_norm_eps))
            .collect::<Result<_, _>>()?;
        let norm = Affine::from_layer_norm("encoder.norm", &e.norm, c.layer_norm_eps)?;
        Ok(Self {
            patch_embed: Dense::from_linear("encoder.patch_embed", &e.patch_embed)?,
            cls,
            pos: pos_all[width..].to_vec(),
            blocks,
            eps: c.layer_norm_eps as f32,
            projector: ProjectorWeights::new("projector", &model.projector, Some(&norm))?,
            image_size: c.image_size,
            patch_size: c.patch_size,
            width,
        })
    }

    /// Normalised patch rows of one frame, each ordered (channel, row, column) like the conv
    /// kernel the patch embedding stands for.
    fn patch_rows(&self, frame: &[u8], out: &mut [f32]) {
        let (s, p) = (self.image_size, self.patch_size);
        let g = s / p;
        let row_len = 3 * p * p;
        for gy in 0..g {
            for gx in 0..g {
                let dst = &mut out[(gy * g + gx) * row_len..][..row_len];
                for ch in 0..3 {
                    for py in 0..p {
                        for px in 0..p {
                            let v = frame[((gy * p + py) * s + gx * p + px) * 3 + ch] as f32;
                            dst[(ch * p + py) * p + px] = (v / 255.0 - IMAGENET_MEAN[ch]) / IMAGENET_STD[ch];
                        }
                    }
                }
            }
        }
    }

    /// `n` frames `[n, S, S, 3]` -> latents `[n, D]`, the token rows of all frames cut into
    /// one share per pool thread. A thread runs every per-row step (LayerNorms, products,
    /// residuals) on its share, and the attention of its share's queries over all the keys of
    /// their frame, so the threads meet once per block: one parallel step runs block l's
    /// attention and MLP, then block l + 1's LayerNorm and qkv into the other of two qkv
    /// buffers (until every thread is done, others still read block l's keys from the first).
    /// Splitting each product over the threads instead left the attention, the activations
    /// and the norms on one thread and woke the other ~70 times a frame: 41 ms a paper frame.
    pub fn encode(&self, frames: &[u8], n: usize, pool: &ScratchPool) -> Vec<f32> {
        let w = self.width;
        let g = self.image_size / self.patch_size;
        let patches = g * g;
        let t = patches + 1;
        let rows = n * t;
        let frame_len = self.image_size * self.image_size * 3;
        let patch_len = 3 * self.patch_size * self.patch_size;
        let threads = rayon::current_num_threads().max(1);
        let shares: Vec<Range<usize>> = tiles_of(rows, rows.div_ceil(threads).max(1))
            .map(|(start, c)| start..start + c)
            .collect();

        let mut main = pool.take();
        let Scratch { a, b, d, f, h, .. } = &mut main;
        let x = grow(a, rows * w);
        let patch = grow(b, patches * patch_len);
        for fr in 0..n {
            self.patch_rows(&frames[fr * frame_len..(fr + 1) * frame_len], patch);
            let tokens = &mut x[fr * t * w..(fr + 1) * t * w];
            tokens[..w].copy_from_slice(&self.cls);
            linear(
                Lhs::new(patch, patches, patch_len),
                &self.patch_embed,
                Out::new(&mut tokens[w..], w),
                Mode::default(),
                all_threads(),
            );
            tokens[w..].iter_mut().zip(&self.pos).for_each(|(v, p)| *v += p);
        }
        let widest = self.blocks.iter().map(|b| 3 * b.inner()).max().unwrap_or(0);
        let (q0, q1) = (grow(d, rows * widest), grow(f, rows * widest));
        let depth = self.blocks.len();
        for l in 0..=depth {
            // Block l's qkv go to buffer l % 2; block l - 1's are read from the other.
            let (done, next) = if l % 2 == 0 { (&*q1, &mut *q0) } else { (&*q0, &mut *q1) };
            let next_width = self.blocks.get(l).map_or(0, |b| 3 * b.inner());
            let xs = split_rows(x, &shares, w);
            let qs = split_rows(next, &shares, next_width);
            let items: Vec<_> = shares.iter().cloned().zip(xs.into_iter().zip(qs)).collect();
            items.into_par_iter().for_each(|(r, (xr, qr))| {
                let mut s = pool.take();
                if let Some(prev) = l.checked_sub(1).map(|p| &self.blocks[p]) {
                    self.finish_block(prev, done, t, r.clone(), xr, &mut s);
                }
                if let Some(b) = self.blocks.get(l) {
                    let normed = grow(&mut s.c, r.len() * w);
                    layer_norm(xr, w, b.eps, normed);
                    linear(
                        Lhs::new(normed, r.len(), w),
                        &b.qkv,
                        Out::new(qr, next_width),
                        Mode::default(),
                        Parallelism::None,
                    );
                }
                pool.put(s);
            });
        }
        // CLS rows -> final LayerNorm (affine in fc1) -> projector.
        let cls = grow(b, n * w);
        for fr in 0..n {
            layer_norm(
                &x[fr * t * w..fr * t * w + w],
                w,
                self.eps,
                &mut cls[fr * w..(fr + 1) * w],
            );
        }
        let p = &self.projector;
        let hidden = grow(h, crate::gemm::ROW_TILE * p.fc1.d_out);
        let mut z = vec![0f32; n * p.fc2.d_out];
        gelu_mlp(cls, n, &p.fc1, &p.fc2, hidden, &mut z, Mode::default());
        pool.put(main);
        z
    }

    /// The rest of block `b` for the token rows `r` (of all frames, `t` tokens each), whose
    /// residual stream is `x`: attention of these queries over their frames' keys in `qkv` (every
    /// row's), the output projection, the MLP and both residual adds.
    fn finish_block(&self, b: &PreNormBlock, qkv: &[f32], t: usize, r: Range<usize>, x: &mut [f32], s: &mut Scratch) {
        let (w, inner) = (self.width, b.inner());
        let ld = 3 * inner;
        let ctx = grow(&mut s.e, r.len() * inner);
        let scores = grow(&mut s.b, t * t);
        let mut row = r.start;
        while row < r.end {
            // The queries of frame `fr` in this share.
            let fr = row / t;
            let end = r.end.min((fr + 1) * t);
            attend_all(
                &qkv[fr * t * ld..(fr + 1) * t * ld],
                t,
                row - fr * t..end - fr * t,
                b.heads,
                b.head_dim,
                scores,
                &mut ctx[(row - r.start) * inner..(end - r.start) * inner],
            );
            row = end;
        }
        let n = r.len();
        let h = grow(&mut s.g, n * w);
        linear(
            Lhs::new(ctx, n, inner),
            &b.out,
            Out::new(h, w),
            Mode::default(),
            Parallelism::None,
        );
        x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
        let normed = grow(&mut s.c, n * w);
        layer_norm(x, w, b.eps, normed);
        let hidden = grow(&mut s.h, crate::gemm::ROW_TILE * b.fc1.d_out);
        gelu_mlp(normed, n, &b.fc1, &b.fc2, hidden, h, Mode::default());
        x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
    }
}
