//! Every key of LeWM's state dict (docs/model.md §2: HF ViT `encoder.*`, `projector.net.*`,
//! `action_encoder.*`, `predictor.*`, `pred_proj.net.*`) beside the parameter of our
//! [`WorldModel`](fastlewm_model::WorldModel) it becomes, with the layout change between the two:
//! PyTorch linears are `[out, in]` where burn's are `[in, out]`, the ViT's patch conv is our
//! patch linear, the action embedder's 1x1 Conv1d is our bottleneck linear, and HF ViT's
//! separate query/key/value linears are our one fused qkv linear.

use fastlewm_model::{ModelConfig, ModelKind, Variant};

use crate::tensors::{HostTensor, Values};

/// How one of our tensors is laid out relative to its LeWM source(s).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Same values, same shape (biases, norms, positions, CLS token).
    Same,
    /// `nn.Linear` weight `[out, in]` <-> burn `[in, out]`; also a 1x1 `Conv1d` `[out, in, 1]`
    /// and the patch `Conv2d` `[W, 3, p, p]` (its kernel flattened in our patch-row order).
    Transposed,
    /// HF ViT query, key, value weights (3 x `[inner, W]`) <-> our fused `[W, 3 * inner]`.
    QkvWeight,
    /// Query, key, value biases (3 x `[inner]`) <-> `[3 * inner]`.
    QkvBias,
}

/// One of our tensors and the LeWM key(s) it is made of.
#[derive(Clone, Debug)]
pub struct Entry {
    pub ours: String,
    pub ours_shape: Vec<usize>,
    /// One key, or three (query, key, value) for the ViT's fused attention input.
    pub lewm: Vec<String>,
    /// Shape of each LeWM key.
    pub lewm_shape: Vec<usize>,
    pub layout: Layout,
}

/// The whole mapping for one config, plus LeWM keys that carry nothing we keep.
pub struct KeyMap {
    pub entries: Vec<Entry>,
    /// BatchNorm `num_batches_tracked` (unused with momentum 0.1): read if present, written as
    /// 0 on export.
    pub counters: Vec<String>,
}

struct Builder {
    entries: Vec<Entry>,
    counters: Vec<String>,
}

impl Builder {
    fn same(&mut self, ours: String, lewm: String, shape: Vec<usize>) {
        self.entries.push(Entry {
            ours,
            ours_shape: shape.clone(),
            lewm: vec![lewm],
            lewm_shape: shape,
            layout: Layout::Same,
        });
    }

    /// A linear (or conv acting as one) whose PyTorch weight has shape `lewm_weight`.
    fn linear(&mut self, ours: &str, lewm: &str, d_in: usize, d_out: usize, lewm_weight: Vec<usize>, bias: bool) {
        self.entries.push(Entry {
            ours: format!("{ours}.weight"),
            ours_shape: vec![d_in, d_out],
            lewm: vec![format!("{lewm}.weight")],
            lewm_shape: lewm_weight,
            layout: Layout::Transposed,
        });
        if bias {
            self.same(format!("{ours}.bias"), format!("{lewm}.bias"), vec![d_out]);
        }
    }

    fn dense(&mut self, ours: &str, lewm: &str, d_in: usize, d_out: usize) {
        self.linear(ours, lewm, d_in, d_out, vec![d_out, d_in], true);
    }

    fn layer_norm(&mut self, ours: &str, lewm: &str, d: usize) {
        self.same(format!("{ours}.gamma"), format!("{lewm}.weight"), vec![d]);
        self.same(format!("{ours}.beta"), format!("{lewm}.bias"), vec![d]);
    }

    /// Linear -> BatchNorm1d -> GELU -> Linear (`net.0`, `net.1`, `net.3`).
    fn projector(&mut self, ours: &str, lewm: &str, d_in: usize, hidden: usize, d_out: usize) {
        self.dense(&format!("{ours}.fc1"), &format!("{lewm}.net.0"), d_in, hidden);
        self.layer_norm(&format!("{ours}.norm"), &format!("{lewm}.net.1"), hidden);
        for stat in ["running_mean", "running_var"] {
            self.same(
                format!("{ours}.norm.{stat}"),
                format!("{lewm}.net.1.{stat}"),
                vec![hidden],
            );
        }
        self.counters.push(format!("{lewm}.net.1.num_batches_tracked"));
        self.dense(&format!("{ours}.fc2"), &format!("{lewm}.net.3"), hidden, d_out);
    }
}

