//! `fastlewm decode`: train a conv decoder on each run's frozen latents, then draw image
//! strips of ground truth vs the decoded reconstruction and decoded open-loop prediction of
//! every run at several horizons, for a few held-out episodes.

use std::path::PathBuf;

use fastlewm_analysis::canvas::write_png;
use fastlewm_analysis::{OpenLoopConfig, rollout};
use fastlewm_data::{Dataset, split_episodes};
use fastlewm_decoder::{DecoderConfig, FitConfig, FitReport, StripRow, fit::Pairs, fit_decoder, render_strips};
use rand::SeedableRng;
use rand::seq::SliceRandom;

use crate::commands::eval::write_json;
use crate::engine::load_run_for;
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Run directories (repeat the flag: e.g. a LeWM and a Fast-LeWM run); each gets its own decoder.
    #[arg(long, required = true)]
    pub run: Vec<PathBuf>,
    #[arg(long)]
    pub data: PathBuf,
    /// Held-out episodes to draw (one PNG each).
    #[arg(long, default_value_t = 3)]
    pub episodes: usize,
    /// Env steps after the start shown as columns (multiples of 5, at most 50).
    #[arg(long, value_delimiter = ',', default_value = "5,10,25,50")]
    pub horizons: Vec<usize>,
    /// Training frames for the decoder (from the run's training episodes).
    #[arg(long, default_value_t = 4096)]
    pub frames: usize,
    #[arg(long, default_value_t = 600)]
    pub steps: usize,
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pixels per frame pixel in the PNG.
    #[arg(long, default_value_t = 2)]
    pub scale: usize,
    #[arg(long, default_value = "results/decode")]
    pub out: PathBuf,
    #[command(flatten)]
    pub engine: crate::engine::EngineChoice,
}

/// What `decode.json` records per run.
#[derive(serde::Serialize)]
struct RunReport {
    run: String,
    label: String,
    decoder: FitReport,
}

fn sample_rows(ds: &Dataset, episodes: &[usize], max: usize, seed: u64) -> Vec<usize> {
    let mut rows: Vec<usize> = episodes.iter().flat_map(|&e| ds.episode_rows(e)).collect();
    rows.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    rows.truncate(max);
    rows.sort_unstable();
    rows
}

