//! The pre-norm transformer block shared by the ViT and Fast-LeWM's action-prefix encoder,
//! `x += Attn(LN1 x)`, `x += MLP(LN2 x)`, with each LayerNorm's affine folded into the linear
//! that reads it, so the forward only standardises rows.

use burn::nn::LayerNorm;
use fastlewm_model::fast_lewm::PrefixBlock;
use fastlewm_model::layers::{Mlp, SelfAttention, TransformerBlock};

use crate::error::EngineError;
use crate::weights::{Affine, Dense};

#[derive(Clone, Debug)]
pub struct PreNormBlock {
    /// LN1's affine folded in; output [q | k | v], each `heads * head_dim`.
    pub qkv: Dense,
    pub out: Dense,
    /// LN2's affine folded in.
    pub fc1: Dense,
    pub fc2: Dense,
    pub heads: usize,
    pub head_dim: usize,
    pub eps: f32,
}

impl PreNormBlock {
    pub fn new(name: &str, b: &TransformerBlock, heads: usize, eps: f64) -> Result<Self, EngineError> {
        Self::from_parts(name, (&b.norm1, &b.attn), (&b.norm2, &b.mlp), heads, eps)
    }

    /// A Fast-LeWM prefix block: each branch's own affine LayerNorm folded into its first
    /// linear; the parameter-free norm in front of it is the caller's (`double_norm`).
    pub fn from_prefix_block(name: &str, b: &PrefixBlock, heads: usize, eps: f64) -> Result<Self, EngineError> {
        Self::from_parts(name, (&b.attn_norm, &b.attn), (&b.mlp_norm, &b.mlp), heads, eps)
    }

    fn from_parts(
        name: &str,
        (norm1, attn): (&LayerNorm, &SelfAttention),
        (norm2, mlp): (&LayerNorm, &Mlp),
        heads: usize,
        eps: f64,
    ) -> Result<Self, EngineError> {
        let norm1 = Affine::from_layer_norm(name, norm1, eps)?;
        let norm2 = Affine::from_layer_norm(name, norm2, eps)?;
        let qkv = Dense::from_linear(name, &attn.qkv)?.after_affine(&norm1);
        let inner = qkv.d_out / 3;
        Ok(Self {
            qkv,
            out: Dense::from_linear(name, &attn.out)?,
            fc1: Dense::from_linear(name, &mlp.fc1)?.after_affine(&norm2),
            fc2: Dense::from_linear(name, &mlp.fc2)?,
            heads,
            head_dim: inner / heads,
            eps: eps as f32,
        })
    }

    pub fn inner(&self) -> usize {
        self.heads * self.head_dim
    }
}
