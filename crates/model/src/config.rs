//! One serialisable description of a world model: which dynamics, which ablation variant, and
//! the sizes of every part. Named presets fix the sizes; kind, variant and action dimension are
//! chosen per run.

use serde::{Deserialize, Serialize};

use crate::error::ModelError;

/// Epsilon of the parameter-free LayerNorm that AdaLN modulates (both predictors). The burn
/// model and the fused engine both read it from here, so they cannot drift apart.
pub const ADALN_EPS: f64 = 1e-6;
/// Epsilon of the dynamics' affine LayerNorms (LeWM's pre-norms and final norm, the prefix
/// encoder's blocks and final norm) and of the projectors' BatchNorm: PyTorch's default.
pub const NORM_EPS: f64 = 1e-5;

/// Which dynamics module sits behind the shared encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// LeWM: one-step autoregressive conditional transformer, rolled out H times (docs/model.md §2.3).
    Lewm,
    /// Fast-LeWM (the authors' release): action-prefix encoder + pointwise predictor, all H latents in one pass (§2.4).
    FastLewm,
}

/// The paper's ablation variants (docs/model.md §2.4, Table "ablation").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// The model as described, dense prefix loss for Fast-LeWM.
    Full,
    /// Fast-LeWM trained on the terminal prefix k = H only.
    TerminalOnly,
    /// Fast-LeWM whose prefix encoder sees only the action tokens (no latent token: the paper's "no state token").
    NoStateToken,
    /// LeWM with one action block of `horizon * frameskip` primitive actions: one model step
    /// jumps to t + 25.
    LongAction,
}

impl ModelKind {
    /// The name reports, flags and run configs use.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Lewm => "lewm",
            ModelKind::FastLewm => "fast-lewm",
        }
    }
}

impl Variant {
    /// The name reports, flags and run configs use.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::TerminalOnly => "terminal-only",
            Variant::NoStateToken => "no-state-token",
            Variant::LongAction => "long-action",
        }
    }
}

impl std::str::FromStr for ModelKind {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lewm" => Ok(Self::Lewm),
            "fast-lewm" | "fastlewm" => Ok(Self::FastLewm),
            other => Err(ModelError::UnknownName {
                what: "model kind",
                name: other.to_string(),
                known: "lewm, fast-lewm",
            }),
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "full" => Ok(Self::Full),
            "terminal-only" => Ok(Self::TerminalOnly),
            "no-state-token" => Ok(Self::NoStateToken),
            "long-action" => Ok(Self::LongAction),
            other => Err(ModelError::UnknownName {
                what: "variant",
                name: other.to_string(),
                known: "full, terminal-only, no-state-token, long-action",
            }),
        }
    }
}

/// ViT encoder sizes (docs/model.md §2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    pub image_size: usize,
    pub patch_size: usize,
    pub width: usize,
    pub depth: usize,
    pub heads: usize,
    pub mlp_dim: usize,
    /// LayerNorm epsilon inside the ViT (1e-12, as in the HF ViT LeWM uses).
    pub layer_norm_eps: f64,
}

/// Action embedder sizes (docs/model.md §2.2): Linear(5A -> bottleneck) -> Linear(bottleneck -> hidden)
/// -> SiLU -> Linear(hidden -> D). Fast-LeWM's action tokens use the same structure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionEmbedderConfig {
    /// Fixed at 10 even when 5A = 25.
    pub bottleneck: usize,
    pub hidden: usize,
}

/// LeWM conditional predictor sizes (docs/model.md §2.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LewmConfig {
    pub depth: usize,
    pub heads: usize,
    pub head_dim: usize,
    pub mlp_dim: usize,
}

/// Fast-LeWM sizes, as the authors' release builds them (docs/model.md §2.4): the action-prefix
/// encoder (action tokens, latent token, causal transformer) and the pointwise predictor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FastLewmConfig {
    /// Action tokens: Linear(5A -> token_dim) -> Linear(token_dim -> token_hidden) -> SiLU ->
    /// Linear(token_hidden -> D) (the release's `token_proj` and `embed`).
    pub token_dim: usize,
    pub token_hidden: usize,
    /// The latent token: Linear(D -> latent_hidden) -> GELU -> Linear(latent_hidden -> D) of z_t.
    pub latent_hidden: usize,
    pub prefix_depth: usize,
    pub prefix_heads: usize,
    pub prefix_head_dim: usize,
    pub prefix_mlp_dim: usize,
    /// Hidden width of the fusion MLP over `[z, p, z * p]`.
    pub fusion_hidden: usize,
    pub predictor_depth: usize,
    /// The value-only projection: Linear(D -> value_heads * value_head_dim, no bias) -> Linear(.. -> D).
    pub value_heads: usize,
    pub value_head_dim: usize,
    pub predictor_mlp_dim: usize,
}

impl FastLewmConfig {
    /// The release's `config/train/Fast-lewm.yaml`.
    pub fn paper() -> Self {
        Self {
            token_dim: 32,
            token_hidden: 768,
            latent_hidden: 768,
            prefix_depth: 3,
            prefix_heads: 6,
            prefix_head_dim: 32,
            prefix_mlp_dim: 768,
            fusion_hidden: 768,
            predictor_depth: 6,
            value_heads: 16,
            value_head_dim: 64,
            predictor_mlp_dim: 2048,
        }
    }

