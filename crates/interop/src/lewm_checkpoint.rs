//! Whole checkpoints in and out: a LeWM state dict (`weights.pt` or `.safetensors`) plus its
//! `config.json`, or a Fast-LeWM release checkpoint (`*_object.ckpt`, `*_weights.ckpt`, a
//! plain state dict; its config read from the shapes), becomes a run directory that `eval`,
//! `bench` and `openloop` load; a LeWM or Fast-LeWM run goes back to the original keys and
//! config layout.
//!
//! Every key is checked before anything is written: one error lists each missing, unexpected
//! and mis-shaped key.

use std::path::Path;

use fastlewm_data::ActionStats;
use fastlewm_data::replace::{Output, check_replaceable};
use fastlewm_model::{ModelConfig, WorldModel};
use fastlewm_train::run::RUN_FORMAT_VERSION;
use fastlewm_train::{RunConfig, RunDir, TrainConfig, cpu_device};

use crate::InteropError;
use crate::lewm_config::{lewm_config_from_model, model_config_from_lewm};
use crate::lewm_keys::{KeyMap, counter_tensor, key_map};
use crate::release_config::{is_release_state_dict, model_config_from_release, release_config_from_model};
use crate::tensors::{TensorMap, read_safetensors, write_safetensors};
use crate::torch_pt::{read_pt, write_pt};

/// A LeWM or Fast-LeWM-release state dict from `.safetensors` or a `torch.save` file (`.pt`,
/// `.pth`, `.ckpt`: a state dict, a Lightning checkpoint or a whole pickled module). Where keys
/// carry Lightning's `model.` prefix, those keys are the model (prefix removed) and the rest
/// are dropped, and ViT keys in the layout LeWM's
/// `load_weights.py` converts to (`encoder.layers.N.attention.q_proj`, ...) are read back
/// under their HF names.
pub fn read_lewm_weights(path: &Path) -> Result<TensorMap, InteropError> {
    let mut map = match path.extension().and_then(|e| e.to_str()) {
        Some("safetensors") => read_safetensors(path)?,
        _ => read_pt(path)?,
    };
    // A Lightning module's state dict: the world model under `model.`, beside the training
    // module's own buffers (the release's `sigreg.*`), which are not the model's.
    if map.keys().any(|k| k.starts_with("model.")) {
        map = map
            .into_iter()
            .filter_map(|(k, v)| k.strip_prefix("model.").map(|k| (k.to_string(), v)))
            .collect();
    }
    Ok(map.into_iter().map(|(k, v)| (hf_vit_name(&k), v)).collect())
}

/// The HF ViT name of a key in the `encoder.layers.N.*` layout (other keys unchanged).
fn hf_vit_name(key: &str) -> String {
    let Some(rest) = key.strip_prefix("encoder.layers.") else {
        return key.to_string();
    };
    let renames = [
        ("attention.q_proj", "attention.attention.query"),
        ("attention.k_proj", "attention.attention.key"),
        ("attention.v_proj", "attention.attention.value"),
        ("attention.o_proj", "attention.output.dense"),
        ("mlp.fc1", "intermediate.dense"),
        ("mlp.fc2", "output.dense"),
    ];
    let (layer, tail) = rest.split_once('.').unwrap_or((rest, ""));
    let tail = renames
        .iter()
        .find_map(|(from, to)| tail.strip_prefix(from).map(|t| format!("{to}{t}")))
        .unwrap_or_else(|| tail.to_string());
    format!("encoder.encoder.layer.{layer}.{tail}")
}

fn read_json(path: &Path) -> Result<serde_json::Value, InteropError> {
    let text = std::fs::read_to_string(path).map_err(|e| InteropError::file(path, e))?;
    serde_json::from_str(&text).map_err(|e| InteropError::file(path, format!("not valid JSON: {e}")))
}

/// Reads LeWM's `config.json` into our config (`frameskip` unless the file names one).
pub fn read_lewm_config(path: &Path, frameskip: usize) -> Result<ModelConfig, InteropError> {
    model_config_from_lewm(&read_json(path)?, frameskip).map_err(|m| InteropError::file(path, m))
}

/// The config of a checkpoint's state dict: a Fast-LeWM release one from its shapes (and
/// `config` where given), a LeWM one from its `config` (required).
pub fn checkpoint_config(
    weights: &Path,
    map: &TensorMap,
    config: Option<&Path>,
    frameskip: usize,
) -> Result<ModelConfig, InteropError> {
    if is_release_state_dict(map) {
        let value = config.map(read_json).transpose()?;
        let value = match value {
            // The caller's frameskip, unless the config names one.
            Some(mut v) if v.get("frameskip").is_none() && v.pointer("/wm/action_frame_skip").is_none() => {
                if let Some(o) = v.as_object_mut() {
                    o.insert("frameskip".into(), frameskip.into());
                }
                Some(v)
            }
            Some(v) => Some(v),
            None => Some(serde_json::json!({"frameskip": frameskip})),
        };
        model_config_from_release(map, value.as_ref()).map_err(|m| InteropError::file(config.unwrap_or(weights), m))
    } else {
        let config = config.ok_or_else(|| {
            InteropError::file(
                weights,
                "a LeWM state dict (no Fast-LeWM release keys): pass its config.json with --config",
            )
        })?;
        read_lewm_config(config, frameskip)
    }
}

