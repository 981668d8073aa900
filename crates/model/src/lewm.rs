//! LeWM dynamics (docs/model.md §2.3): a causal transformer over (latent, action) pairs whose blocks are
//! conditioned on the action embedding by AdaLN-zero, followed by `pred_proj`. Token i of the
//! output predicts the latent after action i. Trained teacher-forced; planned by rolling out one
//! step at a time with the context cut to the last `history` pairs.

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::action::ActionEmbedder;
use crate::config::{ADALN_EPS, ModelConfig, NORM_EPS};
use crate::layers::{AttentionShape, Mlp, SelfAttention, layer_norm_plain, learned, modulate, zero_linear};
use crate::projector::Projector;

/// A DiT block: `x += gate_a * Attn(modulate(LN(x)))`, `x += gate_m * MLP(modulate(LN(x)))`,
/// with shift/scale/gate from `SiLU -> Linear(D, 6D)` of the action embedding. The modulation
/// linear starts at zero, so a fresh block is the identity.
#[derive(Module, Debug)]
pub struct ConditionalBlock {
    pub adaln: Linear,
    pub attn_norm: LayerNorm,
    pub attn: SelfAttention,
    attn_dropout: Dropout,
    pub mlp_norm: LayerNorm,
    pub mlp: Mlp,
}

impl ConditionalBlock {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        let shape = AttentionShape {
            width: d,
            heads: c.lewm.heads,
            head_dim: c.lewm.head_dim,
            qkv_bias: false,
            causal: true,
            dropout: c.dropout,
        };
        Self {
            adaln: zero_linear(d, 6 * d, device),
            attn_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            attn: SelfAttention::new(shape, device),
            attn_dropout: DropoutConfig::new(c.dropout).init(),
            mlp_norm: LayerNormConfig::new(d).with_epsilon(NORM_EPS).init(device),
            mlp: Mlp::new(d, c.lewm.mlp_dim, c.dropout, device),
        }
    }

    /// x [B, T, D] latents, cond [B, T, D] action embeddings -> [B, T, D].
    pub fn forward(&self, x: Tensor<3>, cond: Tensor<3>) -> Tensor<3> {
        let mut m = self.adaln.forward(silu(cond)).chunk(6, 2).into_iter();
        let mut next = || m.next().unwrap();
        let (shift_a, scale_a, gate_a) = (next(), next(), next());
        let (shift_m, scale_m, gate_m) = (next(), next(), next());
        let h = modulate(layer_norm_plain(x.clone(), ADALN_EPS), shift_a, scale_a);
        let h = self.attn_dropout.forward(self.attn.forward(self.attn_norm.forward(h)));
        let x = x + gate_a * h;
        let h = modulate(layer_norm_plain(x.clone(), ADALN_EPS), shift_m, scale_m);
        x.clone() + gate_m * self.mlp.forward(self.mlp_norm.forward(h))
    }
}

/// Learned positions (1, history, D) + conditional blocks + final LayerNorm.
#[derive(Module, Debug)]
pub struct LewmPredictor {
    pub pos_embed: Param<Tensor<3>>,
    pub blocks: Vec<ConditionalBlock>,
    pub norm: LayerNorm,
}

impl LewmPredictor {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        Self {
            pos_embed: learned([1, c.history, c.latent_dim], device),
            blocks: (0..c.lewm.depth).map(|_| ConditionalBlock::new(c, device)).collect(),
            norm: LayerNormConfig::new(c.latent_dim).with_epsilon(NORM_EPS).init(device),
        }
    }

    /// latents [B, T, D], action embeddings [B, T, D] with T <= history -> [B, T, D].
    pub fn forward(&self, latents: Tensor<3>, actions: Tensor<3>) -> Tensor<3> {
        let t = latents.dims()[1];
        let mut x = latents + self.pos_embed.val().narrow(1, 0, t);
        for block in &self.blocks {
            x = block.forward(x, actions.clone());
        }
        self.norm.forward(x)
    }
}

/// The LeWM dynamics: action embedder, conditional predictor, prediction projector.
#[derive(Module, Debug)]
pub struct LewmDynamics {
    pub action_encoder: ActionEmbedder,
    pub predictor: LewmPredictor,
    pub pred_proj: Projector,
    history: usize,
}

impl LewmDynamics {
    pub fn new(c: &ModelConfig, device: &Device) -> Self {
        let d = c.latent_dim;
        Self {
            action_encoder: ActionEmbedder::new(&c.action_embedder, c.action_block_dim(), d, device),
            predictor: LewmPredictor::new(c, device),
            pred_proj: Projector::new(d, c.projector_hidden, d, device),
            history: c.history,
        }
    }

    /// Teacher-forced prediction: latents [B, T, D] and action blocks [B, T, 5A] (T <= history)
    /// -> [B, T, D], token i predicting the latent that follows pair i.
    pub fn forward(&self, latents: Tensor<3>, action_blocks: Tensor<3>) -> Tensor<3> {
        let actions = self.action_encoder.forward(action_blocks);
        self.pred_proj.forward_tokens(self.predictor.forward(latents, actions))
    }

