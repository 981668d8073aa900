//! `bench plan --compare-torch`: the identical CEM workload on our engines and on the PyTorch
//! reference (eager and torch.compile), interleaved plan by plan, with the ratios that say how
//! far ahead or behind each engine is at the FLOPs each one executes.

use std::collections::BTreeMap;

use fastlewm_engine::{EngineKind, Precision, planning_model};
use fastlewm_infer::PlanningModel;
use fastlewm_model::{ComputeDevice, ModelConfig, ModelKind};
use fastlewm_plan::Planner;

use crate::machine::{announce_round, fp32_peak_gflops, loadavg};
use crate::plan::{PlanSetup, plan_setup};
use crate::stats::{Spread, spread};
use crate::torch_ref::{self, Budget, TORCH_ENGINES};
use crate::{Engine, PlanRequest, engine_device, engine_label, write_json};

/// One engine of the comparison: ours (fused or burn) or the PyTorch reference.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Contender {
    Ours(EngineKind, Precision),
    Torch(&'static str),
}

impl Contender {
    /// The row name; burn on a GPU is `burn-wgpu` ([`engine_label`]).
    fn name(self, device: &ComputeDevice) -> &'static str {
        match self {
            Contender::Ours(e, p) => engine_label((e, p), device),
            Contender::Torch(t) => t,
        }
    }
}

/// Seconds of one timed plan.
#[derive(Clone, Copy, Debug)]
struct Sample {
    plan_s: f64,
    dynamics_s: f64,
}

/// One model on every engine: our planning models (each with its own encoded goal) and the
/// FLOP counts from the shapes.
struct CompareModel {
    name: &'static str,
    config: ModelConfig,
    planner: Planner,
    frame: Vec<u8>,
    ours: Vec<(Engine, Box<dyn PlanningModel>, Vec<f32>)>,
    flops: fastlewm_engine::DynamicsFlops,
    parameters: BTreeMap<String, usize>,
}

/// The measured figures of one (model, engine), or why it could not run.
struct Outcome {
    model: &'static str,
    engine: &'static str,
    result: Result<(Spread, Spread, f64), String>,
    note: Option<String>,
}