/// The mapping for a LeWM config (kind `lewm`, variant `full`) or a Fast-LeWM one (any variant
/// but long-action: the authors' release, `jepa.JEPA` keys); `None` for a model with no such
/// counterpart.
pub fn key_map(c: &ModelConfig) -> Option<KeyMap> {
    let mut b = Builder {
        entries: Vec::new(),
        counters: Vec::new(),
    };
    match (c.kind, c.variant) {
        (ModelKind::Lewm, Variant::Full) => {
            encoder_keys(&mut b, c);
            lewm_dynamics_keys(&mut b, c);
        }
        (ModelKind::FastLewm, Variant::Full | Variant::TerminalOnly | Variant::NoStateToken) => {
            encoder_keys(&mut b, c);
            release_dynamics_keys(&mut b, c);
        }
        _ => return None,
    }
    Some(KeyMap {
        entries: b.entries,
        counters: b.counters,
    })
}

/// The HF ViT encoder and the projector, the same in LeWM and the Fast-LeWM release.
fn encoder_keys(b: &mut Builder, c: &ModelConfig) {
    let e = &c.encoder;
    let (w, p, d) = (e.width, e.patch_size, c.latent_dim);
    let patches = (e.image_size / p).pow(2);
    // ViT (HF ViTModel without pooler).
    b.linear(
        "encoder.patch_embed",
        "encoder.embeddings.patch_embeddings.projection",
        3 * p * p,
        w,
        vec![w, 3, p, p],
        true,
    );
    b.same(
        "encoder.cls_token".into(),
        "encoder.embeddings.cls_token".into(),
        vec![1, 1, w],
    );
    b.same(
        "encoder.pos_embed".into(),
        "encoder.embeddings.position_embeddings".into(),
        vec![1, patches + 1, w],
    );
    for i in 0..e.depth {
        let ours = format!("encoder.blocks.{i}");
        let hf = format!("encoder.encoder.layer.{i}");
        let qkv = |what: &str| -> Vec<String> {
            ["query", "key", "value"]
                .iter()
                .map(|part| format!("{hf}.attention.attention.{part}.{what}"))
                .collect()
        };
        b.entries.push(Entry {
            ours: format!("{ours}.attn.qkv.weight"),
            ours_shape: vec![w, 3 * w],
            lewm: qkv("weight"),
            lewm_shape: vec![w, w],
            layout: Layout::QkvWeight,
        });
        b.entries.push(Entry {
            ours: format!("{ours}.attn.qkv.bias"),
            ours_shape: vec![3 * w],
            lewm: qkv("bias"),
            lewm_shape: vec![w],
            layout: Layout::QkvBias,
        });
        b.dense(
            &format!("{ours}.attn.out"),
            &format!("{hf}.attention.output.dense"),
            w,
            w,
        );
        b.dense(
            &format!("{ours}.mlp.fc1"),
            &format!("{hf}.intermediate.dense"),
            w,
            e.mlp_dim,
        );
        b.dense(&format!("{ours}.mlp.fc2"), &format!("{hf}.output.dense"), e.mlp_dim, w);
        b.layer_norm(&format!("{ours}.norm1"), &format!("{hf}.layernorm_before"), w);
        b.layer_norm(&format!("{ours}.norm2"), &format!("{hf}.layernorm_after"), w);
    }
    b.layer_norm("encoder.norm", "encoder.layernorm", w);
    b.projector("projector", "projector", w, c.projector_hidden, d);
}

