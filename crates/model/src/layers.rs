//! Small building blocks shared by the encoder and both dynamics modules: multi-head attention
//! (optionally causal, with attention dropout), the GELU MLP, the pre-norm transformer block,
//! parameter-free LayerNorm, AdaLN modulation and sinusoidal positions.

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, Initializer, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{Distribution, TensorData};

/// A linear layer whose weight and bias start at zero (AdaLN-zero modulation heads).
pub fn zero_linear(d_input: usize, d_output: usize, device: &Device) -> Linear {
    LinearConfig::new(d_input, d_output)
        .with_initializer(Initializer::Zeros)
        .init(device)
}

/// A learned tensor parameter drawn from N(0, 0.02^2) (position embeddings, CLS token).
pub fn learned<const D: usize>(shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::random(shape, Distribution::Normal(0.0, 0.02), device))
}

/// LayerNorm over the last dim without affine parameters (the AdaLN blocks' norm).
pub fn layer_norm_plain<const D: usize>(x: Tensor<D>, eps: f64) -> Tensor<D> {
    let (var, mean) = x.clone().var_mean_bias(D - 1);
    (x - mean) / (var + eps).sqrt()
}

/// `x * (1 + scale) + shift`, the DiT modulation.
pub fn modulate<const D: usize>(x: Tensor<D>, shift: Tensor<D>, scale: Tensor<D>) -> Tensor<D> {
    x * (scale + 1.0) + shift
}

/// Fixed sinusoidal position encodings (base 10000) for positions `0..n`, shape [n, dim]:
/// even channels sin(pos / 10000^(2i/dim)), odd channels cos of the same angle.
pub fn sinusoidal_positions(n: usize, dim: usize, device: &Device) -> Tensor<2> {
    let mut table = vec![0f32; n * dim];
    for pos in 0..n {
        for i in 0..dim / 2 {
            let angle = pos as f64 / 10000f64.powf(2.0 * i as f64 / dim as f64);
            table[pos * dim + 2 * i] = angle.sin() as f32;
            table[pos * dim + 2 * i + 1] = angle.cos() as f32;
        }
    }
    Tensor::from_data(TensorData::new(table, [n, dim]), device)
}

/// Sizes of one multi-head attention.
#[derive(Clone, Copy, Debug)]
pub struct AttentionShape {
    pub width: usize,
    pub heads: usize,
    pub head_dim: usize,
    pub qkv_bias: bool,
    pub causal: bool,
    pub dropout: f64,
}

/// Multi-head self-attention: qkv projection, scaled dot product (causal or not), attention
/// dropout, output projection. The output dropout belongs to the caller's residual branch.
#[derive(Module, Debug)]
pub struct SelfAttention {
    pub qkv: Linear,
    pub out: Linear,
    attn_dropout: Dropout,
    heads: usize,
    head_dim: usize,
    causal: bool,
}

impl SelfAttention {
    pub fn new(s: AttentionShape, device: &Device) -> Self {
        let inner = s.heads * s.head_dim;
        Self {
            qkv: LinearConfig::new(s.width, 3 * inner).with_bias(s.qkv_bias).init(device),
            out: LinearConfig::new(inner, s.width).init(device),
            attn_dropout: DropoutConfig::new(s.dropout).init(),
            heads: s.heads,
            head_dim: s.head_dim,
            causal: s.causal,
        }
    }

    /// x [B, T, width] -> [B, T, width]; with `causal`, token i attends to tokens 0..=i only.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, _] = x.dims();
        let (h, hd) = (self.heads, self.head_dim);
        let mut qkv = self
            .qkv
            .forward(x)
            .chunk(3, 2)
            .into_iter()
            .map(|p| p.reshape([b, t, h, hd]).swap_dims(1, 2));
        let (q, k, v) = (qkv.next().unwrap(), qkv.next().unwrap(), qkv.next().unwrap());
        let dropout_active =
            self.attn_dropout.prob > 0.0 && self.attn_dropout.training.is_enabled() && q.device().is_autodiff();
        let context = if dropout_active {
            // The fused kernel has no dropout; spell attention out when it must drop weights.
            let scores = q.matmul(k.swap_dims(2, 3)) * (1.0 / (hd as f64).sqrt());
            let scores = if self.causal {
                // `tril_mask` is true strictly above the diagonal: the future to hide.
                let mask = Tensor::<2, Bool>::tril_mask([t, t], 0, &scores.device());
                scores.mask_fill(mask.unsqueeze::<4>().expand([b, h, t, t]), f32::NEG_INFINITY)
            } else {
                scores
            };
            self.attn_dropout.forward(softmax(scores, 3)).matmul(v)
        } else {
            let options = AttentionModuleOptions {
                scale: None,
                softcap: None,
                is_causal: self.causal,
            };
            attention(q, k, v, None, None, options)
        };
        self.out.forward(context.swap_dims(1, 2).reshape([b, t, h * hd]))
    }

    /// [`Self::forward`] at the query positions `at` only (ascending; `idx` the same as a
    /// tensor): `[B, at.len(), width]`. Keys and values come from every token; under `causal`
    /// query `at[i]` sees tokens `0..=at[i]`. No attention dropout (inference only).
    pub fn forward_at(&self, x: Tensor<3>, at: &[usize], idx: Tensor<1, Int>) -> Tensor<3> {
        let [b, t, _] = x.dims();
        let (h, hd, w) = (self.heads, self.head_dim, at.len());
        let mut qkv = self.qkv.forward(x).chunk(3, 2).into_iter();
        let q = qkv
            .next()
            .unwrap()
            .select(1, idx)
            .reshape([b, w, h, hd])
            .swap_dims(1, 2);
        let (k, v) = (qkv.next().unwrap(), qkv.next().unwrap());
        let (k, v) = (
            k.reshape([b, t, h, hd]).swap_dims(1, 2),
            v.reshape([b, t, h, hd]).swap_dims(1, 2),
        );
        let scores = q.matmul(k.swap_dims(2, 3)) * (1.0 / (hd as f64).sqrt());
        let scores = if self.causal {
            // True where key j lies after query position at[i]: the future to hide.
            let hide: Vec<bool> = at.iter().flat_map(|&p| (0..t).map(move |j| j > p)).collect();
            let mask = Tensor::<2, Bool>::from_data(TensorData::new(hide, [w, t]), &scores.device());
            scores.mask_fill(mask.unsqueeze::<4>().expand([b, h, w, t]), f32::NEG_INFINITY)
        } else {
            scores
        };
        let context = softmax(scores, 3).matmul(v);
        self.out.forward(context.swap_dims(1, 2).reshape([b, w, h * hd]))
    }
}