    /// Autoregressive rollout. `context` [B, n, D] holds the known latents; `action_blocks`
    /// [B, m, 5A] (m >= n) the blocks taken from them and after. Returns the m - n + 1 latents
    /// after the last known one, each predicted from at most the last `history` pairs.
    pub fn rollout(&self, context: Tensor<3>, action_blocks: Tensor<3>) -> Tensor<3> {
        let n = context.dims()[1];
        let m = action_blocks.dims()[1];
        assert!(
            m >= n && n >= 1,
            "rollout needs n >= 1 latents and m >= n action blocks"
        );
        let actions = self.action_encoder.forward(action_blocks);
        let mut latents = context;
        for len in n..=m {
            let start = len.saturating_sub(self.history);
            let window = latents.clone().narrow(1, start, len - start);
            let acts = actions.clone().narrow(1, start, len - start);
            let out = self.predictor.forward(window, acts);
            let [b, t, d] = out.dims();
            let last = out.narrow(1, t - 1, 1).reshape([b, d]);
            let next = self.pred_proj.forward(last).reshape([b, 1, d]);
            latents = Tensor::cat(vec![latents, next], 1);
        }
        latents.narrow(1, n, m - n + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelKind;
    use burn::tensor::Distribution;

    pub(crate) fn small_config() -> ModelConfig {
        let mut c = ModelConfig::preset("tiny", ModelKind::Lewm, 2).unwrap();
        c.lewm.depth = 2;
        c.projector_hidden = 64;
        c
    }

    fn normal(shape: [usize; 3], dev: &Device) -> Tensor<3> {
        Tensor::random(shape, Distribution::Normal(0.0, 1.0), dev)
    }

    #[test]
    fn fresh_conditional_blocks_are_identities() {
        let dev = Device::flex();
        dev.seed(1);
        let c = small_config();
        let block = ConditionalBlock::new(&c, &dev);
        let x = normal([2, 3, c.latent_dim], &dev);
        let cond = normal([2, 3, c.latent_dim], &dev);
        let diff = (block.forward(x.clone(), cond) - x).abs().max().into_scalar::<f32>();
        assert_eq!(diff, 0.0);
    }

    fn randomise_modulation(mut dyn_: LewmDynamics, dev: &Device) -> LewmDynamics {
        // Break AdaLN-zero so the tests below see real conditioning.
        for block in &mut dyn_.predictor.blocks {
            let [i, o] = block.adaln.weight.dims();
            block.adaln.weight = Param::from_tensor(Tensor::random([i, o], Distribution::Normal(0.0, 0.05), dev));
        }
        dyn_
    }

    #[test]
    fn rollout_uses_at_most_the_last_history_pairs() {
        let dev = Device::flex();
        dev.seed(2);
        let c = small_config();
        let dynamics = randomise_modulation(LewmDynamics::new(&c, &dev), &dev);
        let (b, d, a) = (2, c.latent_dim, c.action_block_dim());
        // 4 known latents and 4 + 2 action blocks; only the last 3 pairs may matter.
        let context = normal([b, 4, d], &dev);
        let blocks = normal([b, 6, a], &dev);
        let full = dynamics.rollout(context.clone(), blocks.clone());
        let cut = dynamics.rollout(context.clone().narrow(1, 1, 3), blocks.clone().narrow(1, 1, 5));
        assert_eq!(full.dims(), [b, 3, d]);
        let diff = (full.clone() - cut).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-5, "oldest pair changed the rollout by {diff}");
        // And the oldest kept pair does matter.
        let kept = context.narrow(1, 1, 3);
        // (A random change: a constant shift would vanish in the LayerNorms.)
        let poke = normal([b, 1, d], &dev);
        let poked = Tensor::cat(vec![poke, kept.narrow(1, 1, 2)], 1);
        let moved = dynamics.rollout(poked, blocks.narrow(1, 1, 5));
        assert!((full - moved).abs().max().into_scalar::<f32>() > 1e-4);
    }

    #[test]
    fn rollout_step_equals_teacher_forced_last_token() {
        // One rollout step from a full context is the teacher-forced prediction of the last token.
        let dev = Device::flex();
        dev.seed(3);
        let c = small_config();
        let dynamics = randomise_modulation(LewmDynamics::new(&c, &dev), &dev);
        let context = normal([2, 3, c.latent_dim], &dev);
        let blocks = normal([2, 3, c.action_block_dim()], &dev);
        let step = dynamics.rollout(context.clone(), blocks.clone());
        let forced = dynamics.forward(context, blocks).narrow(1, 2, 1);
        assert!((step - forced).abs().max().into_scalar::<f32>() < 1e-5);
    }

    #[test]
    fn predictor_is_causal_in_time() {
        let dev = Device::flex();
        dev.seed(4);
        let c = small_config();
        let dynamics = randomise_modulation(LewmDynamics::new(&c, &dev), &dev);
        let lat = normal([2, 3, c.latent_dim], &dev);
        let blocks = normal([2, 3, c.action_block_dim()], &dev);
        let out = dynamics.forward(lat.clone(), blocks.clone());
        let later = normal([2, 1, c.action_block_dim()], &dev);
        let blocks2 = Tensor::cat(vec![blocks.narrow(1, 0, 2), later], 1);
        let out2 = dynamics.forward(lat, blocks2);
        let early = (out.clone().narrow(1, 0, 2) - out2.clone().narrow(1, 0, 2)).abs().max();
        assert!(early.into_scalar::<f32>() < 1e-6);
        let last = (out.narrow(1, 2, 1) - out2.narrow(1, 2, 1)).abs().max();
        assert!(last.into_scalar::<f32>() > 1e-5);
    }
}