/// `bench plan --compare-torch`: the identical CEM workload for each model on our engines and
/// on PyTorch eager and torch.compile, interleaved plan by plan (round, model, engine), one
/// warm-up round first (it also compiles torch.compile's graphs). Every engine plans from the
/// same anchor-and-goal shapes with the same budget; seeds differ between rounds only.
pub(crate) fn compare_plan(req: PlanRequest) -> anyhow::Result<()> {
    let PlanRequest {
        preset,
        engines,
        repeats,
        samples,
        iterations,
        json,
        device,
        torch_device,
    } = req;
    let python = torch_ref::ensure_venv()?;
    let repeats = repeats.max(1);
    let budget = Budget {
        samples,
        iterations,
        elites: 30.min(samples),
    };
    let mut models = Vec::new();
    for kind in [ModelKind::Lewm, ModelKind::FastLewm] {
        let PlanSetup {
            config,
            model,
            planner,
            frame,
            goal_frame,
        } = plan_setup(preset, kind, samples, iterations)?;
        let parameters = model.parameter_counts().parts;
        let mut ours = Vec::new();
        for &(engine, precision) in engines {
            let on = engine_device(engine, device);
            let mut m = planning_model(model.clone(), engine, precision, &on.device)?;
            let goal = m.encode(&goal_frame, 1)?;
            ours.push(((engine, precision), m, goal));
        }
        models.push(CompareModel {
            name: config.kind.name(),
            flops: fastlewm_engine::plan_dynamics_flops(&config, samples, config.horizon),
            config,
            planner,
            frame,
            ours,
            parameters,
        });
    }
    let configs: Vec<ModelConfig> = models.iter().map(|m| m.config.clone()).collect();
    let mut torch = torch_ref::TorchWorker::start(&python, &configs, budget, torch_device)?;
    for m in &models {
        let t = torch
            .model(m.name)
            .ok_or_else(|| anyhow::anyhow!("the torch script did not build {}", m.name))?;
        torch_ref::check_counts(m.name, &m.parameters, &t.parameters, t.total)?;
    }
    let load_start = loadavg();
    println!(
        "preset {preset}, {samples} x {iterations} CEM, H = {}, fp32; torch {} ({} threads, on {}); load average {load_start}; measured fp32 peak {:.1} GFLOP/s; engine kernels {}",
        models[0].config.horizon,
        torch.torch_version,
        torch.threads,
        torch.device,
        fp32_peak_gflops(),
        fastlewm_engine::cpu::isa().name()
    );
    for m in &models {
        println!(
            "{}: {} parameters, identical in torch part by part",
            m.name,
            m.parameters.values().sum::<usize>()
        );
    }
    let contenders: Vec<Contender> = engines
        .iter()
        .map(|&(e, p)| Contender::Ours(e, p))
        .chain(TORCH_ENGINES.iter().map(|&t| Contender::Torch(t)))
        .collect();
    let mut samples_of: BTreeMap<(usize, usize), Vec<Sample>> = BTreeMap::new();
    let mut errors: BTreeMap<(usize, usize), String> = BTreeMap::new();
    let mut notes: BTreeMap<(usize, usize), String> = BTreeMap::new();
    for round in 0..=repeats {
        announce_round(round, repeats);
        for (mi, m) in models.iter_mut().enumerate() {
            for (ci, &c) in contenders.iter().enumerate() {
                if errors.contains_key(&(mi, ci)) {
                    continue;
                }
                let sample = match c {
                    Contender::Ours(engine, precision) => {
                        let (_, model, goal) = m
                            .ours
                            .iter_mut()
                            .find(|(e, _, _)| *e == (engine, precision))
                            .expect("built above");
                        m.planner
                            .plan(model.as_mut(), &m.frame, goal, round as u64)
                            .map(|(_, t)| Sample {
                                plan_s: t.total.as_secs_f64(),
                                dynamics_s: t.dynamics.as_secs_f64(),
                            })
                            .map_err(|e| e.to_string())
                    }
                    Contender::Torch(engine) => torch.plan(m.name, engine, round as u64)?.map(|p| {
                        if let Some(n) = p.note {
                            notes.insert((mi, ci), n);
                        }
                        Sample {
                            plan_s: p.plan_s,
                            dynamics_s: p.dynamics_s,
                        }
                    }),
                };
                match sample {
                    Ok(s) if round > 0 => samples_of.entry((mi, ci)).or_default().push(s),
                    Ok(_) => {}
                    Err(e) => {
                        eprintln!("{} on {}: {e}", m.name, c.name(device));
                        errors.insert((mi, ci), e);
                    }
                }
            }
        }
    }
    let load_end = loadavg();
    let mut outcomes = Vec::new();
    for (mi, m) in models.iter().enumerate() {
        for (ci, &c) in contenders.iter().enumerate() {
            let gflop = match c {
                Contender::Ours(EngineKind::Fused, _) => m.flops.executed,
                Contender::Ours(EngineKind::Burn, _) => m.flops.reference,
                Contender::Torch(_) => torch.model(m.name).map_or(f64::NAN, |t| t.flop_per_iteration),
            } / 1e9;
            let result = match (errors.get(&(mi, ci)), samples_of.get(&(mi, ci))) {
                (Some(e), _) => Err(e.clone()),
                (None, Some(s)) => Ok((
                    spread(s.iter().map(|s| s.plan_s)),
                    spread(s.iter().map(|s| s.dynamics_s)),
                    gflop,
                )),
                (None, None) => Err("no timed plan".into()),
            };
            outcomes.push(Outcome {
                model: m.name,
                engine: c.name(device),
                result,
                note: notes.get(&(mi, ci)).cloned(),
            });
        }
    }
    let on_cpu = |engine: &str| match engine {
        "burn-wgpu" => false,
        e if e.starts_with("torch") => torch_device == "cpu",
        _ => true,
    };
    print_comparison(&outcomes, iterations, &on_cpu);
    let targets = if device.is_cpu() && torch_device == "cpu" {
        print_targets(&outcomes, &models, &torch, iterations)
    } else {
        print_gpu_targets(&outcomes)
    };
    println!("load average before {load_start}, after {load_end}");
    if let Some(path) = json {
        let results: Vec<serde_json::Value> = outcomes
            .iter()
            .map(|o| outcome_json(o, iterations, repeats, on_cpu(o.engine)))
            .collect();
        let value = serde_json::json!({
            "peak_gflops": fp32_peak_gflops(), "isa": fastlewm_engine::cpu::isa().name(), "preset": preset, "samples": samples, "iterations": iterations,
            "repeats": repeats, "torch": torch.torch_version, "torch_threads": torch.threads,
            "device": device.description, "torch_device": torch.device,
            "loadavg_start": load_start, "loadavg_end": load_end,
            "parameters": models.iter().map(|m| (m.name, m.parameters.values().sum::<usize>())).collect::<BTreeMap<_, _>>(),
            "results": results, "targets": targets,
        });
        write_json(path, &value)?;
    }
    Ok(())
}

