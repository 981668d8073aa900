//! `fastlewm bench`: env throughput, CEM plan timing per engine, and the side-by-side plan
//! benchmark against the PyTorch reference (`--compare-torch`); training throughput lives in
//! `bench_train`.

use std::collections::BTreeMap;
use std::time::Instant;

use fastlewm_data::ActionStats;
use fastlewm_env::{RgbImage, make_env, make_policy};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner, PlanningModel};

use crate::commands::torch_ref::{self, Budget, TORCH_ENGINES};
use crate::engine::{EngineKind, model_names, planning_model};

/// fp32 peak of the project machine: 2 cores x 2 FMA units x 16 lanes x 2 x 2.6 GHz.
pub(crate) const PEAK_GFLOPS: f64 = 332.8;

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
        /// Size preset (default: tiny; paper with --compare-torch).
        #[arg(long)]
        preset: Option<String>,
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        #[arg(long, default_value_t = 300)]
        samples: usize,
        #[arg(long, default_value_t = 30)]
        iterations: usize,
        /// Engines to time, in this order.
        #[arg(long, value_enum, value_delimiter = ',', default_value = "fused,burn")]
        engine: Vec<EngineKind>,
        /// bf16: time the fused engines in bf16 on AMX (the same as `--engine fused-bf16`).
        #[arg(long, value_enum, default_value_t = crate::engine::PrecisionArg::Fp32)]
        precision: crate::engine::PrecisionArg,
        /// Write the measurements as JSON here.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
        /// Also run the PyTorch reference (bench/torch, eager and torch.compile), interleaved
        /// with the engines above; sets up .cache/torch-venv on first use.
        #[arg(long)]
        compare_torch: bool,
        /// Time these trained (or imported, e.g. `import-lewm`) runs instead of fresh models
        /// at a preset (repeat the flag); frames come from the run's own env.
        #[arg(long, conflicts_with_all = ["preset", "compare_torch"])]
        run: Vec<std::path::PathBuf>,
    },
    /// Training throughput (clips/s) of the trainer's step for LeWM and Fast-LeWM at a preset
    /// (default small), median over rounds; `--compare-torch` adds the PyTorch reference.
    Train(crate::commands::bench_train::Args),
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Env {
            env,
            image_size,
            steps,
            repeats,
        } => bench_env(&env, &image_size, steps, repeats),
        Command::Train(a) => crate::commands::bench_train::run(a),
        Command::Plan {
            preset,
            repeats,
            samples,
            iterations,
            engine,
            precision,
            json,
            compare_torch,
            run,
        } => {
            let mut engine = engine
                .into_iter()
                .map(|e| e.at(precision))
                .collect::<anyhow::Result<Vec<_>>>()?;
            engine.dedup();
            let preset = preset.unwrap_or_else(|| if compare_torch { "paper" } else { "tiny" }.into());
            if !run.is_empty() {
                let setups = run
                    .iter()
                    .map(|r| run_setup(r, samples, iterations))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                bench_setups(setups, "run", &engine, repeats, samples, iterations, json.as_deref())
            } else if compare_torch {
                compare_plan(&preset, &engine, repeats, samples, iterations, json.as_deref())
            } else {
                bench_plan(&preset, &engine, repeats, samples, iterations, json.as_deref())
            }
        }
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

/// Everything one model's plan benchmark needs, the same for every engine.
struct PlanSetup {
    config: ModelConfig,
    model: WorldModel,
    planner: Planner,
    frame: Vec<u8>,
    goal_frame: Vec<u8>,
}

