//! Fast-LeWM dynamics (docs/model.md §2.4): an action-prefix encoder turns (z_t, a_1..a_H) into prefix
//! tokens p_1..p_H (p_k sees z_t and a_1..a_k only), and a parallel predictor modulates copies
//! of z_t by each prefix to give all H future latents in one pass, with no recurrence. There is
//! no output projection: the predictor is a residual update of z_t, so a fresh model (AdaLN-zero)
//! predicts "nothing moves".
//!
//! Choices where docs/model.md §2.4 is silent: action tokens use LeWM's embedder structure; the prefix
//! blocks' qkv has a bias and their LayerNorms eps 1e-5; dropout 0.1 acts on the attention
//! weights, the attention output and inside the MLP (after GELU and after the second linear), as
//! in LeWM's blocks; the predictor's parameter-free LayerNorm uses eps 1e-6.

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::action::ActionEmbedder;
use crate::config::{ADALN_EPS, ModelConfig, NORM_EPS, Variant};
use crate::layers::{
    AttentionShape, Mlp, TransformerBlock, layer_norm_plain, modulate, sinusoidal_positions, zero_linear,
};

/// The state token: MLP(z_t) = Linear(D, 768) -> SiLU -> Linear(768, D).
#[derive(Module, Debug)]
pub struct StateToken {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl StateToken {
    pub fn new(d: usize, hidden: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(d, hidden).init(device),
            fc2: LinearConfig::new(hidden, d).init(device),
        }
    }

    pub fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(silu(self.fc1.forward(z)))
    }
}

/// The causal transformer over [state token, action tokens] with fixed sinusoidal positions.
#[derive(Module, Debug)]
pub struct PrefixTransformer {
    pub blocks: Vec<TransformerBlock>,
    pub norm: LayerNorm,
}

impl PrefixTransformer {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        let shape = AttentionShape {
            width: d,
            heads: c.fast.prefix_heads,
            head_dim: d / c.fast.prefix_heads,
            qkv_bias: true,
            causal: true,
            dropout: c.dropout,
        };
        Self {
            blocks: (0..c.fast.prefix_depth)
                .map(|_| TransformerBlock::new(shape, c.fast.prefix_mlp_dim, NORM_EPS, device))
                .collect(),
            norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
        }
    }

    pub fn forward(&self, tokens: Tensor<3>) -> Tensor<3> {
        let mut x = tokens;
        for block in &self.blocks {
            x = block.forward(x);
        }
        self.norm.forward(x)
    }

    /// [`Self::forward`] at token positions `at` only (ascending): `[B, at.len(), D]`. Only the
    /// norm reads the last block's output, so past its keys/values that block runs on the
    /// wanted tokens alone (inference only).
    pub fn forward_at(&self, tokens: Tensor<3>, at: &[usize]) -> Tensor<3> {
        let Some((last, rest)) = self.blocks.split_last() else {
            return self.norm.forward(tokens);
        };
        let mut x = tokens;
        for block in rest {
            x = block.forward(x);
        }
        let idx: Vec<i64> = at.iter().map(|&p| p as i64).collect();
        let idx = Tensor::<1, Int>::from_data(burn::tensor::TensorData::new(idx, [at.len()]), &x.device());
        self.norm.forward(last.forward_at(x, at, idx))
    }
}

/// One action-modulated residual block: `z += gate * MLP(modulate(LN(z), shift, scale))`, with
/// shift/scale/gate = SiLU -> Linear(D, 768) -> SiLU -> Linear(768, 3D) of the prefix (the last
/// linear zero-initialised).
#[derive(Module, Debug)]
pub struct ModulatedBlock {
    pub mod_fc1: Linear,
    pub mod_fc2: Linear,
    pub mlp: Mlp,
}

impl ModulatedBlock {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        Self {
            mod_fc1: LinearConfig::new(d, c.fast.modulation_hidden).init(device),
            mod_fc2: zero_linear(c.fast.modulation_hidden, 3 * d, device),
            mlp: Mlp::new(d, c.fast.predictor_mlp_dim, c.dropout, device),
        }
    }

    /// z [B, H, D], prefixes [B, H, D] -> [B, H, D]; token k only ever sees p_k.
    pub fn forward(&self, z: Tensor<3>, prefixes: Tensor<3>) -> Tensor<3> {
        let m = self.mod_fc2.forward(silu(self.mod_fc1.forward(silu(prefixes))));
        let mut m = m.chunk(3, 2).into_iter();
        let (shift, scale, gate) = (m.next().unwrap(), m.next().unwrap(), m.next().unwrap());
        let h = modulate(layer_norm_plain(z.clone(), ADALN_EPS), shift, scale);
        z + gate * self.mlp.forward(h)
    }
}