/// LeWM's action embedder, predictor and pred_proj.
fn lewm_dynamics_keys(b: &mut Builder, c: &ModelConfig) {
    let d = c.latent_dim;
    // Action embedder: Conv1d(5A -> 10, k=1) then Linear -> SiLU -> Linear.
    let (block, bottleneck, hidden) = (
        c.action_block_dim(),
        c.action_embedder.bottleneck,
        c.action_embedder.hidden,
    );
    let dynamics = "dynamics.Lewm";
    b.linear(
        &format!("{dynamics}.action_encoder.bottleneck"),
        "action_encoder.patch_embed",
        block,
        bottleneck,
        vec![bottleneck, block, 1],
        true,
    );
    b.dense(
        &format!("{dynamics}.action_encoder.fc1"),
        "action_encoder.embed.0",
        bottleneck,
        hidden,
    );
    b.dense(
        &format!("{dynamics}.action_encoder.fc2"),
        "action_encoder.embed.2",
        hidden,
        d,
    );
    // Predictor: positions, AdaLN-zero blocks, final LayerNorm.
    let pred = format!("{dynamics}.predictor");
    b.same(
        format!("{pred}.pos_embed"),
        "predictor.pos_embedding".into(),
        vec![1, c.history, d],
    );
    let inner = c.lewm.heads * c.lewm.head_dim;
    for i in 0..c.lewm.depth {
        let ours = format!("{pred}.blocks.{i}");
        let lw = format!("predictor.transformer.layers.{i}");
        b.dense(&format!("{ours}.adaln"), &format!("{lw}.adaLN_modulation.1"), d, 6 * d);
        b.layer_norm(&format!("{ours}.attn_norm"), &format!("{lw}.attn.norm"), d);
        b.linear(
            &format!("{ours}.attn.qkv"),
            &format!("{lw}.attn.to_qkv"),
            d,
            3 * inner,
            vec![3 * inner, d],
            false,
        );
        b.dense(&format!("{ours}.attn.out"), &format!("{lw}.attn.to_out.0"), inner, d);
        b.layer_norm(&format!("{ours}.mlp_norm"), &format!("{lw}.mlp.net.0"), d);
        b.dense(
            &format!("{ours}.mlp.fc1"),
            &format!("{lw}.mlp.net.1"),
            d,
            c.lewm.mlp_dim,
        );
        b.dense(
            &format!("{ours}.mlp.fc2"),
            &format!("{lw}.mlp.net.4"),
            c.lewm.mlp_dim,
            d,
        );
    }
    b.layer_norm(&format!("{pred}.norm"), "predictor.transformer.norm", d);
    b.projector(&format!("{dynamics}.pred_proj"), "pred_proj", d, c.projector_hidden, d);
}

/// The Fast-LeWM release's `action_encoder` (`Embedder` around an `ActionPrefixEmbedder`),
/// `predictor` (`ARPredictor`) and `pred_proj` (docs/model.md §2.4). Its identity projections,
/// softmax and dropouts hold no tensors.
fn release_dynamics_keys(b: &mut Builder, c: &ModelConfig) {
    let (d, f) = (c.latent_dim, &c.fast);
    let dynamics = "dynamics.FastLewm";
    let (ours, rel) = (format!("{dynamics}.prefix_encoder"), "action_encoder.impl");
    let block = c.action_block_dim();
    b.dense(
        &format!("{ours}.tokens.bottleneck"),
        &format!("{rel}.token_proj"),
        block,
        f.token_dim,
    );
    b.dense(
        &format!("{ours}.tokens.fc1"),
        &format!("{rel}.embed.0"),
        f.token_dim,
        f.token_hidden,
    );
    b.dense(
        &format!("{ours}.tokens.fc2"),
        &format!("{rel}.embed.2"),
        f.token_hidden,
        d,
    );
    if c.variant != Variant::NoStateToken {
        b.dense(
            &format!("{ours}.latent.fc1"),
            &format!("{rel}.latent_proj.0"),
            d,
            f.latent_hidden,
        );
        b.dense(
            &format!("{ours}.latent.fc2"),
            &format!("{rel}.latent_proj.2"),
            f.latent_hidden,
            d,
        );
    }
    let inner = f.prefix_inner();
    for i in 0..f.prefix_depth {
        let (o, r) = (format!("{ours}.blocks.{i}"), format!("{rel}.temporal_mixer.layers.{i}"));
        b.layer_norm(&format!("{o}.attn_norm"), &format!("{r}.attn.norm"), d);
        b.linear(
            &format!("{o}.attn.qkv"),
            &format!("{r}.attn.to_qkv"),
            d,
            3 * inner,
            vec![3 * inner, d],
            false,
        );
        b.dense(&format!("{o}.attn.out"), &format!("{r}.attn.to_out.0"), inner, d);
        b.layer_norm(&format!("{o}.mlp_norm"), &format!("{r}.mlp.net.0"), d);
        b.dense(&format!("{o}.mlp.fc1"), &format!("{r}.mlp.net.1"), d, f.prefix_mlp_dim);
        b.dense(&format!("{o}.mlp.fc2"), &format!("{r}.mlp.net.4"), f.prefix_mlp_dim, d);
    }
    b.layer_norm(&format!("{ours}.norm"), &format!("{rel}.temporal_mixer.norm"), d);
    b.layer_norm(&format!("{ours}.out_norm"), &format!("{rel}.out_norm"), d);
    let pred = format!("{dynamics}.predictor");
    b.layer_norm(&format!("{pred}.fusion_norm"), "predictor.action_fusion_norm", 3 * d);
    b.dense(
        &format!("{pred}.fusion_fc1"),
        "predictor.action_fusion_mlp.0",
        3 * d,
        f.fusion_hidden,
    );
    b.dense(
        &format!("{pred}.fusion_fc2"),
        "predictor.action_fusion_mlp.2",
        f.fusion_hidden,
        d,
    );
    let vi = f.value_inner();
    for i in 0..f.predictor_depth {
        let (o, r) = (
            format!("{pred}.blocks.{i}"),
            format!("predictor.transition_stack.layers.{i}"),
        );
        b.dense(&format!("{o}.modulation"), &format!("{r}.adaLN_modulation.1"), d, 6 * d);
        b.layer_norm(&format!("{o}.value_norm"), &format!("{r}.value_proj.norm"), d);
        b.linear(
            &format!("{o}.to_v"),
            &format!("{r}.value_proj.to_v"),
            d,
            vi,
            vec![vi, d],
            false,
        );
        b.dense(&format!("{o}.to_out"), &format!("{r}.value_proj.to_out.0"), vi, d);
        b.layer_norm(&format!("{o}.mlp_norm"), &format!("{r}.mlp.net.0"), d);
        b.dense(
            &format!("{o}.mlp.fc1"),
            &format!("{r}.mlp.net.1"),
            d,
            f.predictor_mlp_dim,
        );
        b.dense(
            &format!("{o}.mlp.fc2"),
            &format!("{r}.mlp.net.4"),
            f.predictor_mlp_dim,
            d,
        );
    }
    b.layer_norm(&format!("{pred}.norm"), "predictor.transition_stack.norm", d);
    b.projector(&format!("{dynamics}.pred_proj"), "pred_proj", d, c.projector_hidden, d);
}