fn outcome_json(o: &Outcome, iterations: usize, repeats: usize, on_cpu: bool) -> serde_json::Value {
    match &o.result {
        Err(e) => serde_json::json!({ "model": o.model, "engine": o.engine, "error": e }),
        Ok((plan, dynamics, gflop)) => {
            let it = iterations as f64;
            let gflops = gflop * it / dynamics.median;
            serde_json::json!({
                "model": o.model, "engine": o.engine,
                "plan_s_median": plan.median, "plan_s_min": plan.min, "plan_s_max": plan.max,
                "iteration_s_median": plan.median / it, "iteration_s_min": plan.min / it, "iteration_s_max": plan.max / it,
                "dynamics_s_median": dynamics.median, "dynamics_s_min": dynamics.min, "dynamics_s_max": dynamics.max,
                "gflop_per_iteration": gflop, "gflops": gflops,
                "percent_of_peak": on_cpu.then(|| 100.0 * gflops / fp32_peak_gflops()),
                "repeats": repeats, "note": o.note,
            })
        }
    }
}

fn find<'a>(outcomes: &'a [Outcome], model: &str, engine: &str) -> Option<&'a (Spread, Spread, f64)> {
    outcomes
        .iter()
        .find(|o| o.model == model && o.engine == engine)
        .and_then(|o| o.result.as_ref().ok())
}

