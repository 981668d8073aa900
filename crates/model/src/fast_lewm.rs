//! Fast-LeWM dynamics as the authors' release builds them (docs/model.md §2.4): an action-prefix
//! encoder turns (z_t, a_1..a_H) into prefix tokens p_1..p_H (p_k sees z_t and a_1..a_k only),
//! and a pointwise predictor maps each (z_t, p_k) to the latent after k blocks, every k at once
//! and independently of the others (no attention across prefixes). LeWM's `pred_proj` follows.
//!
//! Where the release and the paper's text differ, the release is followed: the prefix encoder's
//! first token is a latent token made from z_t by its own MLP; each prefix block normalises twice
//! before each branch (a parameter-free LayerNorm, then the branch's own affine one); the
//! predictor first fuses `[z, p, z * p]` into z through a zero-initialised residual MLP, and its
//! blocks replace attention by a value-only projection. Dropout acts in the predictor only (the
//! release builds the prefix encoder with dropout 0).

use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, silu};

use crate::action::ActionEmbedder;
use crate::config::{ADALN_EPS, ActionEmbedderConfig, ModelConfig, NORM_EPS, Variant};
use crate::layers::{
    AttentionShape, Mlp, SelfAttention, layer_norm_plain, modulate, sinusoidal_positions, zero_linear,
};
use crate::projector::Projector;

/// The latent token: Linear(D, hidden) -> GELU -> Linear(hidden, D) of z_t (the release's
/// `latent_proj`).
#[derive(Module, Debug)]
pub struct LatentToken {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl LatentToken {
    pub fn new(d: usize, hidden: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(d, hidden).init(device),
            fc2: LinearConfig::new(hidden, d).init(device),
        }
    }

    pub fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(gelu(self.fc1.forward(z)))
    }
}

/// One causal block of the prefix encoder: `x += Attn(LN_a(LN(x)))`, `x += MLP(LN_m(LN(x)))`,
/// LN parameter-free (eps 1e-6), LN_a / LN_m affine (eps 1e-5), qkv without bias.
#[derive(Module, Debug)]
pub struct PrefixBlock {
    pub attn_norm: LayerNorm,
    pub attn: SelfAttention,
    pub mlp_norm: LayerNorm,
    pub mlp: Mlp,
}

impl PrefixBlock {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let (d, f) = (c.latent_dim, &c.fast);
        let shape = AttentionShape {
            width: d,
            heads: f.prefix_heads,
            head_dim: f.prefix_head_dim,
            qkv_bias: false,
            causal: true,
            dropout: 0.0,
        };
        Self {
            attn_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            attn: SelfAttention::new(shape, device),
            mlp_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            mlp: Mlp::new(d, f.prefix_mlp_dim, 0.0, device),
        }
    }

    fn attn_input(&self, x: Tensor<3>) -> Tensor<3> {
        self.attn_norm.forward(layer_norm_plain(x, ADALN_EPS))
    }

    fn mlp_branch(&self, x: Tensor<3>) -> Tensor<3> {
        x.clone() + self.mlp.forward(self.mlp_norm.forward(layer_norm_plain(x, ADALN_EPS)))
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.attn.forward(self.attn_input(x));
        self.mlp_branch(x)
    }

    /// The block's output at positions `at` only (ascending; `idx` the same as a tensor), keys
    /// and values from every token: `[B, at.len(), D]`; inference only.
    pub fn forward_at(&self, x: Tensor<3>, at: &[usize], idx: Tensor<1, Int>) -> Tensor<3> {
        let attn = self.attn.forward_at(self.attn_input(x.clone()), at, idx.clone());
        self.mlp_branch(x.select(1, idx) + attn)
    }
}

/// The action-prefix encoder: action tokens (and the latent token in front), sinusoidal
/// positions, the causal blocks, a final norm, the latent position dropped, an output norm.
#[derive(Module, Debug)]
pub struct PrefixEncoder {
    pub tokens: ActionEmbedder,
    /// Absent in the no-state-token ablation (the release's `use_latent_condition: false`).
    pub latent: Option<LatentToken>,
    pub blocks: Vec<PrefixBlock>,
    pub norm: LayerNorm,
    pub out_norm: LayerNorm,
}

