//! The Fast-LeWM release's checkpoints <-> our [`ModelConfig`].
//!
//! A released checkpoint (`*_object.ckpt`, `*_weights.ckpt`) carries no config file, so the
//! network is read from its tensors' shapes. Three facts are not in any shape and come from a
//! config when one is given, else from the release's `config/train/Fast-lewm.yaml`:
//!
//! ```text
//! ViT heads            encoder.num_attention_heads          else width / 64 (every HF ViT size)
//! prefix heads         action_encoder.transformer_heads     else inner width / 32
//!                      (or wm.action_prefix.transformer_heads, transformer_dim_head)
//! frameskip            frameskip / wm.action_frame_skip     else 5
//! ```
//!
//! and, for the record, `predictor.dropout` (0.1), `predictor.value_heads` / `value_dim_head`
//! (16 x 64; only their product is in the weights, and only it matters: the value-only
//! projection has no per-head operation) and `wm.dense_supervision.supervise_last_state_only`
//! (the terminal-only ablation, a training setting with the same network). The config may be
//! the release's training config as JSON (`wm`, `predictor` sections) or the constructor
//! arguments [`release_config_from_model`] writes (`encoder`, `action_encoder`, `predictor`,
//! `projector`, `pred_proj`), at the top level or under `release`.

use serde_json::{Value, json};

use fastlewm_model::config::{EncoderConfig, FastLewmConfig};
use fastlewm_model::{ModelConfig, ModelKind, Variant};

use crate::tensors::TensorMap;

/// The key only the release's action-prefix encoder has.
const RELEASE_MARKER: &str = "action_encoder.impl.token_proj.weight";

/// Whether `map` is a Fast-LeWM release state dict (else a LeWM one).
pub fn is_release_state_dict(map: &TensorMap) -> bool {
    map.contains_key(RELEASE_MARKER)
}

/// The shape of `key`, or an error naming it.
fn shape<'a>(map: &'a TensorMap, key: &str) -> Result<&'a [usize], String> {
    map.get(key)
        .map(|t| t.shape.as_slice())
        .ok_or_else(|| format!("missing {key}: not a Fast-LeWM release state dict"))
}

/// `[rows, cols]` of a 2-D weight.
fn matrix(map: &TensorMap, key: &str) -> Result<(usize, usize), String> {
    match shape(map, key)? {
        [r, c] => Ok((*r, *c)),
        s => Err(format!("{key} has shape {s:?}, expected a matrix")),
    }
}

/// How many numbered children `prefix.N.` the state dict has (0, 1, ... without gaps).
fn layers(map: &TensorMap, prefix: &str) -> usize {
    (0..)
        .take_while(|i| {
            let p = format!("{prefix}.{i}.");
            map.keys().any(|k| k.starts_with(&p))
        })
        .count()
}

/// The first of `pointers` that `config` (or its `release` section) holds as a number.
fn lookup(config: Option<&Value>, pointers: &[&str]) -> Option<f64> {
    let c = config?;
    let scopes = [Some(c), c.get("release")];
    pointers
        .iter()
        .find_map(|p| scopes.iter().flatten().find_map(|s| s.pointer(p)?.as_f64()))
}

fn count(config: Option<&Value>, pointers: &[&str]) -> Result<Option<usize>, String> {
    match lookup(config, pointers) {
        None => Ok(None),
        Some(x) if x >= 1.0 && x.fract() == 0.0 => Ok(Some(x as usize)),
        Some(x) => Err(format!(
            "{} is {x}, not a positive integer",
            pointers[0].trim_start_matches('/')
        )),
    }
}

/// `total / per` when it divides; else an error telling which config field would settle it.
fn heads(total: usize, per: usize, what: &str, field: &str) -> Result<usize, String> {
    if total.is_multiple_of(per) {
        Ok(total / per)
    } else {
        Err(format!(
            "{what} is {total} wide, not a multiple of the release's {per}-wide heads: pass a config naming {field}"
        ))
    }
}