fn lewm_map(c: &ModelConfig) -> Result<KeyMap, InteropError> {
    key_map(c).ok_or_else(|| {
        InteropError::Model(fastlewm_model::ModelError::InvalidConfig(format!(
            "{:?} {:?} has no checkpoint layout outside fastlewm (LeWM full; Fast-LeWM full, terminal-only, no-state-token)",
            c.kind, c.variant
        )))
    })
}

/// Our tensors (named as [`WorldModel::save`] names them) from a LeWM state dict, after checking
/// every key and shape against `c`. `source` names the file in errors.
pub fn lewm_to_ours(lewm: &TensorMap, c: &ModelConfig, source: &Path) -> Result<TensorMap, InteropError> {
    let map = lewm_map(c)?;
    let mut problems = Vec::new();
    let mut known = std::collections::BTreeSet::new();
    for e in &map.entries {
        for k in &e.lewm {
            known.insert(k.as_str());
            match lewm.get(k) {
                None => problems.push(format!("missing {k}")),
                Some(t) if t.shape != e.lewm_shape => {
                    problems.push(format!("{k} has shape {:?}, expected {:?}", t.shape, e.lewm_shape))
                }
                Some(t) if t.as_f32().is_none() => problems.push(format!("{k} is an integer tensor")),
                Some(_) => {}
            }
        }
    }
    known.extend(map.counters.iter().map(String::as_str));
    problems.extend(
        lewm.keys()
            .filter(|k| !known.contains(k.as_str()))
            .map(|k| format!("unexpected {k}")),
    );
    if !problems.is_empty() {
        return Err(InteropError::file(
            source,
            format!(
                "not a LeWM state dict for this config ({} problem{}): {}",
                problems.len(),
                if problems.len() == 1 { "" } else { "s" },
                problems.join("; ")
            ),
        ));
    }
    Ok(map
        .entries
        .iter()
        .map(|e| {
            let sources: Vec<&[f32]> = e.lewm.iter().map(|k| lewm[k].as_f32().unwrap()).collect();
            (e.ours.clone(), e.to_ours(&sources))
        })
        .collect())
}

/// LeWM's state dict from our tensors (the inverse of [`lewm_to_ours`]).
pub fn ours_to_lewm(ours: &TensorMap, c: &ModelConfig, source: &Path) -> Result<TensorMap, InteropError> {
    let map = lewm_map(c)?;
    let mut out = TensorMap::new();
    for e in &map.entries {
        let t = ours
            .get(&e.ours)
            .ok_or_else(|| InteropError::file(source, format!("missing {}", e.ours)))?;
        let v = t.as_f32().filter(|_| t.shape == e.ours_shape).ok_or_else(|| {
            InteropError::file(
                source,
                format!("{} has shape {:?}, expected {:?}", e.ours, t.shape, e.ours_shape),
            )
        })?;
        for (k, t) in e.lewm.iter().zip(e.to_lewm(v)) {
            out.insert(k.clone(), t);
        }
    }
    for k in &map.counters {
        out.insert(k.clone(), counter_tensor());
    }
    Ok(out)
}

/// What a run directory needs beyond the checkpoint: the env it plans in and the action
/// statistics the model's actions were z-scored with (LeWM checkpoints carry neither).
#[derive(Clone, Debug)]
pub struct RunContext {
    pub env: String,
    pub image_size: usize,
    pub action_stats: ActionStats,
    /// The dataset the statistics came from (recorded in `config.json`).
    pub dataset: String,
}

/// A directory beside `out` that becomes `out` on [`Staging::commit`] (and vanishes otherwise:
/// fastlewm-files).
struct Staging {
    inner: fastlewm_files::Staging,
}

impl Staging {
    /// `kind`: what `out` must already be for `force` to replace it.
    fn new(out: &Path, force: bool, kind: Output) -> Result<Self, InteropError> {
        check_replaceable(out, kind, force)?;
        let inner = fastlewm_files::Staging::dir(out).map_err(|e| InteropError::file(out, e))?;
        Ok(Staging { inner })
    }

    /// Where to write.
    fn path(&self) -> &Path {
        self.inner.path()
    }

    fn commit(self) -> Result<(), InteropError> {
        let out = self.inner.target().to_path_buf();
        self.inner.commit().map_err(|e| InteropError::file(&out, e))
    }
}