/// The table: per plan and per iteration (plan / iterations), dynamics, FLOPs and rates.
fn print_comparison(outcomes: &[Outcome], iterations: usize, on_cpu: &dyn Fn(&str) -> bool) {
    println!(
        "| model | engine | plan (s): median [min, max] | iteration (ms): median [min, max] | dynamics / plan (s): median [min, max] | GFLOP / iteration | GFLOP/s | % of fp32 peak | plan vs torch-eager |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let it = iterations as f64;
    for o in outcomes {
        match &o.result {
            Err(e) => println!("| {} | {} | error: {e} | | | | | | |", o.model, o.engine),
            Ok((plan, dynamics, gflop)) => {
                let gflops = gflop * it / dynamics.median;
                let vs = find(outcomes, o.model, "torch-eager").map_or("-".into(), |(eager, _, _)| {
                    format!("{:.2}x", eager.median / plan.median)
                });
                // A share of the CPU's peak says nothing for a GPU row.
                let pct = if on_cpu(o.engine) {
                    format!("{:.0}%", 100.0 * gflops / fp32_peak_gflops())
                } else {
                    "-".into()
                };
                println!(
                    "| {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} [{:.1}, {:.1}] | {:.3} [{:.3}, {:.3}] | {gflop:.2} | {gflops:.0} | {pct} | {vs} |",
                    o.model,
                    o.engine,
                    plan.median,
                    plan.min,
                    plan.max,
                    1e3 * plan.median / it,
                    1e3 * plan.min / it,
                    1e3 * plan.max / it,
                    dynamics.median,
                    dynamics.min,
                    dynamics.max,
                );
            }
        }
    }
    for o in outcomes.iter().filter(|o| o.note.is_some()) {
        println!("{} on {}: {}", o.model, o.engine, o.note.as_deref().unwrap_or_default());
    }
}

/// On a GPU: burn-wgpu against torch eager on the GPU (goal: at least 0.5x its speed) and the
/// Fast-LeWM / LeWM ratio per engine (the paper's 3.9x dynamics on an RTX 4090); returns them
/// for the JSON.
fn print_gpu_targets(outcomes: &[Outcome]) -> Vec<serde_json::Value> {
    // The paper's CEM seconds per 50-episode Two-Room evaluation on an RTX 4090; our 50-episode
    // evaluations make 72-79 plans (docs/results.md), so the strictest per-plan goal is total / 79.
    const PAPER_CEM_PER_EVALUATION: [(&str, f64); 2] = [("lewm", 54.4), ("fast-lewm", 28.3)];
    const PLANS_PER_EVALUATION: f64 = 79.0;
    let mut out = Vec::new();
    for (model, paper_total) in PAPER_CEM_PER_EVALUATION {
        if let Some(b) = find(outcomes, model, "burn-wgpu") {
            let goal = paper_total / PLANS_PER_EVALUATION;
            let met = b.0.median < goal;
            println!(
                "target: {model} CEM per plan on burn-wgpu {:.3} s, below the paper's RTX 4090 {goal:.3} s ({paper_total} s / {PLANS_PER_EVALUATION} plans; at 300 x 30 only): {}",
                b.0.median,
                if met { "met" } else { "NOT met" }
            );
            out.push(serde_json::json!({ "target": format!("{model} CEM per plan on burn-wgpu (s)"), "value": b.0.median, "goal": goal, "met": met }));
        }
    }
    for engine in ["burn-wgpu", "torch-eager", "torch-compile"] {
        if let (Some(l), Some(f)) = (find(outcomes, "lewm", engine), find(outcomes, "fast-lewm", engine)) {
            println!(
                "{engine}: Fast-LeWM / LeWM speed-up per plan: plan {:.2}x, dynamics {:.2}x (paper, RTX 4090: 3.9x dynamics)",
                l.0.median / f.0.median,
                l.1.median / f.1.median
            );
            out.push(serde_json::json!({ "ratio": format!("Fast-LeWM / LeWM, {engine}"), "plan": l.0.median / f.0.median, "dynamics": l.1.median / f.1.median }));
        }
    }
    out
}

/// The targets and the Fast-LeWM / LeWM ratios next to the FLOP ratios; returns them
/// for the JSON.
fn print_targets(
    outcomes: &[Outcome],
    models: &[CompareModel],
    torch: &torch_ref::TorchWorker,
    iterations: usize,
) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    let mut target = |what: String, value: f64, goal: f64, unit: &str| {
        let met = value >= goal;
        println!(
            "target: {what}: {value:.2}{unit} (need >= {goal:.2}{unit}): {}",
            if met { "met" } else { "NOT met" }
        );
        out.push(serde_json::json!({ "target": what, "value": value, "goal": goal, "met": met }));
    };
    let plan = |m: &str, e: &str| find(outcomes, m, e).map(|r| r.0.median);
    let dynamics = |m: &str, e: &str| find(outcomes, m, e).map(|r| (r.1.median, r.2));
    let ours = "fastlewm";
    if let Some(f) = plan("fast-lewm", ours) {
        if let Some(t) = plan("fast-lewm", "torch-eager") {
            target("Fast-LeWM plan, torch-eager / fastlewm".into(), t / f, 1.5, "x");
        }
        if let Some(t) = plan("fast-lewm", "torch-compile") {
            // "Faster than" is a strict inequality; 1.0 exactly counts as not met.
            target(
                "Fast-LeWM plan, torch-compile / fastlewm".into(),
                t / f,
                1.0 + 1e-9,
                "x",
            );
        }
    }
    if let Some((s, gflop)) = dynamics("fast-lewm", ours) {
        let pct = 100.0 * gflop * iterations as f64 / s / fp32_peak_gflops();
        target("Fast-LeWM dynamics, fastlewm, % of fp32 peak".into(), pct, 70.0, "%");
    }
    let lewm = models.iter().find(|m| m.name == "lewm");
    let torch_lewm_flop = torch.model("lewm").map(|t| t.flop_per_iteration);
    if let (Some(l), Some(m), Some(tf)) = (plan("lewm", ours), lewm, torch_lewm_flop) {
        let best = ["torch-eager", "torch-compile"]
            .into_iter()
            .filter_map(|e| plan("lewm", e).map(|p| (e, p)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((engine, t)) = best {
            let torch_ratio = tf / m.flops.executed;
            println!(
                "LeWM FLOP ratio uncached / cached rollout: {:.2}x (burn's rollout, pred_proj on the last token) or {torch_ratio:.2}x (the torch reference, pred_proj on every window token, counted by torch)",
                m.flops.reference / m.flops.executed
            );
            target(
                format!("LeWM plan, {engine} (the faster torch) / fastlewm"),
                t / l,
                torch_ratio,
                "x",
            );
        }
    }
    let flop = |name: &str| models.iter().find(|m| m.name == name).map(|m| m.flops.executed);
    for (label, lewm_engine, fast_engine) in [
        ("ours vs ours", ours, ours),
        ("ours vs torch-eager LeWM", "torch-eager", ours),
        ("ours vs torch-compile LeWM", "torch-compile", ours),
        ("torch-eager vs torch-eager", "torch-eager", "torch-eager"),
    ] {
        if let (Some((ld, lg)), Some((fd, fg)), Some(lp), Some(fp)) = (
            dynamics("lewm", lewm_engine),
            dynamics("fast-lewm", fast_engine),
            plan("lewm", lewm_engine),
            plan("fast-lewm", fast_engine),
        ) {
            println!(
                "Fast-LeWM / LeWM speed-up, {label}: plan {:.2}x, dynamics {:.2}x; FLOP ratio {:.2}x",
                lp / fp,
                ld / fd,
                lg / fg
            );
            out.push(serde_json::json!({
                "ratio": format!("Fast-LeWM / LeWM, {label}"), "plan": lp / fp, "dynamics": ld / fd, "flop": lg / fg,
            }));
        }
    }
    if let (Some(l), Some(f)) = (flop("lewm"), flop("fast-lewm")) {
        println!(
            "(our executed FLOPs: LeWM {:.2} / Fast-LeWM {:.2} GFLOP per iteration)",
            l / 1e9,
            f / 1e9
        );
    }
    out
}
