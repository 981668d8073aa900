use std::time::Instant;

use fastlewm_data::ActionStats;
use fastlewm_env::{RgbImage, make_env, make_policy};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner};

use crate::engine::{EngineKind, model_names, planning_model};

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
        /// Engines to time, in this order.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "fused,burn")]
        engine: Vec<EngineKind>,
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
            engine,
            json,
        } => bench_plan(&preset, &engine, repeats, samples, iterations, json.as_deref()),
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

fn bench_plan(
    preset: &str,
    engines: &[EngineKind],
    repeats: usize,
    samples: usize,
    iterations: usize,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let a = 2;
    let peak = 332.8;
    let mut results = Vec::new();
    println!(
        "| model | engine | dynamics / plan (s) | [min, max] | CEM / plan (s) | GFLOP / iteration | GFLOP/s | % of fp32 peak |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for kind in [ModelKind::Lewm, ModelKind::FastLewm] {
        let config = ModelConfig::preset(preset, kind, a)?;
        let s = config.encoder.image_size;
        let device = fastlewm_train::cpu_device();
        device.seed(0);
        // Random weights everywhere (AdaLN-zero layers too), so every engine does real work.
        let model = fastlewm_engine::randomise(WorldModel::new(&config, &device)?, 0.05);
        let flops = fastlewm_engine::dynamics_flops(&config, samples, 5);
        let planner = Planner {
            cem: CemConfig {
                samples,
                iterations,
                elites: 30.min(samples),
                ..Default::default()
            },
            beta: 0.0,
            frameskip: 5,
            stats: ActionStats {
                mean: vec![0.0; a],
                std: vec![1.0; a],
            },
        };
        let mut env = make_env("two-room")?;
        env.reset(1);
        let frame = env.render(s, s).data;
        env.reset(2);
        let goal_frame = env.render(s, s).data;
        for &engine in engines {
            let mut m = planning_model(model.clone(), engine)?;
            let goal = m.encode(&goal_frame, 1);
            let t = fastlewm_engine::time_plan(m.as_mut(), &planner, &frame, &goal, repeats)?;
            let gflop = match engine {
                EngineKind::Fused => flops.executed,
                EngineKind::Burn => flops.reference,
            } / 1e9;
            let gflops = gflop * iterations as f64 / t.dynamics_s;
            let name = model_names(&config).0;
            println!(
                "| {name} | {} | {:.3} | [{:.3}, {:.3}] | {:.3} | {gflop:.2} | {gflops:.0} | {:.0}% |",
                engine.name(),
                t.dynamics_s,
                t.dynamics_min_s,
                t.dynamics_max_s,
                t.total_s,
                100.0 * gflops / peak
            );
            results.push(serde_json::json!({
                "model": name, "engine": engine.name(), "preset": preset,
                "plan_s_median": t.total_s, "iteration_s_median": t.total_s / iterations as f64,
                "dynamics_s_median": t.dynamics_s, "dynamics_s_min": t.dynamics_min_s, "dynamics_s_max": t.dynamics_max_s,
                "gflop_per_iteration": gflop, "gflops": gflops, "samples": samples, "iterations": iterations,
                "repeats": t.repeats, "model_calls_per_candidate": m.model_calls_per_candidate(5),
            }));
        }
    }
    for &engine in engines {
        let pick = |model: &str| {
            results
                .iter()
                .find(|r| r["model"] == model && r["engine"] == engine.name())
                .map(|r| {
                    (
                        r["dynamics_s_median"].as_f64().unwrap_or(f64::NAN),
                        r["plan_s_median"].as_f64().unwrap_or(f64::NAN),
                    )
                })
        };
        if let (Some(l), Some(f)) = (pick("lewm"), pick("fast-lewm")) {
            println!(
                "{}: Fast-LeWM / LeWM speed-up per plan: dynamics {:.2}x, CEM {:.2}x (paper, RTX 4090: 3.9x dynamics)",
                engine.name(),
                l.0 / f.0,
                l.1 / f.1
            );
        }
    }
    if let Some(path) = json {
        crate::commands::eval::write_json(path, &serde_json::json!({ "peak_gflops": peak, "results": results }))?;
    }
    Ok(())
}