/// `fastlewm import-lewm`: a LeWM `weights` + `config`, or a Fast-LeWM release checkpoint
/// (`config` optional) -> run directory `out`. The written weights are loaded back into a
/// [`WorldModel`] before the directory gets its final name.
pub fn import_lewm(
    weights: &Path,
    config: Option<&Path>,
    frameskip: usize,
    ctx: &RunContext,
    out: &Path,
    force: bool,
) -> Result<RunConfig, InteropError> {
    let map = read_lewm_weights(weights)?;
    let model = checkpoint_config(weights, &map, config, frameskip)?;
    let described_by = config.unwrap_or(weights);
    if ctx.action_stats.dim() != model.action_dim {
        return Err(InteropError::file(
            described_by,
            format!(
                "the checkpoint takes {}-d actions (action block width / frameskip {}) but the dataset has {}-d actions",
                model.action_dim,
                model.frameskip,
                ctx.action_stats.dim()
            ),
        ));
    }
    if ctx.image_size != model.encoder.image_size {
        return Err(InteropError::file(
            described_by,
            format!(
                "the encoder takes {0} px frames but the dataset's are {1} px (import the dataset with --image-size {0})",
                model.encoder.image_size, ctx.image_size
            ),
        ));
    }
    let ours = lewm_to_ours(&map, &model, weights)?;
    let staging = Staging::new(out, force, Output::Run)?;
    let run = RunDir::new(staging.path());
    write_safetensors(&run.weights(), &ours)?;
    WorldModel::load(&model, &run.weights(), &cpu_device())?;
    // Not trained here: zero steps, the paper's other settings for the record.
    let train = TrainConfig::paper_defaults(128, 0, 0);
    let rc = RunConfig {
        format_version: RUN_FORMAT_VERSION,
        model,
        env: ctx.env.clone(),
        image_size: ctx.image_size,
        action_dim: ctx.action_stats.dim(),
        action_stats: ctx.action_stats.clone(),
        dataset: ctx.dataset.clone(),
        dataset_digest: None,
        simulator: None,
        train,
        created_by: format!(
            "fastlewm {} import-lewm {}",
            env!("CARGO_PKG_VERSION"),
            weights.display()
        ),
    };
    run.write_config(&rc)?;
    staging.commit()?;
    Ok(rc)
}

/// Files [`export_lewm`] writes into its output directory.
pub const EXPORT_FILES: [&str; 4] = ["weights.pt", "model.safetensors", "config.json", "action_stats.json"];

/// `fastlewm export-lewm`: a LeWM or Fast-LeWM run directory -> `out/` with the original's
/// state dict (LeWM's or the release's `jepa.JEPA` keys, as `weights.pt` and
/// `model.safetensors`), its config (LeWM's `config.json`, or the release's constructor
/// arguments) and the run's action statistics.
pub fn export_lewm(run_dir: &Path, out: &Path, force: bool) -> Result<RunConfig, InteropError> {
    let run = RunDir::new(run_dir);
    let rc = run.read_config()?;
    let config = match rc.model.kind {
        fastlewm_model::ModelKind::Lewm => lewm_config_from_model(&rc.model),
        fastlewm_model::ModelKind::FastLewm => release_config_from_model(&rc.model),
    }
    .map_err(|m| InteropError::file(&run.config(), m))?;
    let ours = read_safetensors(&run.weights())?;
    let lewm = ours_to_lewm(&ours, &rc.model, &run.weights())?;
    let staging = Staging::new(out, force, Output::Export(&EXPORT_FILES))?;
    write_pt(&staging.path().join(EXPORT_FILES[0]), &lewm)?;
    write_safetensors(&staging.path().join(EXPORT_FILES[1]), &lewm)?;
    let json = |v: &serde_json::Value| serde_json::to_string_pretty(v).expect("json serialises") + "\n";
    let cfg_path = staging.path().join(EXPORT_FILES[2]);
    std::fs::write(&cfg_path, json(&config)).map_err(|e| InteropError::file(&cfg_path, e))?;
    let stats = serde_json::json!({"env": rc.env, "action": rc.action_stats});
    let stats_path = staging.path().join(EXPORT_FILES[3]);
    std::fs::write(&stats_path, json(&stats)).map_err(|e| InteropError::file(&stats_path, e))?;
    staging.commit()?;
    Ok(rc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converted_vit_keys_read_back_under_hf_names() {
        let cases = [
            (
                "encoder.layers.3.attention.k_proj.weight",
                "encoder.encoder.layer.3.attention.attention.key.weight",
            ),
            (
                "encoder.layers.0.attention.o_proj.bias",
                "encoder.encoder.layer.0.attention.output.dense.bias",
            ),
            (
                "encoder.layers.11.mlp.fc2.weight",
                "encoder.encoder.layer.11.output.dense.weight",
            ),
            (
                "encoder.layers.2.layernorm_before.weight",
                "encoder.encoder.layer.2.layernorm_before.weight",
            ),
            ("predictor.pos_embedding", "predictor.pos_embedding"),
        ];
        for (from, to) in cases {
            assert_eq!(hf_vit_name(from), to);
        }
    }
}
