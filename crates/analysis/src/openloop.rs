//! Open-loop latent error (docs/model.md §6): from a true start frame and the real future actions,
//! predict latents up to t = 50 env steps without feedback and compare them with the encoded
//! ground-truth frames. Fast-LeWM (and Long-Action LeWM) reach t = 25 in one prediction and
//! t = 50 by chaining a second one from the predicted latent; LeWM rolls out 10 autoregressive
//! steps.

use serde::Serialize;

use fastlewm_data::{ActionStats, Dataset, FRAMESKIP};
use fastlewm_infer::PlanningModel;

use crate::fit::{LineFit, fit_line};

/// Which starts to use and how far to look.
#[derive(Debug, Clone, Copy)]
pub struct OpenLoopConfig {
    /// Env steps predicted ahead (a multiple of 25).
    pub horizon: usize,
    /// At most this many start rows in total.
    pub max_starts: usize,
    /// Starts within an episode are this many steps apart.
    pub start_stride: usize,
}

impl Default for OpenLoopConfig {
    fn default() -> Self {
        OpenLoopConfig {
            horizon: 50,
            max_starts: 256,
            start_stride: 25,
        }
    }
}

/// Error vs horizon for one model.
#[derive(Debug, Clone, Serialize)]
pub struct Curve {
    pub label: String,
    /// Env steps after the start.
    pub t: Vec<usize>,
    /// Mean over starts of the per-dimension mean squared latent error.
    pub mean: Vec<f64>,
    /// Standard deviation over starts.
    pub std: Vec<f64>,
    pub starts: usize,
    /// Least-squares line through (t, mean).
    pub fit: Option<LineFit>,
}

/// Start rows of `episodes` with `horizon` steps of future inside the episode.
pub fn start_rows(ds: &Dataset, episodes: &[usize], cfg: &OpenLoopConfig) -> Vec<usize> {
    let mut rows = Vec::new();
    for &e in episodes {
        let r = ds.episode_rows(e);
        let mut s = r.start;
        while s + cfg.horizon < r.end && rows.len() < cfg.max_starts {
            rows.push(s);
            s += cfg.start_stride.max(1);
        }
    }
    rows
}

/// Latents of dataset rows, encoded in chunks to bound memory.
fn encode_rows(model: &mut dyn PlanningModel, ds: &Dataset, rows: &[usize]) -> Result<Vec<f32>, String> {
    let mut out = Vec::with_capacity(rows.len() * model.latent_dim());
    for chunk in rows.chunks(64) {
        let frames: Vec<u8> = chunk.iter().flat_map(|&r| ds.frame(r).iter().copied()).collect();
        out.extend(model.encode(&frames, chunk.len()).map_err(|e| e.to_string())?);
    }
    Ok(out)
}

/// Open-loop predictions from `starts`: `latents` is [starts, steps, d] with `steps[j]` the
/// env step (after the start) that output j stands for; `truth` holds the encoded frames of
/// those rows in the same layout.
pub struct Rollout {
    pub steps: Vec<usize>,
    pub latents: Vec<f32>,
    pub truth: Vec<f32>,
    pub latent_dim: usize,
}