    /// Width of the value projection's inner layer.
    pub fn value_inner(&self) -> usize {
        self.value_heads * self.value_head_dim
    }

    /// Width of the prefix encoder's attention: heads x head dim.
    pub fn prefix_inner(&self) -> usize {
        self.prefix_heads * self.prefix_head_dim
    }
}

/// Everything needed to build a world model and to cut training clips for it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Name of the size preset this config came from (informational).
    pub preset: String,
    pub kind: ModelKind,
    pub variant: Variant,
    /// Primitive action dimension A (2 for Two-Room/PushT/Reacher, 5 for Cube).
    pub action_dim: usize,
    /// Primitive actions per action block (5).
    pub frameskip: usize,
    /// Planning horizon H in action blocks (5).
    pub horizon: usize,
    /// LeWM context length in (latent, action) pairs (3); Fast-LeWM always anchors at z_t.
    pub history: usize,
    /// Latent dimension D (192): the projector's output.
    pub latent_dim: usize,
    pub projector_hidden: usize,
    pub dropout: f64,
    pub sigreg_lambda: f64,
    pub sigreg_projections: usize,
    pub encoder: EncoderConfig,
    pub action_embedder: ActionEmbedderConfig,
    pub lewm: LewmConfig,
    pub fast: FastLewmConfig,
}

/// The names [`ModelConfig::preset`] accepts.
pub const PRESETS: [&str; 3] = ["paper", "small", "tiny"];

impl ModelConfig {
    /// A named size preset (`paper`, `small`, `tiny`) for the given dynamics and action dim,
    /// variant [`Variant::Full`].
    pub fn preset(name: &str, kind: ModelKind, action_dim: usize) -> Result<Self, ModelError> {
        let paper_lewm = LewmConfig {
            depth: 6,
            heads: 16,
            head_dim: 64,
            mlp_dim: 2048,
        };
        let paper_fast = FastLewmConfig::paper();
        let vit = |image_size, patch_size, width, depth, heads| EncoderConfig {
            image_size,
            patch_size,
            width,
            depth,
            heads,
            mlp_dim: 4 * width,
            layer_norm_eps: 1e-12,
        };
        let (encoder, lewm, fast) = match name {
            // docs/model.md §2.1 ViT-tiny at 224 px, dynamics exactly docs/model.md §2.3/§2.4.
            "paper" => (vit(224, 14, 192, 12, 3), paper_lewm, paper_fast),
            // CPU preset: 64 px frames, 8x8 patches (64 + CLS tokens), half-depth ViT; paper
            // dynamics (the dynamics step is cheap next to the encoder on CPU).
            "small" => (vit(64, 8, 192, 6, 3), paper_lewm, paper_fast),
            // Minutes-scale CPU preset: 64 px frames, 16x16 patches (16 + CLS tokens), a narrow
            // two-layer ViT and half-width dynamics. Latent stays 192.
            "tiny" => (
                vit(64, 16, 96, 2, 2),
                LewmConfig {
                    depth: 2,
                    heads: 4,
                    head_dim: 32,
                    mlp_dim: 512,
                },
                // Half the release's hidden widths and depths, its head shapes kept.
                FastLewmConfig {
                    token_hidden: 384,
                    latent_hidden: 384,
                    prefix_depth: 2,
                    prefix_mlp_dim: 384,
                    fusion_hidden: 384,
                    predictor_depth: 2,
                    value_heads: 4,
                    predictor_mlp_dim: 512,
                    ..FastLewmConfig::paper()
                },
            ),
            other => {
                return Err(ModelError::UnknownName {
                    what: "preset",
                    name: other.to_string(),
                    known: "paper, small, tiny",
                });
            }
        };
        let projector_hidden = if name == "tiny" { 512 } else { 2048 };
        let action_embedder = ActionEmbedderConfig {
            bottleneck: 10,
            hidden: if name == "tiny" { 384 } else { 768 },
        };
        let config = Self {
            preset: name.to_string(),
            kind,
            variant: Variant::Full,
            action_dim,
            frameskip: 5,
            horizon: 5,
            history: match kind {
                ModelKind::Lewm => 3,
                ModelKind::FastLewm => 1,
            },
            latent_dim: 192,
            projector_hidden,
            dropout: 0.1,
            sigreg_lambda: 0.09,
            sigreg_projections: 1024,
            encoder,
            action_embedder,
            lewm,
            fast,
        };
        config.validate()?;
        Ok(config)
    }

    /// Switch to an ablation variant. Long-Action sets a LeWM history of 1 (one pair: z_t and
    /// the single 25-step action block).
    pub fn with_variant(mut self, variant: Variant) -> Result<Self, ModelError> {
        self.variant = variant;
        if variant == Variant::LongAction {
            self.history = 1;
        }
        self.validate()?;
        Ok(self)
    }