fn frames_of(ds: &Dataset, rows: &[usize]) -> Vec<u8> {
    rows.iter().flat_map(|&r| ds.frame(r).iter().copied()).collect()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = a.run.iter().map(|r| r.as_path()).chain([a.data.as_path()]).collect();
    fastlewm_data::replace::check_outside(&a.out, &inputs)?;
    let ds = Dataset::open(&a.data)?;
    let s = ds.image_size();
    DecoderConfig::new(1, s).map_err(|e| anyhow::anyhow!("{}: {e}", a.data.display()))?;
    let horizon = a.horizons.iter().copied().max().unwrap_or(0);
    anyhow::ensure!(
        !a.horizons.is_empty() && horizon <= 50 && a.horizons.iter().all(|h| *h > 0 && h % 5 == 0),
        "--horizons: multiples of 5 in 5..=50, got {:?}",
        a.horizons
    );
    let cfg = OpenLoopConfig {
        horizon: 50,
        max_starts: a.episodes,
        start_stride: usize::MAX / 2,
    };
    let columns: Vec<String> = std::iter::once("t=0".to_string())
        .chain(a.horizons.iter().map(|h| format!("t={h}")))
        .collect();
    let mut starts = Vec::new();
    let mut rows_per_episode: Vec<Vec<StripRow>> = Vec::new();
    let mut reports = Vec::new();
    for (i, run_dir) in a.run.iter().enumerate() {
        let loaded = load_run_for(run_dir, a.engine, &ds)?;
        let (run, mut model, device) = (loaded.run, loaded.model, loaded.device);
        let (train_eps, val_eps) = split_episodes(ds.episodes(), run.train.val_fraction, run.train.seed);
        if i == 0 {
            starts = fastlewm_analysis::start_rows(&ds, &val_eps, &cfg);
            anyhow::ensure!(
                !starts.is_empty(),
                "{}: no held-out episode is longer than 50 steps",
                a.data.display()
            );
            for &st in &starts {
                let truth = std::iter::once(st)
                    .chain(a.horizons.iter().map(|h| st + h))
                    .map(|r| Some(ds.frame(r).to_vec()))
                    .collect();
                rows_per_episode.push(vec![StripRow {
                    label: "ground truth".into(),
                    frames: truth,
                }]);
            }
        }
        let (kind, variant) = run.model.names();
        let label = if variant == "full" {
            kind.to_string()
        } else {
            format!("{kind} {variant}")
        };
        let d = model.latent_dim();
        let encode = |model: &mut dyn fastlewm_infer::PlanningModel, rows: &[usize]| -> anyhow::Result<Vec<f32>> {
            let mut z = Vec::with_capacity(rows.len() * d);
            for chunk in rows.chunks(64) {
                z.extend(model.encode(&frames_of(&ds, chunk), chunk.len())?);
            }
            Ok(z)
        };
        let fit_rows = sample_rows(&ds, &train_eps, a.frames, a.seed);
        let val_rows = sample_rows(&ds, &val_eps, (a.frames / 8).max(1), a.seed + 1);
        let (zf, zv) = (encode(model.as_mut(), &fit_rows)?, encode(model.as_mut(), &val_rows)?);
        let (xf, xv) = (frames_of(&ds, &fit_rows), frames_of(&ds, &val_rows));
        println!(
            "{label}: training a decoder on {} frozen latents ({} steps, batch {})",
            fit_rows.len(),
            a.steps,
            a.batch
        );
        let pb = bar(a.steps as u64, "steps");
        let fit = fit_decoder(
            DecoderConfig::new(d, s).map_err(|e| anyhow::anyhow!(e))?,
            &Pairs {
                latents: &zf,
                frames: &xf,
            },
            &Pairs {
                latents: &zv,
                frames: &xv,
            },
            &FitConfig {
                steps: a.steps,
                batch: a.batch,
                seed: a.seed,
                ..Default::default()
            },
            &device.device,
            |step, loss| {
                pb.set_position(step as u64);
                pb.set_message(format!("pixel MSE {loss:.4}"));
            },
        );
        pb.finish_and_clear();
        let r = fit.report;
        println!(
            "  pixel MSE: train {:.4}, held-out {:.4} (mean image: {:.4}), {:.0} s",
            r.train_mse, r.val_mse, r.val_mse_mean_image, r.seconds
        );
        let ro = rollout(model.as_mut(), &ds, &run.action_stats, &starts, &cfg).map_err(|e| anyhow::anyhow!(e))?;
        let z0 = encode(model.as_mut(), &starts)?;
        let recon_rows: Vec<usize> = starts
            .iter()
            .flat_map(|&st| std::iter::once(st).chain(a.horizons.iter().map(move |h| st + h)))
            .collect();
        let recon = fit.decode(&encode(model.as_mut(), &recon_rows)?);
        let pred = fit.decode(&ro.latents);
        let start_img = fit.decode(&z0);
        let px = s * s * 3;
        let k = ro.steps.len();
        for (e, rows) in rows_per_episode.iter_mut().enumerate() {
            let cells = 1 + a.horizons.len();
            rows.push(StripRow {
                label: format!("{label} decoded z"),
                frames: (0..cells)
                    .map(|c| Some(recon[(e * cells + c) * px..][..px].to_vec()))
                    .collect(),
            });
            let mut predicted = vec![Some(start_img[e * px..][..px].to_vec())];
            for h in &a.horizons {
                predicted.push(
                    ro.steps
                        .iter()
                        .position(|t| t == h)
                        .map(|j| pred[(e * k + j) * px..][..px].to_vec()),
                );
            }
            rows.push(StripRow {
                label: format!("{label} predicted"),
                frames: predicted,
            });
        }
        reports.push(RunReport {
            run: run_dir.display().to_string(),
            label,
            decoder: r,
        });
    }
    std::fs::create_dir_all(&a.out).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    for (e, rows) in rows_per_episode.iter().enumerate() {
        let ep = ds.ep_idx()[starts[e]];
        let title = format!(
            "{} episode {ep}: open-loop from row {} (decoded latents)",
            ds.meta.env, starts[e]
        );
        let cv = render_strips(&title, &columns, rows, s, a.scale);
        let path = a.out.join(format!("strip-episode-{ep}.png"));
        write_png(&path, cv.w, cv.h, &cv.px).map_err(|e| anyhow::anyhow!(e))?;
        println!("wrote {}", path.display());
    }
    write_json(&a.out.join("decode.json"), &reports)?;
    println!("wrote {}/decode.json", a.out.display());
    Ok(())
}
