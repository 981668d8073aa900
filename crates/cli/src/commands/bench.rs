use std::time::Instant;

use fastlewm_data::ActionStats;
use fastlewm_env::{RgbImage, make_env, make_policy};
use fastlewm_model::{ModelConfig, ModelKind};
use fastlewm_plan::{CemConfig, Planner};
use fastlewm_train::{RunConfig, TrainConfig};

use crate::engine::BurnEngine;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Env step + render throughput (one core), median over repeats.
    Env {
        #[arg(long, default_value = "two-room")]
        env: String,
        /// Image sizes to render at.
        #[arg(long, value_delimiter = ',', default_value = "64,224")]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 20000)]
        steps: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Time full CEM plans (300 x 30, H = 5) for LeWM and Fast-LeWM at a preset, with
    /// freshly initialised weights: dynamics vs whole solve, median and spread, and the ratio.
    Plan {
        #[arg(long, default_value = "tiny")]
        preset: String,
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        #[arg(long, default_value_t = 300)]
        samples: usize,
        #[arg(long, default_value_t = 30)]
        iterations: usize,
        /// Write the measurements as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Env {
            env,
            image_size,
            steps,
            repeats,
        } => bench_env(&env, &image_size, steps, repeats),
        Command::Plan {
            preset,
            repeats,
            samples,
            iterations,
            json,
        } => bench_plan(&preset, repeats, samples, iterations, json.as_deref()),
    }
}

fn bench_env(name: &str, sizes: &[usize], steps: usize, repeats: usize) -> anyhow::Result<()> {
    let mut env = make_env(name)?;
    let default_policy = fastlewm_env::policy_names(name)?[0];
    let mut policy = make_policy(name, default_policy, 0)?;
    println!("| env | image | steps+renders/s (median of {repeats}) | min | max |");
    println!("|---|---|---|---|---|");
    for &s in sizes {
        let mut img = RgbImage::new(s, s);
        let mut rates = Vec::new();
        for r in 0..repeats.max(1) {
            env.reset(r as u64);
            policy.begin_episode(env.as_ref(), r as u64);
            let t0 = Instant::now();
            for i in 0..steps {
                let a = policy.act(env.as_ref());
                let info = env.step(&a)?;
                env.render_into(&mut img);
                if info.success || i % env.max_episode_steps() == 0 {
                    env.reset((r * steps + i) as u64);
                }
            }
            rates.push(steps as f64 / t0.elapsed().as_secs_f64());
        }
        rates.sort_by(|a, b| a.total_cmp(b));
        println!(
            "| {name} | {s} | {:.0} | {:.0} | {:.0} |",
            rates[rates.len() / 2],
            rates[0],
            rates[rates.len() - 1]
        );
    }
    Ok(())
}

/// Median, min and max of a sample.
fn spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn bench_plan(
    preset: &str,
    repeats: usize,
    samples: usize,
    iterations: usize,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let a = 2;
    let mut results = Vec::new();
    for kind in [ModelKind::Lewm, ModelKind::FastLewm] {
        let model = ModelConfig::preset(preset, kind, a)?;
        let s = model.encoder.image_size;
        let run = RunConfig {
            format_version: fastlewm_train::run::RUN_FORMAT_VERSION,
            model,
            env: "two-room".into(),
            image_size: s,
            action_dim: a,
            action_stats: ActionStats {
                mean: vec![0.0; a],
                std: vec![1.0; a],
            },
            dataset: String::new(),
            train: TrainConfig::paper_defaults(1, 1, 0),
            created_by: String::new(),
        };
        let mut engine = BurnEngine::fresh(run, 0)?;
        let planner = Planner {
            cem: CemConfig {
                samples,
                iterations,
                ..Default::default()
            },
            beta: 0.0,
            frameskip: 5,
            stats: engine.run.action_stats.clone(),
        };
        let mut env = make_env("two-room")?;
        env.reset(1);
        let frame = env.render(s, s).data;
        env.reset(2);
        let goal_frame = env.render(s, s).data;
        let goal = fastlewm_plan::PlanningModel::encode(&mut engine, &goal_frame, 1);
        let (mut dyn_s, mut total_s) = (Vec::new(), Vec::new());
        for r in 0..repeats.max(1) + 1 {
            let (_, t) = planner.plan(&mut engine, &frame, &goal, r as u64)?;
            if r > 0 {
                dyn_s.push(t.dynamics.as_secs_f64());
                total_s.push(t.total.as_secs_f64());
            }
        }
        let name = engine.names().0;
        let (d, dmin, dmax) = spread(dyn_s);
        let (c, cmin, cmax) = spread(total_s);
        let calls = fastlewm_plan::PlanningModel::model_calls_per_candidate(&engine, 5);
        println!(
            "{name:<9} preset {preset}: dynamics {:.3} s [{:.3}, {:.3}], CEM {:.3} s [{:.3}, {:.3}] per plan ({samples} x {iterations}), {calls} calls/candidate",
            d, dmin, dmax, c, cmin, cmax
        );
        results.push(serde_json::json!({
            "model": name, "preset": preset, "samples": samples, "iterations": iterations,
            "dynamics_s_median": d, "dynamics_s_min": dmin, "dynamics_s_max": dmax,
            "cem_s_median": c, "cem_s_min": cmin, "cem_s_max": cmax,
            "model_calls_per_candidate": calls, "engine": "burn-flex", "repeats": repeats,
        }));
    }
    let ratio_dyn = results[0]["dynamics_s_median"].as_f64().unwrap_or(0.0)
        / results[1]["dynamics_s_median"].as_f64().unwrap_or(1.0);
    let ratio_cem =
        results[0]["cem_s_median"].as_f64().unwrap_or(0.0) / results[1]["cem_s_median"].as_f64().unwrap_or(1.0);
    println!(
        "Fast-LeWM speed-up over LeWM: dynamics {ratio_dyn:.2}x, CEM {ratio_cem:.2}x (paper: 3.9x dynamics on an RTX 4090)"
    );
    if let Some(path) = json {
        let out = serde_json::json!({ "results": results, "speedup_dynamics": ratio_dyn, "speedup_cem": ratio_cem });
        crate::commands::eval::write_json(path, &out)?;
    }
    Ok(())
}
