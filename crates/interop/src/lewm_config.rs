//! LeWM's model config (the `config.json` released beside `weights.pt`, i.e. the resolved
//! `config/train/model/lewm.yaml`) <-> our [`ModelConfig`].
//!
//! Fields read (anything else is ignored; `_target_` entries are allowed):
//!
//! ```text
//! encoder.size            tiny | small | base (HF ViT widths 192/384/768, 12 layers, 3/6/12 heads)
//! encoder.patch_size      patch side
//! encoder.image_size      input side
//! encoder.hidden_size, num_hidden_layers, num_attention_heads, intermediate_size
//!                         optional HF ViTConfig overrides of the `size` defaults
//! predictor.num_frames    history (learned positions)
//! predictor.depth, heads, dim_head, mlp_dim, dropout
//! predictor.input_dim = hidden_dim = output_dim = embed dim D (else refused)
//! action_encoder.input_dim = frameskip * A, emb_dim = D, smoothed_dim (10), mlp_scale (4)
//! projector.input_dim = ViT width, hidden_dim, output_dim = D
//! pred_proj.input_dim = output_dim = D, hidden_dim = projector's hidden (else refused)
//! ```
//!
//! The whole training config (with the model under `model`) is accepted too; there
//! `data.dataset.frameskip` gives the frameskip. Otherwise it is the caller's (default 5).

use serde_json::{Value, json};

use fastlewm_model::config::{ActionEmbedderConfig, EncoderConfig, LewmConfig};
use fastlewm_model::{ModelConfig, ModelKind};

/// HF ViT sizes by name: (width, depth, heads).
fn vit_size(name: &str) -> Option<(usize, usize, usize)> {
    Some(match name {
        "tiny" => (192, 12, 3),
        "small" => (384, 12, 6),
        "base" => (768, 12, 12),
        _ => return None,
    })
}

fn size_name(width: usize, depth: usize, heads: usize) -> Option<&'static str> {
    ["tiny", "small", "base"]
        .into_iter()
        .find(|n| vit_size(n) == Some((width, depth, heads)))
}

/// Reads `section.field` as a positive integer.
fn int(v: &Value, section: &str, field: &str) -> Result<Option<usize>, String> {
    match v.get(section).and_then(|s| s.get(field)) {
        None | Some(Value::Null) => Ok(None),
        Some(x) => x
            .as_u64()
            .filter(|n| *n > 0)
            .map(|n| Some(n as usize))
            .ok_or_else(|| format!("{section}.{field} is {x}, not a positive integer (is the config resolved?)")),
    }
}

fn need(v: &Value, section: &str, field: &str) -> Result<usize, String> {
    int(v, section, field)?.ok_or_else(|| format!("{section}.{field} is missing"))
}