impl PrefixEncoder {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let (d, f) = (c.latent_dim, &c.fast);
        let tokens = ActionEmbedderConfig {
            bottleneck: f.token_dim,
            hidden: f.token_hidden,
        };
        Self {
            tokens: ActionEmbedder::new(&tokens, c.action_block_dim(), d, device),
            latent: (c.variant != Variant::NoStateToken).then(|| LatentToken::new(d, f.latent_hidden, device)),
            blocks: (0..f.prefix_depth).map(|_| PrefixBlock::new(c, device)).collect(),
            norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            out_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
        }
    }

    /// Prefix tokens `[B, H, D]` of z_t `[B, D]` and action blocks `[B, H, 5A]`, or with
    /// `outputs` (ascending, below H) those prefixes alone. Positions count from 0 over the
    /// sequence the blocks see: the latent token is 0 and the actions 1..=H, or the actions
    /// 0..H without it. Only the norms read the last block, so with `outputs` that block runs on
    /// the wanted tokens alone past its keys/values.
    pub fn forward(&self, z_t: Tensor<2>, action_blocks: Tensor<3>, outputs: Option<&[usize]>) -> Tensor<3> {
        let device = z_t.device();
        let actions = self.tokens.forward(action_blocks);
        let [b, h, d] = actions.dims();
        let (tokens, offset) = match &self.latent {
            Some(latent) => (Tensor::cat(vec![latent.forward(z_t).reshape([b, 1, d]), actions], 1), 1),
            None => (actions, 0),
        };
        let n = h + offset;
        let mut x = tokens + sinusoidal_positions(n, d, &device).reshape([1, n, d]);
        let wanted: Vec<usize> = match outputs {
            Some(o) => o.iter().map(|k| k + offset).collect(),
            None => (offset..n).collect(),
        };
        let idx = Tensor::<1, Int>::from_data(
            burn::tensor::TensorData::new(wanted.iter().map(|&p| p as i64).collect::<Vec<_>>(), [wanted.len()]),
            &device,
        );
        x = match self.blocks.split_last() {
            Some((last, rest)) => {
                for block in rest {
                    x = block.forward(x);
                }
                if outputs.is_some() {
                    last.forward_at(x, &wanted, idx)
                } else {
                    last.forward(x).select(1, idx)
                }
            }
            None => x.select(1, idx),
        };
        self.out_norm.forward(self.norm.forward(x))
    }
}

/// One pointwise block with AdaLN-zero conditioning on the prefix c:
/// `x += gate_v * Out(V(LN_v(modulate(LN(x)))))`, `x += gate_m * MLP(LN_m(modulate(LN(x))))`,
/// the six shift/scale/gate vectors from Linear(SiLU(c)) (zero-initialised).
#[derive(Module, Debug)]
pub struct PointwiseBlock {
    pub modulation: Linear,
    pub value_norm: LayerNorm,
    pub to_v: Linear,
    pub to_out: Linear,
    pub mlp_norm: LayerNorm,
    pub mlp: Mlp,
    dropout: Dropout,
}

impl PointwiseBlock {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let (d, f) = (c.latent_dim, &c.fast);
        Self {
            modulation: zero_linear(d, 6 * d, device),
            value_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            to_v: LinearConfig::new(d, f.value_inner()).with_bias(false).init(device),
            to_out: LinearConfig::new(f.value_inner(), d).init(device),
            mlp_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            mlp: Mlp::new(d, f.predictor_mlp_dim, c.dropout, device),
            dropout: DropoutConfig::new(c.dropout).init(),
        }
    }

    /// x, c `[B, P, D]` -> `[B, P, D]`; every row on its own.
    pub fn forward(&self, x: Tensor<3>, c: Tensor<3>) -> Tensor<3> {
        let m: Vec<Tensor<3>> = self.modulation.forward(silu(c)).chunk(6, 2);
        let [shift_v, scale_v, gate_v, shift_m, scale_m, gate_m]: [Tensor<3>; 6] =
            m.try_into().expect("six modulation chunks");
        let h = modulate(layer_norm_plain(x.clone(), ADALN_EPS), shift_v, scale_v);
        let v = self
            .dropout
            .forward(self.to_out.forward(self.to_v.forward(self.value_norm.forward(h))));
        let x = x + gate_v * v;
        let h = modulate(layer_norm_plain(x.clone(), ADALN_EPS), shift_m, scale_m);
        x + gate_m * self.mlp.forward(self.mlp_norm.forward(h))
    }
}

