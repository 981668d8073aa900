//! `fastlewm suite`: every env, model and variant of the paper, end to end and resumable —
//! collect (or reuse) datasets, train, evaluate with LeWM's protocol over one or more seeds
//! (Fast-LeWM also with self-consistency), open-loop curves, and a report with the paper's
//! numbers beside ours.

mod curve;
mod figures;
mod paper;
mod planners;
mod recipe;
mod relations;
mod report;
mod stage;
mod training;

use std::path::{Path, PathBuf};
use std::time::Instant;

use fastlewm_data::{CollectConfig, Dataset, Starts, collect};
use fastlewm_env::Simulator;
use fastlewm_train::RunDir;

use crate::commands::eval::{self, write_json};
use crate::commands::train::model_config;
use crate::progress::bar;
pub use recipe::{EnvRecipe, Recipe};
use stage::{Ledger, Stage};

#[derive(clap::Args)]
pub struct Args {
    /// Environments, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "two-room,pusht,reacher,cube")]
    pub envs: Vec<String>,
    /// The sizes of the run: `demo` (the demo's minutes-scale CPU training on every env) or
    /// `cpu` (issue 25's measured per-env recipe, 45 minutes of training per model at most, with
    /// learning curves); docs/presets.md "Recipes".
    #[arg(long, default_value = "demo")]
    pub recipe: String,
    /// Model size preset on every env (default: the recipe's).
    #[arg(long)]
    pub preset: Option<String>,
    /// `all` (main models + the paper's ablations) or `full` (LeWM and Fast-LeWM only).
    #[arg(long, default_value = "all")]
    pub variants: String,
    /// Evaluation seeds (start/goal draws); success is averaged over them, with the spread.
    #[arg(long, value_delimiter = ',', default_value = "42")]
    pub seeds: Vec<u64>,
    /// Start sets every main evaluation runs on: `held-out` (episodes the models never trained
    /// on), `train` (LeWM's protocol on the training episodes), `all` (LeWM's as written).
    #[arg(long, value_delimiter = ',', default_value = "held-out,train")]
    pub starts: Vec<Starts>,
    #[arg(long, default_value = "results/suite")]
    pub out: PathBuf,
    /// Episodes collected per env (default: the recipe's).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Training steps per model (default: the recipe's).
    #[arg(long)]
    pub steps: Option<u64>,
    #[arg(long)]
    pub batch: Option<usize>,
    #[arg(long)]
    pub lr: Option<f64>,
    /// Evaluation episodes per seed (the protocol: 50).
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Training / collection seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub engine: crate::engine::EngineChoice,
    /// A much smaller run (a minute), for tests: few episodes, steps and CEM samples.
    #[arg(long)]
    pub quick: bool,
    /// Also compare the planners (CEM, iCEM, MPPI, gradient) at a few budgets on Two-Room and
    /// PushT, both main models (docs/planners.md).
    #[arg(long)]
    pub planners: bool,
}

/// A trained model of the suite: (key used in paths, model, variant).
pub const MAIN_MODELS: [(&str, &str, &str); 2] = [("lewm", "lewm", "full"), ("fast-lewm", "fast-lewm", "full")];
pub const ABLATION_MODELS: [(&str, &str, &str); 3] = [
    ("lewm-long-action", "lewm", "long-action"),
    ("fast-lewm-terminal-only", "fast-lewm", "terminal-only"),
    ("fast-lewm-no-state-token", "fast-lewm", "no-state-token"),
];

/// An evaluation of the suite: (row key, model key, self-consistency beta).
pub fn evaluations(ablations: bool) -> Vec<(String, &'static str, f32)> {
    let mut v = vec![
        ("lewm".to_string(), "lewm", 0.0),
        ("fast-lewm".to_string(), "fast-lewm", 0.0),
        ("fast-lewm-sc".to_string(), "fast-lewm", 1.0),
    ];
    if ablations {
        v.extend(ABLATION_MODELS.iter().map(|(k, _, _)| (k.to_string(), *k, 0.0)));
    }
    v
}

