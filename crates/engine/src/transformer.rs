//! The pre-norm transformer block shared by the ViT and Fast-LeWM's action-prefix encoder,
//! `x += Attn(LN1 x)`, `x += MLP(LN2 x)`, with each LayerNorm's affine folded into the linear
//! that reads it, so the forward only standardises rows.

use fastlewm_model::layers::TransformerBlock;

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
        let norm1 = Affine::from_layer_norm(name, &b.norm1, eps)?;
        let norm2 = Affine::from_layer_norm(name, &b.norm2, eps)?;
        let qkv = Dense::from_linear(name, &b.attn.qkv)?.after_affine(&norm1);
        let inner = qkv.d_out / 3;
        Ok(Self {
            qkv,
            out: Dense::from_linear(name, &b.attn.out)?,
            fc1: Dense::from_linear(name, &b.mlp.fc1)?.after_affine(&norm2),
            fc2: Dense::from_linear(name, &b.mlp.fc2)?,
            heads,
            head_dim: inner / heads,
            eps: eps as f32,
        })
    }

    pub fn inner(&self) -> usize {
        self.heads * self.head_dim
    }
}
