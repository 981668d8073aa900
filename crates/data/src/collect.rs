//! Dataset collection: run a data policy in an environment and write every step.

use std::path::PathBuf;

use fastlewm_env::{Env, RgbImage, make_env, make_policy};
use rayon::prelude::*;

use crate::writer::{DatasetSpec, DatasetWriter, Episode};
use crate::{DataError, Meta};

/// What to collect and where.
#[derive(Debug, Clone)]
pub struct CollectConfig {
    pub env: String,
    pub policy: String,
    pub episodes: usize,
    pub image_size: usize,
    pub seed: u64,
    /// Steps per episode at most; `None` = the env's default.
    pub max_steps: Option<usize>,
    /// Run every episode to `max_steps` instead of ending it at success.
    pub full_length: bool,
    pub out: PathBuf,
    pub overwrite: bool,
}

/// Frame sides `collect` accepts: below 8 px no preset's patch fits; above 1024 px (3 MB a
/// frame) a dataset of the protocol's size no longer fits a workstation (SWM's frames are 224).
pub const IMAGE_SIZES: std::ops::RangeInclusive<usize> = 8..=1024;

/// The shortest episode a dataset may hold: the protocol's goal lies
/// [`GOAL_OFFSET`](crate::protocol::GOAL_OFFSET) steps after its start, which is also longer
/// than every model's training clip (LeWM: 4 frames, Fast-LeWM: 6, at frameskip 5).
pub const MIN_EPISODE_STEPS: usize = crate::protocol::GOAL_OFFSET + 1;

/// Episodes simulated in parallel before being written in order.
const CHUNK: usize = 16;

/// A well-mixed per-episode seed, so episode `e` is the same whatever else is collected.
fn episode_seed(seed: u64, e: usize) -> u64 {
    let mut z = seed
        ^ (e as u64)
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add(0x632b_e59b_d9b4_e019);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Runs one episode: row t holds o_t, s_t and a_t; the episode ends at success (unless
/// `full_length`) or after `max_steps` actions, and its last row has a NaN action.
fn run_episode(cfg: &CollectConfig, e: usize, max_steps: usize) -> Result<Episode, DataError> {
    let err = |m: String| DataError::new(&cfg.out, m);
    let mut env = make_env(&cfg.env).map_err(|x| err(x.to_string()))?;
    let seed = episode_seed(cfg.seed, e);
    let mut policy = make_policy(&cfg.env, &cfg.policy, seed).map_err(|x| err(x.to_string()))?;
    env.reset(seed);
    policy.begin_episode(env.as_ref(), seed);
    let mut ep = Episode::default();
    let mut img = RgbImage::new(cfg.image_size, cfg.image_size);
    let a_dim = env.action_dim();
    loop {
        env.render_into(&mut img);
        ep.pixels.extend_from_slice(&img.data);
        ep.states.extend_from_slice(&env.state());
        ep.len += 1;
        if ep.len > max_steps {
            ep.actions.extend(std::iter::repeat_n(f32::NAN, a_dim));
            break;
        }
        let a = policy.act(env.as_ref());
        let info = env.step(&a).map_err(|x| err(format!("episode {e}: {x}")))?;
        ep.actions.extend_from_slice(&a);
        if info.success && !cfg.full_length {
            env.render_into(&mut img);
            ep.pixels.extend_from_slice(&img.data);
            ep.states.extend_from_slice(&env.state());
            ep.actions.extend(std::iter::repeat_n(f32::NAN, a_dim));
            ep.len += 1;
            break;
        }
    }
    Ok(ep)
}

/// Collects `cfg.episodes` episodes into a new dataset at `cfg.out`. `progress` is called
/// after each written chunk with (episodes done, frames done). The same config gives the
/// same bytes.
pub fn collect(cfg: &CollectConfig, mut progress: impl FnMut(usize, usize)) -> Result<Meta, DataError> {
    let probe: Box<dyn Env> = make_env(&cfg.env).map_err(|e| DataError::new(&cfg.out, e.to_string()))?;
    make_policy(&cfg.env, &cfg.policy, 0).map_err(|e| DataError::new(&cfg.out, e.to_string()))?;
    if cfg.episodes == 0 {
        return Err(DataError::new(&cfg.out, "0 episodes: collect at least 1"));
    }
    if !IMAGE_SIZES.contains(&cfg.image_size) {
        let s = cfg.image_size as f64;
        return Err(DataError::new(
            &cfg.out,
            format!(
                "frames of {} px ({:.1} MB each) are outside the {} to {} px fastlewm collects",
                cfg.image_size,
                s * s * 3.0 / 1e6,
                IMAGE_SIZES.start(),
                IMAGE_SIZES.end()
            ),
        ));
    }
    let max_steps = cfg.max_steps.unwrap_or_else(|| probe.max_episode_steps());
    if max_steps < MIN_EPISODE_STEPS {
        return Err(DataError::new(
            &cfg.out,
            format!(
                "episodes of at most {max_steps} steps are too short: the protocol's goal lies {} steps after its start, so episodes need at least {MIN_EPISODE_STEPS}",
                crate::protocol::GOAL_OFFSET
            ),
        ));
    }
    let spec = DatasetSpec {
        env: cfg.env.clone(),
        image_size: cfg.image_size,
        action_dim: probe.action_dim(),
        state_columns: probe
            .state_columns()
            .iter()
            .map(|c| (c.name.to_string(), c.width))
            .collect(),
        policy: cfg.policy.clone(),
        seed: cfg.seed,
        max_episode_steps: max_steps,
        simulator: probe.simulator().to_string(),
    };
    let mut writer = DatasetWriter::create(&cfg.out, spec, cfg.overwrite)?;
    let mut start = 0;
    while start < cfg.episodes {
        let end = (start + CHUNK).min(cfg.episodes);
        let eps: Vec<Episode> = (start..end)
            .into_par_iter()
            .map(|e| run_episode(cfg, e, max_steps))
            .collect::<Result<_, _>>()?;
        for ep in &eps {
            writer.append(ep)?;
        }
        start = end;
        progress(writer.meta().episodes, writer.meta().frames);
    }
    writer.finish()
}
