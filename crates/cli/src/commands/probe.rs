//! `fastlewm probe`: linear (ridge) and MLP probes of a frozen encoder for physical
//! properties, on an episode-level train/test split (the run's own validation episodes are the
//! test set).

use std::path::PathBuf;

use fastlewm_analysis::probe::{Matrix, MlpConfig, MlpProbe, ProbeScore, Ridge, column_stats, mse, score, standardise};
use fastlewm_data::{Dataset, split_episodes};

use crate::commands::eval::write_json;
use crate::engine::load_run_for;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    run: PathBuf,
    #[arg(long)]
    data: PathBuf,
    /// At most this many training rows (test rows: a quarter of it).
    #[arg(long, default_value_t = 8000)]
    max_rows: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    engine: crate::engine::EngineChoice,
}

/// A property to probe: its name, its flat state indices, and whether it is an angle (probed
/// as sin/cos). Which properties an env has is its registry entry's `probes`.
struct Property {
    name: &'static str,
    columns: Vec<usize>,
    angle: bool,
}

/// The properties of `env`'s state, resolved from its registry entry's column names.
fn properties(env: &str) -> anyhow::Result<Vec<Property>> {
    let spec = fastlewm_env::env_spec(env)?;
    spec.probes
        .iter()
        .map(|p| {
            let columns = spec
                .probe_indices(p)
                .ok_or_else(|| anyhow::anyhow!("{env}: probe {} names a state column it lacks", p.name))?;
            Ok(Property {
                name: p.name,
                columns,
                angle: p.angle,
            })
        })
        .collect()
}

fn target(ds: &Dataset, rows: &[usize], p: &Property) -> Matrix {
    let data: Vec<f64> = rows
        .iter()
        .flat_map(|&r| {
            let s = ds.state(r);
            if p.angle {
                let a = s[p.columns[0]] as f64;
                vec![a.sin(), a.cos()]
            } else {
                p.columns.iter().map(|&c| s[c] as f64).collect()
            }
        })
        .collect();
    Matrix::new(rows.len(), if p.angle { 2 } else { p.columns.len() }, data)
}

fn rows_of(ds: &Dataset, episodes: &[usize], max: usize, seed: u64) -> Vec<usize> {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    let mut rows: Vec<usize> = episodes.iter().flat_map(|&e| ds.episode_rows(e)).collect();
    rows.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    rows.truncate(max);
    rows.sort_unstable();
    rows
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        fastlewm_data::replace::check_outside(out, &[&a.run, &a.data])?;
    }
    let ds = Dataset::open(&a.data)?;
    let props = properties(&ds.meta.env).map_err(|e| anyhow::anyhow!("{}: {e}", a.data.display()))?;
    anyhow::ensure!(
        !props.is_empty(),
        "{}: no probe properties are defined for env {}",
        a.data.display(),
        ds.meta.env
    );
    let loaded = load_run_for(&a.run, a.engine, &ds)?;
    let (run, mut model) = (loaded.run, loaded.model);
    let (train_eps, test_eps) = split_episodes(ds.episodes(), run.train.val_fraction, run.train.seed);
    // Early stopping uses held-out episodes of the training split, never the test episodes.
    let (fit_eps, stop_eps) = {
        let (keep, stop) = split_episodes(train_eps.len(), 0.1, a.seed ^ 0x9b0be);
        (
            keep.iter().map(|&i| train_eps[i]).collect::<Vec<_>>(),
            stop.iter().map(|&i| train_eps[i]).collect::<Vec<_>>(),
        )
    };
    let fit_rows = rows_of(&ds, &fit_eps, a.max_rows, a.seed);
    let stop_rows = rows_of(&ds, &stop_eps, a.max_rows / 4, a.seed + 1);
    let test_rows = rows_of(&ds, &test_eps, a.max_rows / 4, a.seed + 2);
    anyhow::ensure!(
        !test_rows.is_empty() && !stop_rows.is_empty(),
        "{}: too few episodes to split",
        a.data.display()
    );
    let d = model.latent_dim();
    let mut latents = |rows: &[usize]| -> anyhow::Result<Matrix> {
        let mut out = Vec::with_capacity(rows.len() * d);
        for chunk in rows.chunks(64) {
            let frames: Vec<u8> = chunk.iter().flat_map(|&r| ds.frame(r).iter().copied()).collect();
            out.extend(model.encode(&frames, chunk.len())?.into_iter().map(|v| v as f64));
        }
        Ok(Matrix::new(rows.len(), d, out))
    };
    let (xf, xs, xt) = (latents(&fit_rows)?, latents(&stop_rows)?, latents(&test_rows)?);
    let (mx, sx) = column_stats(&xf);
    let (xf, xs, xt) = (
        standardise(&xf, &mx, &sx),
        standardise(&xs, &mx, &sx),
        standardise(&xt, &mx, &sx),
    );
    let mut scores: Vec<ProbeScore> = Vec::new();
    for p in &props {
        let (yf, ys, yt) = (
            target(&ds, &fit_rows, p),
            target(&ds, &stop_rows, p),
            target(&ds, &test_rows, p),
        );
        let (my, sy) = column_stats(&yf);
        let (yf, ys, yt) = (
            standardise(&yf, &my, &sy),
            standardise(&ys, &my, &sy),
            standardise(&yt, &my, &sy),
        );
        // Ridge strength chosen on the early-stopping episodes.
        let ridge = [1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0]
            .iter()
            .map(|&l| Ridge::fit(&xf, &yf, l))
            .min_by(|a, b| mse(&a.predict(&xs), &ys).total_cmp(&mse(&b.predict(&xs), &ys)))
            .expect("lambdas");
        scores.push(score(p.name, "linear", &ridge.predict(&xt), &yt));
        let mlp = MlpProbe::fit(
            &xf,
            &yf,
            &xs,
            &ys,
            &MlpConfig {
                seed: a.seed,
                ..Default::default()
            },
        );
        scores.push(score(p.name, "mlp", &mlp.predict(&xt), &yt));
    }
    println!(
        "probes of {} on {} ({} fit / {} early-stopping / {} test rows, episode-level split)",
        a.run.display(),
        a.data.display(),
        fit_rows.len(),
        stop_rows.len(),
        test_rows.len()
    );
    println!("| property | linear MSE | linear r | MLP MSE | MLP r |\n|---|---|---|---|---|");
    for pair in scores.chunks(2) {
        println!(
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} |",
            pair[0].property, pair[0].mse, pair[0].pearson_r, pair[1].mse, pair[1].pearson_r
        );
    }
    if let Some(out) = &a.out {
        write_json(out, &scores)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
