//! The image encoder (ViT + projector) of SPEC §2.1: uint8 frames -> ImageNet normalisation ->
//! patch rows -> pre-norm blocks -> CLS token -> final LayerNorm (folded into the projector's
//! first linear) -> projector with its eval BatchNorm folded in. Runs once or twice per plan,
//! so it favours plainness: whole-frame GEMMs over all threads, attention by GEMM per head.

use fastlewm_model::WorldModel;
use fastlewm_model::encoder::{IMAGENET_MEAN, IMAGENET_STD};

use crate::attention::attend_all;
use crate::error::EngineError;
use crate::gemm::{all_threads, gelu_mlp, linear};
use crate::norm::layer_norm;
use crate::scratch::{Scratch, grow};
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

    /// `n` frames `[n, S, S, 3]` -> latents `[n, D]`.
    pub fn encode(&self, frames: &[u8], n: usize, s: &mut Scratch) -> Vec<f32> {
        let w = self.width;
        let g = self.image_size / self.patch_size;
        let patches = g * g;
        let t = patches + 1;
        let rows = n * t;
        let frame_len = self.image_size * self.image_size * 3;
        let patch_len = 3 * self.patch_size * self.patch_size;
        let par = all_threads();

        let x = grow(&mut s.a, rows * w);
        let patch = grow(&mut s.b, patches * patch_len);
        for f in 0..n {
            self.patch_rows(&frames[f * frame_len..(f + 1) * frame_len], patch);
            let tokens = &mut x[f * t * w..(f + 1) * t * w];
            tokens[..w].copy_from_slice(&self.cls);
            linear(patch, patches, patch_len, &self.patch_embed, &mut tokens[w..], w, par);
            tokens[w..].iter_mut().zip(&self.pos).for_each(|(v, p)| *v += p);
        }
        for b in &self.blocks {
            let inner = b.inner();
            let normed = grow(&mut s.c, rows * w);
            layer_norm(x, w, b.eps, normed);
            let qkv = grow(&mut s.d, rows * 3 * inner);
            linear(normed, rows, w, &b.qkv, qkv, 3 * inner, par);
            let ctx = grow(&mut s.e, rows * inner);
            let scores = grow(&mut s.f, t * t);
            for f in 0..n {
                attend_all(
                    &qkv[f * t * 3 * inner..(f + 1) * t * 3 * inner],
                    t,
                    b.heads,
                    b.head_dim,
                    scores,
                    &mut ctx[f * t * inner..(f + 1) * t * inner],
                );
            }
            let h = grow(&mut s.g, rows * w);
            linear(ctx, rows, inner, &b.out, h, w, par);
            x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
            layer_norm(x, w, b.eps, normed);
            let hidden = grow(&mut s.h, crate::gemm::ROW_TILE * b.fc1.d_out);
            gelu_mlp(normed, rows, &b.fc1, &b.fc2, hidden, h, par);
            x.iter_mut().zip(h.iter()).for_each(|(x, h)| *x += h);
        }
        // CLS rows -> final LayerNorm (affine in fc1) -> projector.
        let cls = grow(&mut s.c, n * w);
        for f in 0..n {
            layer_norm(&x[f * t * w..f * t * w + w], w, self.eps, &mut cls[f * w..(f + 1) * w]);
        }
        let p = &self.projector;
        let hidden = grow(&mut s.h, crate::gemm::ROW_TILE * p.fc1.d_out);
        let mut z = vec![0f32; n * p.fc2.d_out];
        gelu_mlp(cls, n, &p.fc1, &p.fc2, hidden, &mut z, par);
        z
    }
}