/// Where everything goes under `--out`.
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    pub fn data(&self, env: &str) -> PathBuf {
        self.root.join("data").join(env)
    }
    pub fn run(&self, env: &str, model: &str) -> PathBuf {
        self.root.join("runs").join(env).join(model)
    }
    /// An evaluation's report; LeWM's whole-dataset start set keeps the name it had before
    /// start sets, so older suite directories resume.
    pub fn eval(&self, env: &str, row: &str, starts: Starts, seed: u64) -> PathBuf {
        let name = match starts {
            Starts::All => format!("{row}-seed{seed}.json"),
            s => format!("{row}-{s}-seed{seed}.json"),
        };
        self.root.join("eval").join(env).join(name)
    }
    /// A learning-curve point: `model`'s snapshot at `step`, held-out starts.
    pub fn curve(&self, env: &str, model: &str, step: u64) -> PathBuf {
        self.root
            .join("curve")
            .join(env)
            .join(format!("{model}-step{step}.json"))
    }
    pub fn videos(&self, env: &str) -> PathBuf {
        self.root.join("videos").join(env)
    }
    pub fn openloop(&self, env: &str) -> PathBuf {
        self.root.join("openloop").join(env)
    }
}

type Work<'a> = Box<dyn FnOnce() -> anyhow::Result<()> + 'a>;

/// The simulator `env`'s data comes from in this process (MuJoCo for Cube and Reacher in a
/// build with the feature).
fn simulator(env: &str) -> anyhow::Result<Simulator> {
    Ok(Simulator::requested()?.for_env(env))
}

fn collect_stage<'a>(
    a: &'a Args,
    r: &'a EnvRecipe,
    l: &Layout,
    spec: &'static fastlewm_env::EnvSpec,
) -> anyhow::Result<(Stage, Work<'a>)> {
    let env = spec.name;
    let out = l.data(env);
    let episodes = r.episodes;
    let policy = spec.policies[0].name.to_string();
    let sim = simulator(env)?.id();
    let st = Stage {
        name: format!("collect {env}"),
        root: out.clone(),
        outputs: vec![out.clone()],
        inputs: vec![],
        // Datasets of the native simulator keep the spec they had before it was recorded.
        spec: format!(
            "episodes={episodes} policy={policy} size={} seed={}{}{}",
            r.image_size,
            a.seed,
            if r.full_length { " full-length" } else { "" },
            if sim == fastlewm_data::NATIVE {
                String::new()
            } else {
                format!(" sim={sim}")
            }
        ),
        weight: 1.0,
        resumable: false,
    };
    let work = Box::new(move || {
        let cfg = CollectConfig {
            env: env.to_string(),
            policy,
            episodes,
            image_size: r.image_size,
            seed: a.seed,
            max_steps: None,
            full_length: r.full_length,
            out,
            overwrite: true,
        };
        let pb = bar(episodes as u64, "episodes");
        let meta = collect(&cfg, |e, _| pb.set_position(e as u64))?;
        pb.finish_and_clear();
        println!(
            "      {} episodes, {} frames on {}",
            meta.episodes, meta.frames, meta.simulator
        );
        Ok(())
    });
    Ok((st, work))
}

/// Relative time of a training step of `model` (for the ETA).
fn train_weight(model: &str, steps: u64) -> f64 {
    (if model == "lewm" { 6.0 } else { 8.0 }) * steps as f64 / 300.0
}