/// Predicts latents up to `cfg.horizon` env steps from every start with the real actions,
/// without feedback (the shared core of the error curves and the decoder strips).
pub fn rollout(
    model: &mut dyn PlanningModel,
    ds: &Dataset,
    stats: &ActionStats,
    starts: &[usize],
    cfg: &OpenLoopConfig,
) -> Result<Rollout, String> {
    let (d, a) = (model.latent_dim(), ds.action_dim());
    let block = FRAMESKIP * a;
    if model.block_dim() != block || model.image_size() != ds.image_size() {
        return Err(format!(
            "{}: the model takes {} px frames and {}-value blocks, the dataset has {} px and {}",
            ds.dir.display(),
            model.image_size(),
            model.block_dim(),
            ds.image_size(),
            block
        ));
    }
    if starts.is_empty() {
        return Err(format!(
            "{}: no held-out episode is longer than {} steps",
            ds.dir.display(),
            cfg.horizon
        ));
    }
    let (n, nblocks) = (starts.len(), cfg.horizon / FRAMESKIP);
    let z0 = encode_rows(model, ds, starts)?;
    let mut blocks = Vec::with_capacity(n * nblocks * block);
    for &s in starts {
        for r in s..s + cfg.horizon {
            let i = blocks.len();
            blocks.extend_from_slice(ds.action(r));
            stats.normalise(&mut blocks[i..]);
        }
    }
    // Predicted latents [n, outputs, d] and the env step each output stands for.
    let per = model.blocks_per_output();
    let (pred, steps): (Vec<f32>, Vec<usize>) = if model.model_calls_per_candidate(nblocks) > 1 && per == 1 {
        let p = model.predict(&z0, &blocks, n, nblocks).map_err(|e| e.to_string())?;
        (p, (1..=nblocks).map(|k| k * FRAMESKIP).collect())
    } else {
        let chunk = 5;
        let outs = chunk / per;
        let mut all = vec![0f32; n * (nblocks / per) * d];
        let mut anchor = z0.clone();
        for c in 0..nblocks / chunk {
            let part: Vec<f32> = (0..n)
                .flat_map(|i| {
                    blocks[(i * nblocks + c * chunk) * block..(i * nblocks + (c + 1) * chunk) * block].to_vec()
                })
                .collect();
            let p = model.predict(&anchor, &part, n, chunk).map_err(|e| e.to_string())?;
            for i in 0..n {
                for j in 0..outs {
                    let dst = (i * (nblocks / per) + c * outs + j) * d;
                    all[dst..dst + d].copy_from_slice(&p[(i * outs + j) * d..(i * outs + j + 1) * d]);
                }
            }
            anchor = (0..n)
                .flat_map(|i| p[(i * outs + outs - 1) * d..(i * outs + outs) * d].to_vec())
                .collect();
        }
        (all, (1..=nblocks / per).map(|k| k * per * FRAMESKIP).collect())
    };
    let targets: Vec<usize> = starts.iter().flat_map(|&s| steps.iter().map(move |t| s + t)).collect();
    let truth = encode_rows(model, ds, &targets)?;
    Ok(Rollout {
        steps,
        latents: pred,
        truth,
        latent_dim: d,
    })
}

/// The open-loop error curve of `model` on `starts`.
pub fn open_loop(
    model: &mut dyn PlanningModel,
    ds: &Dataset,
    stats: &ActionStats,
    starts: &[usize],
    cfg: &OpenLoopConfig,
    label: &str,
) -> Result<Curve, String> {
    let n = starts.len();
    let Rollout {
        steps,
        latents: pred,
        truth,
        latent_dim: d,
    } = rollout(model, ds, stats, starts, cfg)?;
    let k = steps.len();
    let (mut mean, mut std) = (vec![0f64; k], vec![0f64; k]);
    let err = |i: usize, j: usize| {
        let (p, q) = (&pred[(i * k + j) * d..][..d], &truth[(i * k + j) * d..][..d]);
        p.iter().zip(q).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>() / d as f64
    };
    for j in 0..k {
        let e: Vec<f64> = (0..n).map(|i| err(i, j)).collect();
        mean[j] = e.iter().sum::<f64>() / n as f64;
        std[j] = (e.iter().map(|v| (v - mean[j]).powi(2)).sum::<f64>() / n as f64).sqrt();
    }
    let x: Vec<f64> = steps.iter().map(|&t| t as f64).collect();
    Ok(Curve {
        label: label.to_string(),
        fit: fit_line(&x, &mean),
        t: steps,
        mean,
        std,
        starts: n,
    })
}

/// The curves as CSV: `label,t,mean,std,starts`.
pub fn to_csv(curves: &[Curve]) -> String {
    let mut s = String::from("label,t,mean,std,starts\n");
    for c in curves {
        for j in 0..c.t.len() {
            s += &format!("{},{},{},{},{}\n", c.label, c.t[j], c.mean[j], c.std[j], c.starts);
        }
    }
    s
}
