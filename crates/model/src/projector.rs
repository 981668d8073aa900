//! The projector MLP of docs/model.md §2.1, Linear -> BatchNorm1d -> GELU -> Linear. The encoder uses it
//! to map the CLS token to the latent; LeWM uses a second one (`pred_proj`) on every predicted
//! token. BatchNorm uses batch statistics over all rows in training (autodiff device and
//! training flag set) and running statistics otherwise (eps 1e-5, momentum 0.1).
//!
//! Note: burn's BatchNorm updates the running variance with the biased batch variance where
//! PyTorch uses the unbiased one; with B*T >= 512 rows the two differ by < 0.2%.

use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::gelu;

use crate::config::NORM_EPS;

/// The running statistics' momentum (PyTorch's default).
pub const MOMENTUM: f64 = 0.1;

#[derive(Module, Debug)]
pub struct Projector {
    pub fc1: Linear,
    pub norm: BatchNorm,
    pub fc2: Linear,
}

impl Projector {
    pub fn new(d_in: usize, hidden: usize, d_out: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(d_in, hidden).init(device),
            norm: BatchNormConfig::new(hidden)
                .with_epsilon(NORM_EPS)
                .with_momentum(MOMENTUM)
                .init(device),
            fc2: LinearConfig::new(hidden, d_out).init(device),
        }
    }

    /// rows [N, d_in] -> [N, d_out]; batch statistics are taken over all N rows.
    pub fn forward(&self, rows: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(gelu(self.norm.forward(self.fc1.forward(rows))))
    }

    /// [B, T, d_in] -> [B, T, d_out], flattening B*T into the BatchNorm's rows.
    pub fn forward_tokens(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let y = self.forward(x.reshape([b * t, d]));
        let d_out = y.dims()[1];
        y.reshape([b, t, d_out])
    }
}