fn train_stage<'a>(
    a: &'a Args,
    r: &'a EnvRecipe,
    l: &Layout,
    env: &'a str,
    (key, model, variant): (&'a str, &'a str, &'a str),
) -> (Stage, Work<'a>) {
    let (data, out) = (l.data(env), l.run(env, key));
    let dir = RunDir::new(&out);
    let main = MAIN_MODELS.iter().any(|m| m.0 == key);
    let steps = if main { r.steps } else { r.ablation_steps };
    let mut outputs = vec![dir.config(), dir.weights(), dir.metrics(), dir.split()];
    let snapshots = if main { r.snapshot_steps() } else { vec![] };
    outputs.extend(snapshots.iter().map(|&s| training::snapshot(&out, s)));
    let st = Stage {
        name: format!("train {env} {key}"),
        root: out.clone(),
        outputs,
        inputs: vec![data.join("meta.json"), data.join("action.npy")],
        spec: format!(
            "{model} {variant} preset={} steps={steps} batch={} lr={} seed={}{}",
            r.preset,
            r.batch,
            r.lr,
            a.seed,
            if snapshots.is_empty() {
                String::new()
            } else {
                format!(" snapshots={snapshots:?}")
            }
        ),
        weight: train_weight(model, steps),
        resumable: true,
    };
    let work = Box::new(move || {
        let ds = Dataset::open(&data)?;
        let config = model_config(model, variant, &r.preset, ds.action_dim())?;
        let (kind, variant) = config.names();
        let device = crate::engine::open_device(a.engine.device.device)?;
        let o = training::train_model(
            &out,
            &ds,
            config,
            r,
            (steps, main && r.curve_points > 0),
            a.seed,
            &device,
        )?;
        println!(
            "      loss {:.4}, validation prediction {}",
            o.last.loss,
            o.val.map_or("n/a".into(), |v| format!("{:.4}", v.prediction))
        );
        crate::commands::train::write_loss_png(&out, &format!("{env} {kind} {variant}: training loss"));
        Ok(())
    });
    (st, work)
}

/// Relative time of an evaluation (for the ETA).
fn eval_weight(r: &Recipe, model: &str, beta: f32, episodes: usize) -> f64 {
    let cost = match (model.starts_with("lewm"), beta > 0.0) {
        (true, _) => 10.0,
        (false, true) => 9.0,
        (false, false) => 5.0,
    };
    cost * episodes as f64 / 50.0 * (r.samples * r.iterations) as f64 / 9000.0
}

/// One evaluation of the suite: a row (model and beta) on one start set and seed.
struct EvalSpec<'s> {
    row: &'s str,
    model: &'s str,
    beta: f32,
    starts: Starts,
    seed: u64,
}

fn eval_stage<'a>(a: &'a Args, r: &'a Recipe, l: &Layout, env: &'a str, e: EvalSpec) -> (Stage, Work<'a>) {
    let EvalSpec {
        row,
        model,
        beta,
        starts,
        seed,
    } = e;
    let (data, run, out) = (l.data(env), l.run(env, model), l.eval(env, row, starts, seed));
    let dir = RunDir::new(&run);
    // The first seed's held-out Fast-LeWM evaluation films its first episodes for the report.
    let video =
        (row == "fast-lewm" && starts == Starts::HeldOut && seed == r.seeds[0] && r.videos > 0).then(|| l.videos(env));
    let mut outputs = vec![out.clone()];
    outputs.extend(video.clone());
    let st = Stage {
        name: match starts {
            Starts::All => format!("eval {env} {row} seed {seed}"),
            s => format!("eval {env} {row} {s} seed {seed}"),
        },
        root: out.clone(),
        outputs,
        inputs: vec![dir.config(), dir.weights(), data.join("meta.json")],
        spec: format!(
            "beta={beta} episodes={} cem={}x{}x{} budget={} engine={}{}",
            r.eval_episodes,
            r.samples,
            r.iterations,
            r.elites,
            r.budget,
            a.engine.name(),
            if video.is_some() {
                format!(" videos={}", r.videos)
            } else {
                String::new()
            }
        ),
        weight: eval_weight(r, model, beta, r.eval_episodes),
        resumable: false,
    };
    let work = Box::new(move || {
        if let Some(v) = &video
            && v.exists()
        {
            std::fs::remove_dir_all(v).map_err(|e| anyhow::anyhow!("{}: {e}", v.display()))?;
        }
        let args = eval::Args {
            beta,
            video,
            video_episodes: Some(r.videos),
            ..r.protocol((run, data), r.eval_episodes, (starts, seed), a.engine)
        };
        let report = eval::evaluate_run(&args)?;
        println!(
            "      success {}/{} ({:.0}%) on {} starts, do-nothing {:.0}%, {:.2} s per plan",
            report.successes,
            report.episodes,
            100.0 * report.success_rate,
            report.starts,
            100.0 * report.noop_success_rate,
            report.timing.cem_per_plan_s
        );
        write_json(&out, &report)
    });
    (st, work)
}