/// Our config for the release state dict `map`, with `config` for what shapes cannot say.
/// Errors are one line naming the tensor or field.
pub fn model_config_from_release(map: &TensorMap, config: Option<&Value>) -> Result<ModelConfig, String> {
    let (width, three, p, p2) = match shape(map, "encoder.embeddings.patch_embeddings.projection.weight")? {
        [w, c, p, q] => (*w, *c, *p, *q),
        s => {
            return Err(format!(
                "encoder.embeddings.patch_embeddings.projection.weight has shape {s:?}"
            ));
        }
    };
    if three != 3 || p != p2 {
        return Err(format!(
            "the patch embedding takes {three} channels in {p}x{p2} patches: ours takes RGB square patches"
        ));
    }
    let tokens = match shape(map, "encoder.embeddings.position_embeddings")? {
        [1, n, w] if *w == width => *n,
        s => return Err(format!("encoder.embeddings.position_embeddings has shape {s:?}")),
    };
    let side = (1..=tokens).find(|s| s * s + 1 >= tokens).unwrap_or(0);
    if side * side + 1 != tokens {
        return Err(format!(
            "{tokens} position embeddings are not a class token and a square patch grid"
        ));
    }
    let depth = layers(map, "encoder.encoder.layer");
    let (mlp_dim, _) = matrix(map, "encoder.encoder.layer.0.intermediate.dense.weight")?;
    let vit_heads = match count(config, &["/encoder/num_attention_heads"])? {
        Some(h) => h,
        None => heads(width, 64, "the ViT", "encoder.num_attention_heads")?,
    };
    let layer_norm_eps = lookup(config, &["/encoder/layer_norm_eps"]).unwrap_or(1e-12);
    let (projector_hidden, proj_in) = matrix(map, "projector.net.0.weight")?;
    let (d, _) = matrix(map, "projector.net.3.weight")?;
    if proj_in != width {
        return Err(format!(
            "projector.net.0.weight takes {proj_in} inputs, not the ViT width {width}"
        ));
    }

    let rel = "action_encoder.impl";
    let (token_dim, block) = matrix(map, &format!("{rel}.token_proj.weight"))?;
    let frameskip = count(config, &["/frameskip", "/wm/action_frame_skip"])?.unwrap_or(5);
    if !block.is_multiple_of(frameskip) {
        return Err(format!(
            "{rel}.token_proj.weight takes {block} inputs, not a multiple of the frameskip {frameskip} (pass a config naming frameskip)"
        ));
    }
    let (token_hidden, _) = matrix(map, &format!("{rel}.embed.0.weight"))?;
    let latent = map.contains_key(&format!("{rel}.latent_proj.0.weight"));
    let latent_hidden = if latent {
        matrix(map, &format!("{rel}.latent_proj.0.weight"))?.0
    } else {
        4 * d
    };
    let mixer = format!("{rel}.temporal_mixer.layers");
    let (qkv, _) = matrix(map, &format!("{mixer}.0.attn.to_qkv.weight"))?;
    let prefix_inner = qkv / 3;
    let prefix_heads = match (
        count(
            config,
            &[
                "/action_encoder/transformer_heads",
                "/wm/action_prefix/transformer_heads",
            ],
        )?,
        count(
            config,
            &[
                "/action_encoder/transformer_dim_head",
                "/wm/action_prefix/transformer_dim_head",
            ],
        )?,
    ) {
        (Some(h), _) => h,
        (None, Some(dh)) => heads(
            prefix_inner,
            dh,
            "the prefix attention",
            "action_encoder.transformer_heads",
        )?,
        (None, None) => heads(
            prefix_inner,
            32,
            "the prefix attention",
            "action_encoder.transformer_heads",
        )?,
    };
    if !prefix_inner.is_multiple_of(prefix_heads) {
        return Err(format!(
            "the prefix attention is {prefix_inner} wide, which {prefix_heads} heads do not divide"
        ));
    }
    let (prefix_mlp_dim, _) = matrix(map, &format!("{mixer}.0.mlp.net.1.weight"))?;
    let (fusion_hidden, _) = matrix(map, "predictor.action_fusion_mlp.0.weight")?;
    let stack = "predictor.transition_stack.layers";
    let (value_inner, _) = matrix(map, &format!("{stack}.0.value_proj.to_v.weight"))?;
    let (value_heads, value_head_dim) = match count(config, &["/predictor/value_heads"])? {
        Some(h) if value_inner.is_multiple_of(h) => (h, value_inner / h),
        _ if value_inner.is_multiple_of(64) => (value_inner / 64, 64),
        _ => (1, value_inner),
    };
    let (predictor_mlp_dim, _) = matrix(map, &format!("{stack}.0.mlp.net.1.weight"))?;

    let mut c = ModelConfig::preset("paper", ModelKind::FastLewm, block / frameskip).map_err(|e| e.to_string())?;
    c.preset = "release-import".into();
    c.frameskip = frameskip;
    c.latent_dim = d;
    c.projector_hidden = projector_hidden;
    if let Some(p) = lookup(config, &["/predictor/dropout"]) {
        c.dropout = p;
    }
    c.encoder = EncoderConfig {
        image_size: side * p,
        patch_size: p,
        width,
        depth,
        heads: vit_heads,
        mlp_dim,
        layer_norm_eps,
    };
    c.fast = FastLewmConfig {
        token_dim,
        token_hidden,
        latent_hidden,
        prefix_depth: layers(map, &mixer),
        prefix_heads,
        prefix_head_dim: prefix_inner / prefix_heads,
        prefix_mlp_dim,
        fusion_hidden,
        predictor_depth: layers(map, stack),
        value_heads,
        value_head_dim,
        predictor_mlp_dim,
    };
    let terminal = config
        .and_then(|v| v.pointer("/wm/dense_supervision/supervise_last_state_only"))
        .and_then(Value::as_bool)
        .unwrap_or(false);
    c.variant = match (latent, terminal) {
        (false, _) => Variant::NoStateToken,
        (true, true) => Variant::TerminalOnly,
        (true, false) => Variant::Full,
    };
    c.validate().map_err(|e| e.to_string())?;
    Ok(c)
}