/// The parallel predictor: z_t broadcast to the H prefixes, then the modulated blocks.
#[derive(Module, Debug)]
pub struct ParallelPredictor {
    pub blocks: Vec<ModulatedBlock>,
}

impl ParallelPredictor {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        Self {
            blocks: (0..c.fast.predictor_depth)
                .map(|_| ModulatedBlock::new(c, device))
                .collect(),
        }
    }

    pub fn forward(&self, z_t: Tensor<2>, prefixes: Tensor<3>) -> Tensor<3> {
        let [b, h, d] = prefixes.dims();
        let mut z = z_t.reshape([b, 1, d]).expand([b, h, d]);
        for block in &self.blocks {
            z = block.forward(z, prefixes.clone());
        }
        z
    }
}

/// The Fast-LeWM dynamics. `state_token` is absent in the no-state-token ablation.
#[derive(Module, Debug)]
pub struct FastLewmDynamics {
    pub state_token: Option<StateToken>,
    pub action_encoder: ActionEmbedder,
    pub prefix_encoder: PrefixTransformer,
    pub predictor: ParallelPredictor,
}

impl FastLewmDynamics {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        Self {
            state_token: (c.variant != Variant::NoStateToken).then(|| StateToken::new(d, c.fast.state_hidden, device)),
            action_encoder: ActionEmbedder::new(&c.action_embedder, c.action_block_dim(), d, device),
            prefix_encoder: PrefixTransformer::new(c, device),
            predictor: ParallelPredictor::new(c, device),
        }
    }

    /// Prefix tokens p_1..p_H [B, H, D] of z_t [B, D] and action blocks [B, H, 5A]. Positions
    /// are 0 for the state token and 1..H for the action tokens, with or without a state token.
    pub fn prefixes(&self, z_t: Tensor<2>, action_blocks: Tensor<3>) -> Tensor<3> {
        self.prefixes_at(z_t, action_blocks, None)
    }

    /// [`Self::prefixes`], or with `outputs` (ascending, below H) those prefixes alone,
    /// `[B, outputs.len(), D]`, computed as [`PrefixTransformer::forward_at`] does.
    pub fn prefixes_at(&self, z_t: Tensor<2>, action_blocks: Tensor<3>, outputs: Option<&[usize]>) -> Tensor<3> {
        let actions = self.action_encoder.forward(action_blocks);
        let [b, h, d] = actions.dims();
        let device = actions.device();
        let positions = sinusoidal_positions(h + 1, d, &device).reshape([1, h + 1, d]);
        let (tokens, offset) = match &self.state_token {
            Some(state) => {
                let state = state.forward(z_t).reshape([b, 1, d]);
                (Tensor::cat(vec![state, actions], 1) + positions, 1)
            }
            None => (actions + positions.narrow(1, 1, h), 0),
        };
        match outputs {
            Some(outputs) => {
                let at: Vec<usize> = outputs.iter().map(|o| o + offset).collect();
                self.prefix_encoder.forward_at(tokens, &at)
            }
            None => self.prefix_encoder.forward(tokens).narrow(1, offset, h),
        }
    }

    /// All H predicted latents [B, H, D] from z_t [B, D] and action blocks [B, H, 5A].
    pub fn forward(&self, z_t: Tensor<2>, action_blocks: Tensor<3>) -> Tensor<3> {
        let prefixes = self.prefixes(z_t.clone(), action_blocks);
        self.predictor.forward(z_t, prefixes)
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
        // Replace the zero-initialised modulation heads so the predictor depends on the prefixes.
        for block in &mut m.predictor.blocks {
            let [i, o] = block.mod_fc2.weight.dims();
            block.mod_fc2.weight = Param::from_tensor(Tensor::random([i, o], Distribution::Normal(0.0, 0.05), dev));
        }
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
    fn fresh_parallel_predictor_returns_z_t_for_every_k() {
        let dev = Device::flex();
        dev.seed(5);
        let c = config(Variant::Full);
        let m = FastLewmDynamics::new(&c, &dev);
        let (z, a) = inputs(&c, &dev);
        let out = m.forward(z.clone(), a);
        let [b, h, d] = out.dims();
        assert_eq!(h, c.horizon);
        assert_eq!(max_diff(out, z.reshape([b, 1, d]).expand([b, h, d])), 0.0);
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
    fn state_token_decides_whether_prefixes_see_z_t() {
        let dev = Device::flex();
        dev.seed(7);
        for (variant, sees_z) in [(Variant::Full, true), (Variant::NoStateToken, false)] {
            let c = config(variant);
            let m = FastLewmDynamics::new(&c, &dev);
            assert_eq!(m.state_token.is_some(), sees_z);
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