/// `[rows, cols]` row-major -> `[cols, rows]`.
fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0f32; v.len()];
    for r in 0..rows {
        for (c, x) in v[r * cols..(r + 1) * cols].iter().enumerate() {
            out[c * rows + r] = *x;
        }
    }
    out
}

impl Entry {
    /// Our tensor from the LeWM source tensors (shapes already checked, all f32).
    pub fn to_ours(&self, sources: &[&[f32]]) -> HostTensor {
        let data = match self.layout {
            Layout::Same => sources[0].to_vec(),
            Layout::Transposed => {
                // PyTorch [out, rest...] -> [rest, out]
                let out = self.lewm_shape[0];
                transpose(sources[0], out, sources[0].len() / out)
            }
            Layout::QkvWeight => {
                let (inner, w) = (self.lewm_shape[0], self.lewm_shape[1]);
                let parts: Vec<Vec<f32>> = sources.iter().map(|s| transpose(s, inner, w)).collect();
                let mut out = Vec::with_capacity(3 * inner * w);
                for row in 0..w {
                    for part in &parts {
                        out.extend_from_slice(&part[row * inner..(row + 1) * inner]);
                    }
                }
                out
            }
            Layout::QkvBias => sources.concat(),
        };
        HostTensor::f32(self.ours_shape.clone(), data)
    }

    /// The LeWM tensor(s) of our tensor `v` (the inverse of [`Self::to_ours`]).
    pub fn to_lewm(&self, v: &[f32]) -> Vec<HostTensor> {
        let shaped = |data: Vec<f32>| HostTensor::f32(self.lewm_shape.clone(), data);
        match self.layout {
            Layout::Same => vec![shaped(v.to_vec())],
            Layout::Transposed => {
                let out = self.lewm_shape[0];
                vec![shaped(transpose(v, v.len() / out, out))]
            }
            Layout::QkvWeight => {
                let (inner, w) = (self.lewm_shape[0], self.lewm_shape[1]);
                (0..3)
                    .map(|part| {
                        let cols: Vec<f32> = (0..w)
                            .flat_map(|row| v[row * 3 * inner + part * inner..][..inner].to_vec())
                            .collect();
                        shaped(transpose(&cols, w, inner))
                    })
                    .collect()
            }
            Layout::QkvBias => v.chunks(v.len() / 3).map(|c| shaped(c.to_vec())).collect(),
        }
    }
}