fn openloop_stage<'a>(a: &'a Args, l: &Layout, env: &'a str, models: Vec<&'a str>) -> (Stage, Work<'a>) {
    let (data, out) = (l.data(env), l.openloop(env));
    let runs: Vec<PathBuf> = models.iter().map(|m| l.run(env, m)).collect();
    let st = Stage {
        name: format!("openloop {env}"),
        root: out.clone(),
        outputs: ["json", "csv", "png", "svg"]
            .iter()
            .map(|e| out.join(format!("openloop.{e}")))
            .collect(),
        inputs: runs.iter().map(|r| RunDir::new(r).weights()).collect(),
        spec: format!("{models:?} engine={}", a.engine.name()),
        weight: 0.5,
        resumable: false,
    };
    let work = Box::new(move || {
        crate::commands::openloop::run(crate::commands::openloop::Args {
            run: runs,
            data,
            episodes: 100,
            starts: 256,
            out,
            engine: a.engine,
        })
    });
    (st, work)
}

/// The suite's stages in run order: per env, data, models, evaluations, learning curve, open
/// loop.
fn plan<'a>(a: &'a Args, r: &'a Recipe, l: &Layout) -> anyhow::Result<Vec<(Stage, Work<'a>)>> {
    let ablations = match a.variants.as_str() {
        "all" => true,
        "full" => false,
        v => anyhow::bail!("--variants: 'all' or 'full', got '{v}'"),
    };
    let mut stages = Vec::new();
    for env in &a.envs {
        let spec = fastlewm_env::env_spec(env).map_err(|e| anyhow::anyhow!("--envs: {e}"))?;
        let er = r.env(env);
        stages.push(collect_stage(a, er, l, spec)?);
        let models: Vec<_> = MAIN_MODELS
            .iter()
            .chain(if ablations { &ABLATION_MODELS[..] } else { &[] })
            .copied()
            .collect();
        for m in &models {
            stages.push(train_stage(a, er, l, env, *m));
        }
        for (row, model, beta) in evaluations(ablations) {
            for &starts in &r.starts {
                for &seed in &r.seeds {
                    let e = EvalSpec {
                        row: &row,
                        model,
                        beta,
                        starts,
                        seed,
                    };
                    stages.push(eval_stage(a, r, l, env, e));
                }
            }
        }
        stages.extend(curve::stages(a, r, l, env));
        let mut curves = vec!["lewm", "fast-lewm"];
        if ablations {
            curves.push("lewm-long-action");
        }
        stages.push(openloop_stage(a, l, env, curves));
    }
    if a.planners {
        stages.extend(planners::stages(a, r, l));
    }
    Ok(stages)
}

/// The recipe `cpu` measures Cube and Reacher on the originals' MuJoCo (issue 25 item 5): a
/// build without it must say so rather than silently report the stand-ins, unless the user
/// chose the native simulators by name.
fn check_simulators(a: &Args) -> anyhow::Result<()> {
    if a.recipe != "cpu" || a.quick || std::env::var_os("FASTLEWM_SIMULATOR").is_some() {
        return Ok(());
    }
    for env in &a.envs {
        if fastlewm_env::MUJOCO_ENVS.contains(&env.as_str()) && simulator(env)? == Simulator::Native {
            anyhow::bail!(
                "--recipe cpu measures {env} on MuJoCo, but this fastlewm was built without the `mujoco` feature: \
                 run `cargo run --release --features mujoco -- suite ...` (docs/mujoco.md), or set \
                 FASTLEWM_SIMULATOR=native to report the native stand-ins"
            );
        }
    }
    Ok(())
}