/// The pointwise predictor: z_t for every prefix, fused with it by a residual MLP over
/// `LN([z, p, z * p])` (its last linear zero-initialised), then the blocks and a final norm.
#[derive(Module, Debug)]
pub struct PointwisePredictor {
    pub fusion_norm: LayerNorm,
    pub fusion_fc1: Linear,
    pub fusion_fc2: Linear,
    pub blocks: Vec<PointwiseBlock>,
    pub norm: LayerNorm,
}

impl PointwisePredictor {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let (d, f) = (c.latent_dim, &c.fast);
        Self {
            fusion_norm: LayerNormConfig::new(3 * d).with_epsilon(NORM_EPS).init(device),
            fusion_fc1: LinearConfig::new(3 * d, f.fusion_hidden).init(device),
            fusion_fc2: zero_linear(f.fusion_hidden, d, device),
            blocks: (0..f.predictor_depth).map(|_| PointwiseBlock::new(c, device)).collect(),
            norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
        }
    }

    /// z_t `[B, D]`, prefixes `[B, P, D]` -> `[B, P, D]` (before `pred_proj`).
    pub fn forward(&self, z_t: Tensor<2>, prefixes: Tensor<3>) -> Tensor<3> {
        let [b, p, d] = prefixes.dims();
        let z = z_t.reshape([b, 1, d]).expand([b, p, d]);
        let fused = Tensor::cat(vec![z.clone(), prefixes.clone(), z.clone() * prefixes.clone()], 2);
        let mut x = z + self
            .fusion_fc2
            .forward(gelu(self.fusion_fc1.forward(self.fusion_norm.forward(fused))));
        for block in &self.blocks {
            x = block.forward(x, prefixes.clone());
        }
        self.norm.forward(x)
    }
}

/// The Fast-LeWM dynamics: prefix encoder, pointwise predictor, `pred_proj`.
#[derive(Module, Debug)]
pub struct FastLewmDynamics {
    pub prefix_encoder: PrefixEncoder,
    pub predictor: PointwisePredictor,
    pub pred_proj: Projector,
}