/// A trained run's model, action statistics and two frames of its env at its image size.
fn run_setup(dir: &std::path::Path, samples: usize, iterations: usize) -> anyhow::Result<PlanSetup> {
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
    Planner {
        cem: CemConfig {
            samples,
            iterations,
            elites: 30.min(samples),
            ..Default::default()
        },
        beta: 0.0,
        frameskip,
        stats,
    }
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
fn plan_setup(preset: &str, kind: ModelKind, samples: usize, iterations: usize) -> anyhow::Result<PlanSetup> {
    let a = 2;
    let config = ModelConfig::preset(preset, kind, a)?;
    let s = config.encoder.image_size;
    let device = fastlewm_train::cpu_device();
    device.seed(0);
    let model = fastlewm_engine::randomise(WorldModel::new(&config, &device)?, 0.05);
    let planner = cem_planner(
        samples,
        iterations,
        5,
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

fn bench_plan(
    preset: &str,
    engines: &[EngineKind],
    repeats: usize,
    samples: usize,
    iterations: usize,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let setups = [ModelKind::Lewm, ModelKind::FastLewm]
        .into_iter()
        .map(|kind| plan_setup(preset, kind, samples, iterations))
        .collect::<anyhow::Result<Vec<_>>>()?;
    bench_setups(setups, preset, engines, repeats, samples, iterations, json)
}

/// Times every setup on every engine; `preset` labels the rows ("run" for trained runs).
fn bench_setups(
    setups: Vec<PlanSetup>,
    preset: &str,
    engines: &[EngineKind],
    repeats: usize,
    samples: usize,
    iterations: usize,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let peak = PEAK_GFLOPS;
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
        let flops = fastlewm_engine::plan_dynamics_flops(&config, samples, 5);
        for &engine in engines {
            let mut m = planning_model(model.clone(), engine)?;
            let goal = m.encode(&goal_frame, 1);
            let t = fastlewm_engine::time_plan(m.as_mut(), &planner, &frame, &goal, repeats)?;
            let gflop = match engine {
                EngineKind::Fused | EngineKind::FusedBf16 => flops.executed,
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

/// One engine of the comparison: ours (fused or burn) or the PyTorch reference.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Contender {
    Ours(EngineKind),
    Torch(&'static str),
}

impl Contender {
    fn name(self) -> &'static str {
        match self {
            Contender::Ours(e) => e.name(),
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

/// Median and extremes of a set of timings.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

pub(crate) fn spread(values: impl Iterator<Item = f64>) -> Spread {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    Spread {
        median: v[v.len() / 2],
        min: v[0],
        max: v[v.len() - 1],
    }
}

/// One model on every engine: our planning models (each with its own encoded goal) and the
/// FLOP counts from the shapes.
struct CompareModel {
    name: &'static str,
    config: ModelConfig,
    planner: Planner,
    frame: Vec<u8>,
    ours: Vec<(EngineKind, Box<dyn PlanningModel>, Vec<f32>)>,
    flops: fastlewm_engine::DynamicsFlops,
    parameters: BTreeMap<String, usize>,
}

/// The progress line of an interleaved side-by-side round (round 0 is the untimed warm-up).
pub(crate) fn announce_round(round: usize, repeats: usize) {
    let warm_up = if round == 0 {
        " (warm-up; compiles torch.compile)"
    } else {
        ""
    };
    eprintln!("round {round} of {repeats}{warm_up}");
}

pub(crate) fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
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
fn compare_plan(
    preset: &str,
    engines: &[EngineKind],
    repeats: usize,
    samples: usize,
    iterations: usize,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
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
        for &engine in engines {
            let mut m = planning_model(model.clone(), engine)?;
            let goal = m.encode(&goal_frame, 1);
            ours.push((engine, m, goal));
        }
        models.push(CompareModel {
            name: model_names(&config).0,
            flops: fastlewm_engine::plan_dynamics_flops(&config, samples, config.horizon),
            config,
            planner,
            frame,
            ours,
            parameters,
        });
    }
    let configs: Vec<ModelConfig> = models.iter().map(|m| m.config.clone()).collect();
    let mut torch = torch_ref::TorchWorker::start(&python, &configs, budget)?;
    for m in &models {
        let t = torch
            .model(m.name)
            .ok_or_else(|| anyhow::anyhow!("the torch script did not build {}", m.name))?;
        torch_ref::check_counts(m.name, &m.parameters, &t.parameters, t.total)?;
    }
    let load_start = loadavg();
    println!(
        "preset {preset}, {samples} x {iterations} CEM, H = 5, fp32; torch {} ({} threads); load average {load_start}",
        torch.torch_version, torch.threads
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
        .map(|&e| Contender::Ours(e))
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
                    Contender::Ours(engine) => {
                        let (_, model, goal) = m.ours.iter_mut().find(|(e, _, _)| *e == engine).expect("built above");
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
                        eprintln!("{} on {}: {e}", m.name, c.name());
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
                Contender::Ours(EngineKind::Fused | EngineKind::FusedBf16) => m.flops.executed,
                Contender::Ours(EngineKind::Burn) => m.flops.reference,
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
                engine: c.name(),
                result,
                note: notes.get(&(mi, ci)).cloned(),
            });
        }
    }
    print_comparison(&outcomes, iterations);
    let targets = print_targets(&outcomes, &models, &torch);
    println!("load average before {load_start}, after {load_end}");
    if let Some(path) = json {
        let results: Vec<serde_json::Value> = outcomes.iter().map(|o| outcome_json(o, iterations, repeats)).collect();
        let value = serde_json::json!({
            "peak_gflops": PEAK_GFLOPS, "preset": preset, "samples": samples, "iterations": iterations,
            "repeats": repeats, "torch": torch.torch_version, "torch_threads": torch.threads,
            "loadavg_start": load_start, "loadavg_end": load_end,
            "parameters": models.iter().map(|m| (m.name, m.parameters.values().sum::<usize>())).collect::<BTreeMap<_, _>>(),
            "results": results, "targets": targets,
        });
        crate::commands::eval::write_json(path, &value)?;
    }
    Ok(())
}

fn outcome_json(o: &Outcome, iterations: usize, repeats: usize) -> serde_json::Value {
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
                "gflop_per_iteration": gflop, "gflops": gflops, "percent_of_peak": 100.0 * gflops / PEAK_GFLOPS,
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
fn print_comparison(outcomes: &[Outcome], iterations: usize) {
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
                println!(
                    "| {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} [{:.1}, {:.1}] | {:.3} [{:.3}, {:.3}] | {gflop:.2} | {gflops:.0} | {:.0}% | {vs} |",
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
                    100.0 * gflops / PEAK_GFLOPS
                );
            }
        }
    }
    for o in outcomes.iter().filter(|o| o.note.is_some()) {
        println!("{} on {}: {}", o.model, o.engine, o.note.as_deref().unwrap_or_default());
    }
}

/// The targets and the Fast-LeWM / LeWM ratios next to the FLOP ratios; returns them
/// for the JSON.
fn print_targets(
    outcomes: &[Outcome],
    models: &[CompareModel],
    torch: &torch_ref::TorchWorker,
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
        let pct = 100.0 * gflop * models[0].planner.cem.iterations as f64 / s / PEAK_GFLOPS;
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
