//! Action-block embedding (docs/model.md §2.2): one token per block of `frameskip` primitive actions,
//! Linear(5A -> 10) -> Linear(10 -> 768) -> SiLU -> Linear(768 -> D). The first two linears have
//! no activation between them (LeWM's per-token conv followed by its MLP). Fast-LeWM embeds its
//! action tokens with the same structure: the paper only says "embed each block to 192".

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::config::ActionEmbedderConfig;

#[derive(Module, Debug)]
pub struct ActionEmbedder {
    pub bottleneck: Linear,
    pub fc1: Linear,
    pub fc2: Linear,
}

impl ActionEmbedder {
    pub fn new(c: &ActionEmbedderConfig, block_dim: usize, latent_dim: usize, device: &Device) -> Self {
        Self {
            bottleneck: LinearConfig::new(block_dim, c.bottleneck).init(device),
            fc1: LinearConfig::new(c.bottleneck, c.hidden).init(device),
            fc2: LinearConfig::new(c.hidden, latent_dim).init(device),
        }
    }

    /// Action blocks [B, T, 5A] (z-scored) -> action tokens [B, T, D].
    pub fn forward(&self, blocks: Tensor<3>) -> Tensor<3> {
        self.fc2
            .forward(silu(self.fc1.forward(self.bottleneck.forward(blocks))))
    }
}