impl FastLewmDynamics {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        Self {
            prefix_encoder: PrefixEncoder::new(c, device),
            predictor: PointwisePredictor::new(c, device),
            pred_proj: Projector::new(d, c.projector_hidden, d, device),
        }
    }

    /// Prefix tokens p_1..p_H `[B, H, D]` of z_t `[B, D]` and action blocks `[B, H, 5A]`.
    pub fn prefixes(&self, z_t: Tensor<2>, action_blocks: Tensor<3>) -> Tensor<3> {
        self.prefix_encoder.forward(z_t, action_blocks, None)
    }

    /// The latents after the prefixes `outputs` (ascending, below H; every prefix when `None`):
    /// `[B, outputs.len(), D]`. The predictor reads prefix k alone for output k.
    pub fn predict_at(&self, z_t: Tensor<2>, action_blocks: Tensor<3>, outputs: Option<&[usize]>) -> Tensor<3> {
        let prefixes = self.prefix_encoder.forward(z_t.clone(), action_blocks, outputs);
        self.pred_proj.forward_tokens(self.predictor.forward(z_t, prefixes))
    }

    /// All H predicted latents `[B, H, D]` from z_t `[B, D]` and action blocks `[B, H, 5A]`.
    pub fn forward(&self, z_t: Tensor<2>, action_blocks: Tensor<3>) -> Tensor<3> {
        self.predict_at(z_t, action_blocks, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelKind;
    use burn::module::Param;
    use burn::tensor::Distribution;

    fn config(variant: Variant) -> ModelConfig {
        let mut c = ModelConfig::preset("tiny", ModelKind::FastLewm, 2)
            .unwrap()
            .with_variant(variant)
            .unwrap();
        c.fast.predictor_depth = 2;
        c
    }

    fn wake(mut m: FastLewmDynamics, dev: &Device) -> FastLewmDynamics {
        // Replace the zero-initialised heads so the predictor depends on the prefixes.
        let noise =
            |w: &Param<Tensor<2>>| Param::from_tensor(Tensor::random(w.dims(), Distribution::Normal(0.0, 0.05), dev));
        for block in &mut m.predictor.blocks {
            block.modulation.weight = noise(&block.modulation.weight);
        }
        m.predictor.fusion_fc2.weight = noise(&m.predictor.fusion_fc2.weight);
        m
    }

    fn inputs(c: &ModelConfig, dev: &Device) -> (Tensor<2>, Tensor<3>) {
        let z = Tensor::random([3, c.latent_dim], Distribution::Normal(0.0, 1.0), dev);
        let a = Tensor::random(
            [3, c.horizon, c.action_block_dim()],
            Distribution::Normal(0.0, 1.0),
            dev,
        );
        (z, a)
    }

    fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn fresh_predictor_gives_pred_proj_of_the_normed_anchor_for_every_k() {
        // AdaLN-zero and the zero fusion head: every block and the fusion add nothing.
        let dev = Device::flex();
        dev.seed(5);
        let c = config(Variant::Full);
        let m = FastLewmDynamics::new(&c, &dev);
        let (z, a) = inputs(&c, &dev);
        let out = m.forward(z.clone(), a);
        let [b, h, d] = out.dims();
        assert_eq!(h, c.horizon);
        let want = m
            .pred_proj
            .forward_tokens(m.predictor.norm.forward(z.reshape([b, 1, d])))
            .expand([b, h, d]);
        assert!(max_diff(out, want) < 1e-6);
    }

    #[test]
    fn prefixes_and_predictions_are_causal_in_the_action_blocks() {
        let dev = Device::flex();
        dev.seed(6);
        for variant in [Variant::Full, Variant::NoStateToken] {
            let c = config(variant);
            let m = wake(FastLewmDynamics::new(&c, &dev), &dev);
            let (z, a) = inputs(&c, &dev);
            for k in 1..c.horizon {
                // Change blocks k+1..H (indices k..H).
                let tail = Tensor::random(
                    [3, c.horizon - k, c.action_block_dim()],
                    Distribution::Normal(0.0, 1.0),
                    &dev,
                );
                let a2 = Tensor::cat(vec![a.clone().narrow(1, 0, k), tail], 1);
                let (p, p2) = (m.prefixes(z.clone(), a.clone()), m.prefixes(z.clone(), a2.clone()));
                let (y, y2) = (m.forward(z.clone(), a.clone()), m.forward(z.clone(), a2));
                assert!(max_diff(p.clone().narrow(1, 0, k), p2.clone().narrow(1, 0, k)) < 1e-5);
                assert!(max_diff(y.clone().narrow(1, 0, k), y2.clone().narrow(1, 0, k)) < 1e-5);
                assert!(max_diff(p.narrow(1, k, 1), p2.narrow(1, k, 1)) > 1e-4);
                assert!(max_diff(y.narrow(1, k, 1), y2.narrow(1, k, 1)) > 1e-5);
            }
        }
    }

    #[test]
    fn selected_outputs_equal_the_full_pass() {
        let dev = Device::flex();
        dev.seed(8);
        for variant in [Variant::Full, Variant::NoStateToken] {
            let c = config(variant);
            let m = wake(FastLewmDynamics::new(&c, &dev), &dev);
            let (z, a) = inputs(&c, &dev);
            let all = m.forward(z.clone(), a.clone());
            for outputs in [vec![4], vec![1, 3], vec![0, 1, 2, 3, 4]] {
                let some = m.predict_at(z.clone(), a.clone(), Some(&outputs));
                for (j, &o) in outputs.iter().enumerate() {
                    let d = max_diff(some.clone().narrow(1, j, 1), all.clone().narrow(1, o, 1));
                    assert!(d < 1e-5, "{variant:?} {outputs:?}: {d}");
                }
            }
        }
    }

    #[test]
    fn latent_token_decides_whether_prefixes_see_z_t() {
        let dev = Device::flex();
        dev.seed(7);
        for (variant, sees_z) in [(Variant::Full, true), (Variant::NoStateToken, false)] {
            let c = config(variant);
            let m = FastLewmDynamics::new(&c, &dev);
            assert_eq!(m.prefix_encoder.latent.is_some(), sees_z);
            let (z, a) = inputs(&c, &dev);
            let z2 = z.clone() + 1.0;
            let moved = max_diff(m.prefixes(z, a.clone()), m.prefixes(z2, a));
            if sees_z {
                assert!(moved > 1e-4, "{variant:?}: prefixes ignore z_t");
            } else {
                assert_eq!(moved, 0.0, "{variant:?}: prefixes depend on z_t");
            }
        }
    }
}