/// The 0 we write for `num_batches_tracked`.
pub fn counter_tensor() -> HostTensor {
    HostTensor {
        shape: vec![],
        values: Values::I64(vec![0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_lewm_has_lewms_303_keys_and_parameter_count() {
        let c = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        let m = key_map(&c).unwrap();
        let keys: usize = m.entries.iter().map(|e| e.lewm.len()).sum::<usize>() + m.counters.len();
        assert_eq!(keys, 303);
        let stats = |e: &Entry| e.ours.ends_with("running_mean") || e.ours.ends_with("running_var");
        let params: usize = m
            .entries
            .iter()
            .filter(|e| !stats(e))
            .map(|e| e.ours_shape.iter().product::<usize>())
            .sum();
        assert_eq!(params, 18_034_478);
        let long = ModelConfig::preset("paper", ModelKind::Lewm, 2)
            .unwrap()
            .with_variant(Variant::LongAction)
            .unwrap();
        assert!(key_map(&long).is_none());
    }

    #[test]
    fn paper_fast_lewm_has_the_releases_keys_and_parameter_count() {
        // The release's paper-size JEPA: 349 state-dict keys (BatchNorm counters included),
        // 17,913,184 parameters.
        let c = ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap();
        let m = key_map(&c).unwrap();
        let keys: usize = m.entries.iter().map(|e| e.lewm.len()).sum::<usize>() + m.counters.len();
        assert_eq!(keys, 349);
        let stats = |e: &Entry| e.ours.ends_with("running_mean") || e.ours.ends_with("running_var");
        let params: usize = m
            .entries
            .iter()
            .filter(|e| !stats(e))
            .map(|e| e.ours_shape.iter().product::<usize>())
            .sum();
        assert_eq!(params, 17_913_184);
    }

    #[test]
    fn our_side_is_exactly_what_the_model_saves() {
        for (kind, variant) in [
            (ModelKind::Lewm, Variant::Full),
            (ModelKind::FastLewm, Variant::Full),
            (ModelKind::FastLewm, Variant::NoStateToken),
        ] {
            our_side_is_what_the_model_saves(
                ModelConfig::preset("tiny", kind, 2)
                    .unwrap()
                    .with_variant(variant)
                    .unwrap(),
            );
        }
    }

    fn our_side_is_what_the_model_saves(c: ModelConfig) {
        use burn::prelude::*;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        fastlewm_model::WorldModel::new(&c, &Device::flex())
            .unwrap()
            .save(&path)
            .unwrap();
        let saved = crate::tensors::read_safetensors(&path).unwrap();
        let m = key_map(&c).unwrap();
        let ours: std::collections::BTreeMap<String, Vec<usize>> = m
            .entries
            .iter()
            .map(|e| (e.ours.clone(), e.ours_shape.clone()))
            .collect();
        let want: std::collections::BTreeMap<String, Vec<usize>> =
            saved.into_iter().map(|(k, t)| (k, t.shape)).collect();
        assert_eq!(ours, want);
    }

    #[test]
    fn layouts_invert() {
        let e = Entry {
            ours: "a.qkv.weight".into(),
            ours_shape: vec![2, 6],
            lewm: vec!["q".into(), "k".into(), "v".into()],
            lewm_shape: vec![2, 2],
            layout: Layout::QkvWeight,
        };
        let (q, k, v) = ([1., 2., 3., 4.], [5., 6., 7., 8.], [9., 10., 11., 12.]);
        let ours = e.to_ours(&[&q, &k, &v]);
        // Row i of ours = input feature i: (q[:, i], k[:, i], v[:, i]).
        assert_eq!(
            ours.as_f32().unwrap(),
            [1., 3., 5., 7., 9., 11., 2., 4., 6., 8., 10., 12.]
        );
        let back = e.to_lewm(ours.as_f32().unwrap());
        assert_eq!(back[1].as_f32().unwrap(), k);
        let t = Entry {
            layout: Layout::Transposed,
            ours_shape: vec![3, 2],
            lewm_shape: vec![2, 3, 1],
            ..e
        };
        let w = [1., 2., 3., 4., 5., 6.];
        let ours = t.to_ours(&[&w]);
        assert_eq!(ours.as_f32().unwrap(), [1., 4., 2., 5., 3., 6.]);
        assert_eq!(t.to_lewm(ours.as_f32().unwrap())[0].as_f32().unwrap(), w);
    }
}
