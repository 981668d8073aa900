use std::path::PathBuf;

use fastlewm_analysis::{OpenLoopConfig, open_loop, start_rows, to_csv, write_chart};
use fastlewm_data::{Dataset, split_episodes};

use crate::commands::eval::write_json;
use crate::engine::load_run_for;

#[derive(clap::Args)]
pub struct Args {
    /// Run directories to compare (repeat the flag); all on one chart.
    #[arg(long, required = true)]
    pub run: Vec<PathBuf>,
    /// The dataset; its held-out episodes (the first run's validation split) give the starts.
    #[arg(long)]
    pub data: PathBuf,
    /// Use at most this many held-out episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// At most this many start rows (several per long episode, 25 steps apart).
    #[arg(long, default_value_t = 256)]
    pub starts: usize,
    #[arg(long, default_value = "results/openloop")]
    pub out: PathBuf,
    #[command(flatten)]
    pub engine: crate::engine::EngineChoice,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let inputs: Vec<&std::path::Path> = a.run.iter().map(|r| r.as_path()).chain([a.data.as_path()]).collect();
    fastlewm_data::replace::check_outside(&a.out, &inputs)?;
    let ds = Dataset::open(&a.data)?;
    let mut curves = Vec::new();
    let mut starts = Vec::new();
    let cfg = OpenLoopConfig {
        max_starts: a.starts,
        ..Default::default()
    };
    for (i, run_dir) in a.run.iter().enumerate() {
        let loaded = load_run_for(run_dir, a.engine, &ds)?;
        let (run, mut model) = (loaded.run, loaded.model);
        if i == 0 {
            let (_, mut val) = split_episodes(ds.episodes(), run.train.val_fraction, run.train.seed);
            val.truncate(a.episodes);
            starts = start_rows(&ds, &val, &cfg);
        }
        let (kind, variant) = run.model.names();
        let label = if variant == "full" {
            kind.to_string()
        } else {
            format!("{kind} {variant}")
        };
        let curve =
            open_loop(model.as_mut(), &ds, &run.action_stats, &starts, &cfg, &label).map_err(|e| anyhow::anyhow!(e))?;
        println!("{label}: {} starts", curve.starts);
        println!(
            "  t     {}",
            curve.t.iter().map(|t| format!("{t:>8}")).collect::<String>()
        );
        println!(
            "  mean  {}",
            curve.mean.iter().map(|v| format!("{v:>8.4}")).collect::<String>()
        );
        if let Some(f) = curve.fit {
            println!(
                "  least squares: intercept {:.5}, slope {:.3e} per env step",
                f.intercept, f.slope
            );
        }
        curves.push(curve);
    }
    std::fs::create_dir_all(&a.out)?;
    write_json(&a.out.join("openloop.json"), &curves)?;
    let csv = a.out.join("openloop.csv");
    std::fs::write(&csv, to_csv(&curves)).map_err(|e| anyhow::anyhow!("{}: {e}", csv.display()))?;
    write_chart(
        &a.out.join("openloop"),
        &curves,
        &format!("open-loop latent error, {}", ds.meta.env),
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    println!("wrote {}/openloop.{{json,csv,png,svg}}", a.out.display());
    Ok(())
}