fn fmt_duration(s: f64) -> String {
    if s < 60.0 {
        return format!("{:.1}s", s.max(0.0));
    }
    let s = s as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

/// One stage's time in this invocation's report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Timing {
    pub name: String,
    /// Seconds it took when it ran (this invocation or an earlier one).
    pub seconds: f64,
    /// Whether it ran in this invocation.
    pub ran: bool,
    /// The load average when it finished, where recorded.
    pub load: Option<[f64; 3]>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(!a.seeds.is_empty(), "--seeds: give at least one seed");
    anyhow::ensure!(!a.envs.is_empty(), "--envs: give at least one env");
    anyhow::ensure!(!a.starts.is_empty(), "--starts: give at least one start set");
    check_simulators(&a)?;
    let t0 = Instant::now();
    let load_at_start = report::load_average();
    let r = Recipe::new(&a)?;
    let layout = Layout { root: a.out.clone() };
    std::fs::create_dir_all(&a.out).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    let ledger = Ledger {
        dir: a.out.join("stages"),
    };
    let stages = plan(&a, &r, &layout)?;
    let n = stages.len();
    let pending: Vec<bool> = stages.iter().map(|(s, _)| ledger.finished(s).is_none()).collect();
    let total_weight: f64 = stages
        .iter()
        .zip(&pending)
        .filter(|(_, p)| **p)
        .map(|((s, _), _)| s.weight)
        .sum();
    println!(
        "suite: {} envs, {} stages ({} to run, {} finished), recipe {}, seeds {:?}, starts {} -> {}",
        a.envs.len(),
        n,
        pending.iter().filter(|p| **p).count(),
        pending.iter().filter(|p| !**p).count(),
        r.name,
        r.seeds,
        r.starts.iter().map(|s| s.name()).collect::<Vec<_>>().join(","),
        a.out.display()
    );
    let (mut done_weight, mut spent) = (0.0, 0.0);
    let mut timings = Vec::new();
    for (i, (st, work)) in stages.into_iter().enumerate() {
        let eta = if done_weight > 0.0 {
            format!(
                ", ETA {}",
                fmt_duration((total_weight - done_weight) * spent / done_weight)
            )
        } else {
            String::new()
        };
        if !pending[i] {
            let m = ledger.finished(&st);
            println!("[{}/{n}] {}: finished earlier, skipped", i + 1, st.name);
            timings.push(Timing {
                name: st.name.clone(),
                seconds: m.as_ref().map_or(0.0, |m| m.seconds),
                ran: false,
                load: m.and_then(|m| m.load),
            });
            continue;
        }
        println!("[{}/{n}] {}{eta}", i + 1, st.name);
        let (secs, ran) = ledger.run(&st, work)?;
        if ran {
            done_weight += st.weight;
            spent += secs;
            println!("      done in {}", fmt_duration(secs));
        }
        timings.push(Timing {
            name: st.name.clone(),
            seconds: secs,
            ran,
            load: report::load_average(),
        });
    }
    let inv = report::Invocation {
        load_at_start,
        seconds: t0.elapsed().as_secs_f64(),
    };
    let md = report::write(&a, &r, &layout, &timings, &inv)?;
    println!("\n{md}");
    println!(
        "wrote {}/report.md and tables.json in {}",
        a.out.display(),
        fmt_duration(t0.elapsed().as_secs_f64())
    );
    Ok(())
}

/// Reads an eval report written by an eval stage, its intervals recounted (a stage finished
/// by an earlier version is not redone for them).
pub fn read_report(path: &Path) -> anyhow::Result<fastlewm_plan::EvalReport> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut report: fastlewm_plan::EvalReport =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    report.recount();
    Ok(report)
}
