//! `bench plan`: whole CEM plans per engine for LeWM and Fast-LeWM, on fresh models at a
//! preset or on trained runs; dynamics vs whole solve, medians and spread.

use fastlewm_data::ActionStats;
use fastlewm_engine::{EngineKind, planning_model};
use fastlewm_env::make_env;
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner};

use crate::machine::fp32_peak_gflops;
use crate::{PlanRequest, engine_device, engine_label, write_json};

/// Everything one model's plan benchmark needs, the same for every engine.
pub(crate) struct PlanSetup {
    pub config: ModelConfig,
    pub model: WorldModel,
    pub planner: Planner,
    pub frame: Vec<u8>,
    pub goal_frame: Vec<u8>,
}

/// A trained run's model, action statistics and two frames of its env at its image size.
pub(crate) fn run_setup(dir: &std::path::Path, samples: usize, iterations: usize) -> anyhow::Result<PlanSetup> {
    let rd = fastlewm_train::RunDir::new(dir);
    let run = rd.read_config()?;
    let model = WorldModel::load(&run.model, &rd.weights(), &fastlewm_train::cpu_device())?;
    let (frame, goal_frame) =
        two_frames(&run.env, run.model.encoder.image_size).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    Ok(PlanSetup {
        planner: cem_planner(samples, iterations, run.model.frameskip, run.action_stats.clone()),
        config: run.model,
        model,
        frame,
        goal_frame,
    })
}

/// The benchmark's planner: the paper's CEM shape at `samples` x `iterations`, no
/// self-consistency.
fn cem_planner(samples: usize, iterations: usize, frameskip: usize, stats: ActionStats) -> Planner {
    let cem = CemConfig {
        samples,
        iterations,
        elites: 30.min(samples),
        ..Default::default()
    };
    Planner::cem(cem, 0.0, frameskip, stats)
}

/// A start and a goal frame of `env` (reset seeds 1 and 2) at `size` px.
fn two_frames(env: &str, size: usize) -> anyhow::Result<(Vec<u8>, Vec<u8>)> {
    let mut env = make_env(env)?;
    env.reset(1);
    let frame = env.render(size, size).data;
    env.reset(2);
    Ok((frame, env.render(size, size).data))
}

/// `kind` at `preset` (A = 2) with random weights everywhere (AdaLN-zero layers too, so every
/// engine does real work), the paper's CEM budget shape, and two Two-Room frames.
pub(crate) fn plan_setup(
    preset: &str,
    kind: ModelKind,
    samples: usize,
    iterations: usize,
) -> anyhow::Result<PlanSetup> {
    let a = 2;
    let config = ModelConfig::preset(preset, kind, a)?;
    let s = config.encoder.image_size;
    let device = fastlewm_train::cpu_device();
    device.seed(0);
    let model = fastlewm_engine::randomise(WorldModel::new(&config, &device)?, 0.05);
    let planner = cem_planner(
        samples,
        iterations,
        config.frameskip,
        ActionStats {
            mean: vec![0.0; a],
            std: vec![1.0; a],
        },
    );
    let (frame, goal_frame) = two_frames("two-room", s)?;
    Ok(PlanSetup {
        config,
        model,
        planner,
        frame,
        goal_frame,
    })
}

/// Fresh LeWM and Fast-LeWM at the request's preset, timed on every engine.
pub(crate) fn bench_plan(req: PlanRequest) -> anyhow::Result<()> {
    let setups = [ModelKind::Lewm, ModelKind::FastLewm]
        .into_iter()
        .map(|kind| plan_setup(req.preset, kind, req.samples, req.iterations))
        .collect::<anyhow::Result<Vec<_>>>()?;
    bench_setups(setups, req)
}

/// Times every setup on every engine of the request.
pub(crate) fn bench_setups(setups: Vec<PlanSetup>, req: PlanRequest) -> anyhow::Result<()> {
    let PlanRequest {
        preset,
        engines,
        repeats,
        samples,
        iterations,
        json,
        device,
        torch_device: _,
    } = req;
    let peak = fp32_peak_gflops();
    let isa = fastlewm_engine::cpu::isa().name();
    println!("measured fp32 peak {peak:.1} GFLOP/s; engine kernels {isa}");
    let mut results = Vec::new();
    println!(
        "| model | engine | dynamics / plan (s) | [min, max] | CEM / plan (s) | GFLOP / iteration | GFLOP/s | % of fp32 peak |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for setup in setups {
        let PlanSetup {
            config,
            model,
            planner,
            frame,
            goal_frame,
        } = setup;
        let horizon = planner.horizon();
        let flops = fastlewm_engine::plan_dynamics_flops(&config, samples, horizon);
        for &(engine, precision) in engines {
            let on = engine_device(engine, device);
            let mut m = planning_model(model.clone(), engine, precision, &on.device)?;
            let goal = m.encode(&goal_frame, 1)?;
            let t = crate::time_plan(m.as_mut(), &planner, &frame, &goal, repeats)?;
            let gflop = match engine {
                EngineKind::Fused => flops.executed,
                EngineKind::Burn => flops.reference,
            } / 1e9;
            let gflops = gflop * iterations as f64 / t.dynamics_s;
            let name = config.kind.name();
            let engine_name = engine_label((engine, precision), device);
            // A share of the CPU's peak says nothing for a GPU row.
            let pct = if on.is_cpu() {
                format!("{:.0}%", 100.0 * gflops / peak)
            } else {
                "-".into()
            };
            println!(
                "| {name} | {engine_name} | {:.3} | [{:.3}, {:.3}] | {:.3} | {gflop:.2} | {gflops:.0} | {pct} |",
                t.dynamics_s, t.dynamics_min_s, t.dynamics_max_s, t.total_s,
            );
            results.push(serde_json::json!({
                "model": name, "engine": engine_name, "device": on.description, "preset": preset,
                "plan_s_median": t.total_s, "iteration_s_median": t.total_s / iterations as f64,
                "dynamics_s_median": t.dynamics_s, "dynamics_s_min": t.dynamics_min_s, "dynamics_s_max": t.dynamics_max_s,
                "gflop_per_iteration": gflop, "gflops": gflops, "samples": samples, "iterations": iterations,
                "repeats": t.repeats, "model_calls_per_candidate": m.model_calls_per_candidate(horizon),
            }));
        }
    }
    for &e in engines {
        let engine_name = engine_label(e, device);
        let pick = |model: &str| {
            results
                .iter()
                .find(|r| r["model"] == model && r["engine"] == engine_name)
                .map(|r| {
                    (
                        r["dynamics_s_median"].as_f64().unwrap_or(f64::NAN),
                        r["plan_s_median"].as_f64().unwrap_or(f64::NAN),
                    )
                })
        };
        if let (Some(l), Some(f)) = (pick("lewm"), pick("fast-lewm")) {
            println!(
                "{engine_name}: Fast-LeWM / LeWM speed-up per plan: dynamics {:.2}x, CEM {:.2}x (paper, RTX 4090: 3.9x dynamics)",
                l.0 / f.0,
                l.1 / f.1
            );
        }
    }
    if let Some(path) = json {
        write_json(
            path,
            &serde_json::json!({ "peak_gflops": peak, "isa": isa, "results": results }),
        )?;
    }
    Ok(())
}