/// Our config for a LeWM model config. `frameskip` is used unless the config names one.
/// Errors are one line naming the field our model cannot express.
pub fn model_config_from_lewm(config: &Value, frameskip: usize) -> Result<ModelConfig, String> {
    let frameskip = config
        .pointer("/data/dataset/frameskip")
        .and_then(Value::as_u64)
        .map_or(frameskip, |f| f as usize);
    let m = config
        .get("model")
        .filter(|m| m.get("predictor").is_some())
        .unwrap_or(config);
    for section in ["encoder", "predictor", "action_encoder", "projector", "pred_proj"] {
        if !m.get(section).is_some_and(Value::is_object) {
            return Err(format!("no `{section}` section: not a LeWM model config"));
        }
    }
    let size = m.pointer("/encoder/size").and_then(Value::as_str).unwrap_or("tiny");
    let (w0, d0, h0) = vit_size(size).ok_or_else(|| format!("encoder.size `{size}` is not tiny, small or base"))?;
    let width = int(m, "encoder", "hidden_size")?.unwrap_or(w0);
    let encoder = EncoderConfig {
        image_size: need(m, "encoder", "image_size")?,
        patch_size: need(m, "encoder", "patch_size")?,
        width,
        depth: int(m, "encoder", "num_hidden_layers")?.unwrap_or(d0),
        heads: int(m, "encoder", "num_attention_heads")?.unwrap_or(h0),
        mlp_dim: int(m, "encoder", "intermediate_size")?.unwrap_or(4 * width),
        layer_norm_eps: 1e-12,
    };
    let d = need(m, "predictor", "input_dim")?;
    for (section, field) in [
        ("predictor", "hidden_dim"),
        ("predictor", "output_dim"),
        ("action_encoder", "emb_dim"),
        ("projector", "output_dim"),
        ("pred_proj", "input_dim"),
        ("pred_proj", "output_dim"),
    ] {
        if let Some(v) = int(m, section, field)?
            && v != d
        {
            return Err(format!(
                "{section}.{field} = {v} differs from predictor.input_dim = {d}: our LeWM has one embed width"
            ));
        }
    }
    let proj_in = int(m, "projector", "input_dim")?.unwrap_or(width);
    if proj_in != width {
        return Err(format!("projector.input_dim = {proj_in} is not the ViT width {width}"));
    }
    let hidden = need(m, "projector", "hidden_dim")?;
    let pred_hidden = int(m, "pred_proj", "hidden_dim")?.unwrap_or(hidden);
    if pred_hidden != hidden {
        return Err(format!(
            "pred_proj.hidden_dim = {pred_hidden} differs from projector.hidden_dim = {hidden}: ours share one width"
        ));
    }
    let action_in = need(m, "action_encoder", "input_dim")?;
    if frameskip == 0 || !action_in.is_multiple_of(frameskip) {
        return Err(format!(
            "action_encoder.input_dim = {action_in} is not a multiple of the frameskip {frameskip}"
        ));
    }
    let mlp_scale = int(m, "action_encoder", "mlp_scale")?.unwrap_or(4);
    let lewm = LewmConfig {
        depth: need(m, "predictor", "depth")?,
        heads: need(m, "predictor", "heads")?,
        head_dim: int(m, "predictor", "dim_head")?.unwrap_or(64),
        mlp_dim: need(m, "predictor", "mlp_dim")?,
    };
    let mut c = ModelConfig::preset("paper", ModelKind::Lewm, action_in / frameskip).map_err(|e| e.to_string())?;
    c.preset = "lewm-import".into();
    c.frameskip = frameskip;
    c.history = need(m, "predictor", "num_frames")?;
    c.latent_dim = d;
    c.projector_hidden = hidden;
    c.dropout = m.pointer("/predictor/dropout").and_then(Value::as_f64).unwrap_or(0.0);
    c.encoder = encoder;
    c.action_embedder = ActionEmbedderConfig {
        bottleneck: int(m, "action_encoder", "smoothed_dim")?.unwrap_or(10),
        hidden: mlp_scale * d,
    };
    c.lewm = lewm;
    c.validate().map_err(|e| e.to_string())?;
    Ok(c)
}

