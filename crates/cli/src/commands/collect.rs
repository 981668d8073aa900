use std::path::PathBuf;
use std::time::Instant;

use fastlewm_data::{CollectConfig, collect};

use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Environment name (two-room).
    #[arg(long, default_value = "two-room")]
    env: String,
    /// Data policy (default: the env's own; two-room: expert, random; pusht: expert, weak,
    /// random; reacher: random).
    #[arg(long)]
    policy: Option<String>,
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
    /// Frames are rendered directly at this size (square).
    #[arg(long, default_value_t = 64)]
    image_size: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps per episode at most (default: the env's own).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Run every episode to the step limit instead of ending it at success, as OGBench's own
    /// data collection does (its oracle moves on to a new target after each placement).
    #[arg(long)]
    full_length: bool,
    /// Output dataset directory (must not exist unless --force).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing dataset at --out.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let policy = match a.policy {
        Some(p) => p,
        None => fastlewm_env::policy_names(&a.env).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?[0].into(),
    };
    let cfg = CollectConfig {
        env: a.env,
        policy,
        episodes: a.episodes,
        image_size: a.image_size,
        seed: a.seed,
        max_steps: a.max_steps,
        full_length: a.full_length,
        out: a.out,
        overwrite: a.force,
    };
    let pb = bar(cfg.episodes as u64, "episodes");
    let t0 = Instant::now();
    let meta = collect(&cfg, |eps, frames| {
        pb.set_position(eps as u64);
        pb.set_message(format!(
            "{frames} frames, {:.0} frames/s",
            frames as f64 / t0.elapsed().as_secs_f64()
        ));
    })?;
    pb.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "wrote {} ({} episodes, {} frames, {}x{} px) in {:.1} s ({:.0} frames/s)",
        cfg.out.display(),
        meta.episodes,
        meta.frames,
        meta.image_size,
        meta.image_size,
        secs,
        meta.frames as f64 / secs
    );
    Ok(())
}