/// The release's constructor arguments for one of our Fast-LeWM configs (the sections train.py
/// passes to `ViTConfig`, `Embedder`, `ARPredictor` and the two `MLP`s), which
/// [`model_config_from_release`] reads back.
pub fn release_config_from_model(c: &ModelConfig) -> Result<Value, String> {
    if c.kind != ModelKind::FastLewm || c.variant == Variant::LongAction {
        return Err(format!(
            "only Fast-LeWM (full, terminal-only, no-state-token) has the release's layout; this run is {:?} {:?}",
            c.kind, c.variant
        ));
    }
    let (d, e, f) = (c.latent_dim, &c.encoder, &c.fast);
    if f.latent_hidden != 4 * d && c.variant != Variant::NoStateToken {
        return Err(format!(
            "the latent token's hidden width {} is not 4 x {d}: the release fixes it so",
            f.latent_hidden
        ));
    }
    if !f.token_hidden.is_multiple_of(d) {
        return Err(format!(
            "the action tokens' hidden width {} is not a multiple of {d} (the release's mlp_scale)",
            f.token_hidden
        ));
    }
    let mlp = |input: usize| json!({"input_dim": input, "output_dim": d, "hidden_dim": c.projector_hidden});
    Ok(json!({
        "format": "fast-lewm release constructor arguments",
        "action_dim": c.action_dim,
        "frameskip": c.frameskip,
        "encoder": {
            "hidden_size": e.width,
            "num_hidden_layers": e.depth,
            "num_attention_heads": e.heads,
            "intermediate_size": e.mlp_dim,
            "image_size": e.image_size,
            "patch_size": e.patch_size,
            "layer_norm_eps": e.layer_norm_eps,
        },
        "action_encoder": {
            "input_dim": c.action_block_dim(),
            "emb_dim": d,
            "use_positional_encoding": true,
            "temporal_mixer_type": "transformer",
            "smoothed_dim": f.token_dim,
            "mlp_scale": f.token_hidden / d,
            "transformer_depth": f.prefix_depth,
            "transformer_heads": f.prefix_heads,
            "transformer_dim_head": f.prefix_head_dim,
            "transformer_mlp_dim": f.prefix_mlp_dim,
            "use_latent_condition": c.variant != Variant::NoStateToken,
            "latent_dim": d,
        },
        // Hidden width D (train.py passes the ViT width, equal to D at the paper's size): the
        // release then adds no input or condition projection, as ours has none.
        "predictor": {
            "input_dim": d,
            "hidden_dim": d,
            "output_dim": d,
            "depth": f.predictor_depth,
            "value_heads": f.value_heads,
            "mlp_dim": f.predictor_mlp_dim,
            "value_dim_head": f.value_head_dim,
            "dropout": c.dropout,
            "emb_dropout": 0.0,
            "action_fusion_hidden_dim": f.fusion_hidden,
            "action_fusion_zero_init": true,
            "token_processing": "batch",
        },
        "projector": mlp(e.width),
        "pred_proj": mlp(d),
        "wm": {"dense_supervision": {"supervise_last_state_only": c.variant == Variant::TerminalOnly}},
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lewm_keys::key_map;
    use crate::tensors::HostTensor;

    /// A zero state dict with the release's keys and shapes for `c`.
    fn release_map(c: &ModelConfig) -> TensorMap {
        let m = key_map(c).unwrap();
        let mut out = TensorMap::new();
        for e in &m.entries {
            for k in &e.lewm {
                let n = e.lewm_shape.iter().product();
                out.insert(k.clone(), HostTensor::f32(e.lewm_shape.clone(), vec![0.0; n]));
            }
        }
        out
    }

    #[test]
    fn the_paper_release_reads_back_as_the_paper_preset_without_a_config() {
        for variant in [Variant::Full, Variant::NoStateToken] {
            let mut paper = ModelConfig::preset("paper", ModelKind::FastLewm, 2)
                .unwrap()
                .with_variant(variant)
                .unwrap();
            let got = model_config_from_release(&release_map(&paper), None).unwrap();
            paper.preset = "release-import".into();
            assert_eq!(got, paper, "{variant:?}");
        }
    }

    #[test]
    fn the_written_config_reads_back_exactly() {
        let mut c = ModelConfig::preset("tiny", ModelKind::FastLewm, 3)
            .unwrap()
            .with_variant(Variant::TerminalOnly)
            .unwrap();
        // The release fixes the latent token's width at 4 D; the fields Fast-LeWM does not use
        // come from the paper preset on import.
        c.fast.latent_hidden = 4 * c.latent_dim;
        c.frameskip = 4;
        let paper = ModelConfig::preset("paper", ModelKind::FastLewm, 3).unwrap();
        (c.action_embedder, c.lewm) = (paper.action_embedder, paper.lewm);
        let v = release_config_from_model(&c).unwrap();
        let got = model_config_from_release(&release_map(&c), Some(&v)).unwrap();
        c.preset = "release-import".into();
        assert_eq!(got, c);
    }

    #[test]
    fn what_shapes_cannot_say_is_asked_for_by_name() {
        let mut c = ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap();
        c.encoder.width = 200;
        c.encoder.heads = 4;
        c.latent_dim = 200;
        let e = model_config_from_release(&release_map(&c), None).unwrap_err();
        assert!(e.contains("encoder.num_attention_heads"), "{e}");
        let v = json!({"release": {"encoder": {"num_attention_heads": 4}}});
        assert_eq!(
            model_config_from_release(&release_map(&c), Some(&v))
                .unwrap()
                .encoder
                .heads,
            4
        );
        let mut map = release_map(&ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap());
        map.remove("predictor.action_fusion_mlp.0.weight");
        let e = model_config_from_release(&map, None).unwrap_err();
        assert!(e.contains("missing predictor.action_fusion_mlp.0.weight"), "{e}");
        let v = json!({"wm": {"action_frame_skip": 3}});
        let e = model_config_from_release(
            &release_map(&ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap()),
            Some(&v),
        )
        .unwrap_err();
        assert!(e.contains("frameskip 3"), "{e}");
    }

    #[test]
    fn only_fast_lewm_has_the_release_layout() {
        let lewm = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        assert!(release_config_from_model(&lewm).unwrap_err().contains("only Fast-LeWM"));
        let long = ModelConfig::preset("paper", ModelKind::FastLewm, 2)
            .unwrap()
            .with_variant(Variant::LongAction);
        if let Ok(long) = long {
            assert!(release_config_from_model(&long).is_err());
        }
    }
}