/// LeWM's model config for one of our LeWM configs (the layout `load_weights.py` reads).
pub fn lewm_config_from_model(c: &ModelConfig) -> Result<Value, String> {
    if c.kind != ModelKind::Lewm || c.variant != fastlewm_model::Variant::Full {
        return Err(format!(
            "only LeWM (variant full) has a LeWM layout; this run is {:?} {:?}",
            c.kind, c.variant
        ));
    }
    let d = c.latent_dim;
    if !c.action_embedder.hidden.is_multiple_of(d) {
        return Err(format!(
            "action embedder hidden {} is not a multiple of the embed dim {d} (LeWM's mlp_scale)",
            c.action_embedder.hidden
        ));
    }
    let e = &c.encoder;
    let mut encoder = json!({
        "size": size_name(e.width, e.depth, e.heads).unwrap_or("tiny"),
        "patch_size": e.patch_size,
        "image_size": e.image_size,
        "pretrained": false,
        "use_mask_token": false,
    });
    if size_name(e.width, e.depth, e.heads).is_none() || e.mlp_dim != 4 * e.width {
        let o = encoder.as_object_mut().unwrap();
        o.insert("hidden_size".into(), json!(e.width));
        o.insert("num_hidden_layers".into(), json!(e.depth));
        o.insert("num_attention_heads".into(), json!(e.heads));
        o.insert("intermediate_size".into(), json!(e.mlp_dim));
    }
    let mlp = |input: usize| json!({"input_dim": input, "output_dim": d, "hidden_dim": c.projector_hidden});
    Ok(json!({
        "embed_dim": d,
        "history_size": c.history,
        "frameskip": c.frameskip,
        "encoder": encoder,
        "predictor": {
            "num_frames": c.history,
            "depth": c.lewm.depth,
            "heads": c.lewm.heads,
            "mlp_dim": c.lewm.mlp_dim,
            "input_dim": d,
            "hidden_dim": d,
            "output_dim": d,
            "dim_head": c.lewm.head_dim,
            "dropout": c.dropout,
            "emb_dropout": 0.0,
        },
        "action_encoder": {
            "input_dim": c.action_block_dim(),
            "smoothed_dim": c.action_embedder.bottleneck,
            "emb_dim": d,
            "mlp_scale": c.action_embedder.hidden / d,
        },
        "projector": mlp(e.width),
        "pred_proj": mlp(d),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// LeWM's released PushT-style config (paper sizes).
    fn released() -> Value {
        json!({
            "encoder": {"size": "tiny", "patch_size": 14, "image_size": 224},
            "predictor": {"_target_": "module.ARPredictor", "num_frames": 3, "depth": 6, "heads": 16,
                "mlp_dim": 2048, "input_dim": 192, "hidden_dim": 192, "output_dim": 192, "dim_head": 64,
                "dropout": 0.1, "emb_dropout": 0.0},
            "action_encoder": {"_target_": "module.Embedder", "input_dim": 10, "emb_dim": 192},
            "projector": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048},
            "pred_proj": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048}
        })
    }

    #[test]
    fn released_config_is_the_paper_lewm() {
        let c = model_config_from_lewm(&released(), 5).unwrap();
        let mut paper = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
        paper.preset = "lewm-import".into();
        assert_eq!(c, paper);
        let back = model_config_from_lewm(&lewm_config_from_model(&c).unwrap(), 5).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn inexpressible_configs_are_refused_naming_the_field() {
        let mut v = released();
        v["predictor"]["hidden_dim"] = json!(256);
        let e = model_config_from_lewm(&v, 5).unwrap_err();
        assert!(e.contains("predictor.hidden_dim"), "{e}");
        let mut v = released();
        v["encoder"]["image_size"] = json!("${img_size}");
        assert!(
            model_config_from_lewm(&v, 5)
                .unwrap_err()
                .contains("encoder.image_size")
        );
        let mut v = released();
        v["action_encoder"]["input_dim"] = json!(12);
        assert!(model_config_from_lewm(&v, 5).unwrap_err().contains("frameskip"));
        let v = json!({"encoder": {}});
        assert!(model_config_from_lewm(&v, 5).unwrap_err().contains("predictor"));
    }

    #[test]
    fn only_full_lewm_has_a_lewm_layout() {
        let fast = ModelConfig::preset("tiny", ModelKind::FastLewm, 2).unwrap();
        assert!(lewm_config_from_model(&fast).unwrap_err().contains("only LeWM"));
        let long = ModelConfig::preset("tiny", ModelKind::Lewm, 2)
            .unwrap()
            .with_variant(fastlewm_model::Variant::LongAction)
            .unwrap();
        assert!(lewm_config_from_model(&long).is_err());
        // A tiny LeWM (ViT 96 wide, 2 layers) writes its sizes explicitly and reads back.
        let tiny = ModelConfig::preset("tiny", ModelKind::Lewm, 2).unwrap();
        let v = lewm_config_from_model(&tiny).unwrap();
        assert_eq!(v["encoder"]["hidden_size"], 96);
        let mut back = model_config_from_lewm(&v, 5).unwrap();
        back.preset = "tiny".into();
        back.dropout = tiny.dropout;
        assert_eq!(
            (back.encoder.clone(), back.lewm.clone()),
            (tiny.encoder.clone(), tiny.lewm.clone())
        );
        assert_eq!(back.action_embedder, tiny.action_embedder);
    }

    #[test]
    fn training_config_nests_the_model_and_names_the_frameskip() {
        let v = json!({"model": released(), "data": {"dataset": {"frameskip": 2}}});
        let c = model_config_from_lewm(&v, 5).unwrap();
        assert_eq!((c.frameskip, c.action_dim), (2, 5));
    }
}