    /// Check the combination is buildable; every error names the offending field.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |msg: String| Err(ModelError::InvalidConfig(msg));
        match (self.kind, self.variant) {
            (ModelKind::Lewm, Variant::TerminalOnly | Variant::NoStateToken) => {
                return bad(format!("variant {:?} applies to fast-lewm only", self.variant));
            }
            (ModelKind::FastLewm, Variant::LongAction) => {
                return bad("variant long-action applies to lewm only".into());
            }
            _ => {}
        }
        let e = &self.encoder;
        if e.patch_size == 0 || !e.image_size.is_multiple_of(e.patch_size) {
            return bad(format!(
                "encoder.image_size {} is not a multiple of encoder.patch_size {}",
                e.image_size, e.patch_size
            ));
        }
        if e.heads == 0 || !e.width.is_multiple_of(e.heads) {
            return bad(format!(
                "encoder.width {} is not divisible by encoder.heads {}",
                e.width, e.heads
            ));
        }
        let f = &self.fast;
        if f.prefix_inner() == 0 || f.value_inner() == 0 {
            return bad("fast: prefix and value heads and head widths must be positive".into());
        }
        if !self.latent_dim.is_multiple_of(2) {
            return bad("latent_dim must be even (sinusoidal positions)".into());
        }
        if self.action_dim == 0 || self.frameskip == 0 {
            return bad("action_dim and frameskip must be positive".into());
        }
        if self.horizon == 0 || self.history == 0 {
            return bad("horizon and history must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout {} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }

    /// Primitive actions in one model action block: 5, or 25 for Long-Action.
    pub fn block_steps(&self) -> usize {
        match self.variant {
            Variant::LongAction => self.frameskip * self.horizon,
            _ => self.frameskip,
        }
    }

    /// (model, variant) names as reports print them.
    pub fn names(&self) -> (&'static str, &'static str) {
        (self.kind.name(), self.variant.name())
    }

    /// Length of one planner block, `frameskip * A` (a Long-Action model regroups five).
    pub fn planner_block_dim(&self) -> usize {
        self.frameskip * self.action_dim
    }

    /// Planner blocks covered by each output latent: 1, or H for Long-Action.
    pub fn blocks_per_output(&self) -> usize {
        self.block_steps() / self.frameskip
    }

    /// Sequential model calls per candidate to predict `blocks` planner blocks: Fast-LeWM one
    /// pass, LeWM one call per output latent.
    pub fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        match self.kind {
            ModelKind::FastLewm => 1,
            ModelKind::Lewm => blocks / self.blocks_per_output(),
        }
    }

    /// Input width of one action block: `block_steps * A`.
    pub fn action_block_dim(&self) -> usize {
        self.block_steps() * self.action_dim
    }

    /// Number of latents `predict` returns: H, or 1 for Long-Action (its only output is t+25).
    pub fn predicted_steps(&self) -> usize {
        match self.variant {
            Variant::LongAction => 1,
            _ => self.horizon,
        }
    }

    /// Frames per training clip (stride [`Self::block_steps`]): LeWM history + 1 (4), Long-Action
    /// 2, Fast-LeWM H + 1 (6). A clip also holds one action block per frame (the last unused).
    pub fn clip_frames(&self) -> usize {
        match self.kind {
            ModelKind::Lewm => self.history + 1,
            ModelKind::FastLewm => self.horizon + 1,
        }
    }

    /// Number of patches along one image side.
    pub fn patches_per_side(&self) -> usize {
        self.encoder.image_size / self.encoder.patch_size
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_build_and_unknown_names_fail() {
        for name in PRESETS {
            let c = ModelConfig::preset(name, ModelKind::FastLewm, 2).unwrap();
            assert_eq!(c.latent_dim, 192);
            assert_eq!(c.clip_frames(), 6);
        }
        let err = ModelConfig::preset("huge", ModelKind::Lewm, 2).unwrap_err();
        assert!(err.to_string().contains("huge"), "{err}");
        assert!("fast".parse::<ModelKind>().is_err());
        assert!("no-state".parse::<Variant>().is_err());
    }

    #[test]
    fn variants_derive_clip_and_action_shapes() {
        let lewm = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        assert_eq!((lewm.clip_frames(), lewm.action_block_dim()), (4, 10));
        let long = lewm.clone().with_variant(Variant::LongAction).unwrap();
        assert_eq!((long.clip_frames(), long.action_block_dim()), (2, 50));
        assert_eq!(long.predicted_steps(), 1);
        assert!(lewm.with_variant(Variant::TerminalOnly).is_err());
        let fast = ModelConfig::preset("paper", ModelKind::FastLewm, 5).unwrap();
        assert_eq!(fast.action_block_dim(), 25);
        assert!(fast.with_variant(Variant::LongAction).is_err());
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = ModelConfig::preset("tiny", ModelKind::FastLewm, 2)
            .unwrap()
            .with_variant(Variant::NoStateToken)
            .unwrap();
        let text = serde_json::to_string(&c).unwrap();
        assert!(text.contains("\"no-state-token\""));
        let back: ModelConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, c);
    }
}