/// Linear -> GELU (exact) -> dropout -> Linear -> dropout.
#[derive(Module, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
    dropout: Dropout,
}

impl Mlp {
    pub fn new(width: usize, hidden: usize, dropout: f64, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(width, hidden).init(device),
            fc2: LinearConfig::new(hidden, width).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let h = self.dropout.forward(gelu(self.fc1.forward(x)));
        self.dropout.forward(self.fc2.forward(h))
    }
}

/// Pre-norm transformer block: `x += drop(Attn(LN(x)))`, `x += MLP(LN(x))` (ViT and the
/// Fast-LeWM action-prefix encoder).
#[derive(Module, Debug)]
pub struct TransformerBlock {
    pub norm1: LayerNorm,
    pub attn: SelfAttention,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
    dropout: Dropout,
}

impl TransformerBlock {
    pub fn new(attn: AttentionShape, mlp_dim: usize, eps: f64, device: &Device) -> Self {
        Self {
            norm1: LayerNormConfig::new(attn.width).with_epsilon(eps).init(device),
            attn: SelfAttention::new(attn, device),
            norm2: LayerNormConfig::new(attn.width).with_epsilon(eps).init(device),
            mlp: Mlp::new(attn.width, mlp_dim, attn.dropout, device),
            dropout: DropoutConfig::new(attn.dropout).init(),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.dropout.forward(self.attn.forward(self.norm1.forward(x)));
        x.clone() + self.mlp.forward(self.norm2.forward(x))
    }

    /// The block's output at positions `at` only (see [`SelfAttention::forward_at`]):
    /// `[B, at.len(), width]`; inference only.
    pub fn forward_at(&self, x: Tensor<3>, at: &[usize], idx: Tensor<1, Int>) -> Tensor<3> {
        let attn = self.attn.forward_at(self.norm1.forward(x.clone()), at, idx.clone());
        let x = x.select(1, idx) + attn;
        x.clone() + self.mlp.forward(self.norm2.forward(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_layer_norm_standardises_rows() {
        let dev = Device::flex();
        let x = Tensor::<2>::from_floats([[1.0, 2.0, 3.0, 6.0]], &dev);
        let y: Vec<f32> = layer_norm_plain(x, 1e-6).into_data().try_into_vec::<f32>().unwrap();
        let mean = y.iter().sum::<f32>() / 4.0;
        let var = y.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-4, "{y:?}");
    }

    #[test]
    fn sinusoidal_table_matches_formula() {
        let dev = Device::flex();
        let t: Vec<f32> = sinusoidal_positions(3, 4, &dev)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        // pos 2: channels (sin 2, cos 2, sin 2/100, cos 2/100)
        let want = [2f64.sin(), 2f64.cos(), 0.02f64.sin(), 0.02f64.cos()];
        for (got, want) in t[8..].iter().zip(want) {
            assert!((*got as f64 - want).abs() < 1e-6);
        }
        assert_eq!(t[0..4], [0.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn manual_and_fused_attention_agree() {
        // With dropout disabled both paths must give the same causal attention.
        let dev = Device::flex().autodiff();
        dev.seed(3);
        let shape = AttentionShape {
            width: 8,
            heads: 2,
            head_dim: 4,
            qkv_bias: true,
            causal: true,
            dropout: 0.0,
        };
        let mut attn = SelfAttention::new(shape, &dev);
        let x = Tensor::<3>::random([2, 5, 8], Distribution::Normal(0.0, 1.0), &dev);
        let fused = attn.forward(x.clone());
        attn.attn_dropout = DropoutConfig::new(1e-9).init();
        let manual = attn.forward(x);
        let diff = (fused - manual).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-5, "diff {diff}");
    }
}
