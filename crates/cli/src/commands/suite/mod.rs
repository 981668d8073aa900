//! `fastlewm suite`: every env, model and variant of the paper, end to end and resumable —
//! collect (or reuse) datasets, train, evaluate with LeWM's protocol over one or more seeds
//! (Fast-LeWM also with self-consistency), open-loop curves, and a report with the paper's
//! numbers beside ours.

mod paper;
mod planners;
mod report;
mod stage;

use std::path::{Path, PathBuf};
use std::time::Instant;

use fastlewm_data::{CollectConfig, Dataset, collect};
use fastlewm_train::RunDir;

use crate::commands::eval::{self, write_json};
use crate::commands::train::{ShortRun, model_config, short_run};
use crate::progress::bar;
use stage::{Ledger, Stage};

#[derive(clap::Args)]
pub struct Args {
    /// Environments, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "two-room,pusht,reacher,cube")]
    pub envs: Vec<String>,
    /// Model size preset (`tiny` is the CPU preset; `small` and `paper` need far longer).
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// `all` (main models + the paper's ablations) or `full` (LeWM and Fast-LeWM only).
    #[arg(long, default_value = "all")]
    pub variants: String,
    /// Evaluation seeds (start/goal draws); success is averaged over them, with the spread.
    #[arg(long, value_delimiter = ',', default_value = "42")]
    pub seeds: Vec<u64>,
    #[arg(long, default_value = "results/suite")]
    pub out: PathBuf,
    /// Episodes collected per env (default: 1000 for Two-Room, 300 for the 200-step envs).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Training steps per model.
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

/// Sizes of one suite run. The full recipe keeps LeWM's protocol (50 episodes, CEM 300 x 30)
/// and trains with the demo's CPU recipe (docs/presets.md).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Recipe {
    pub preset: String,
    pub train_steps: u64,
    pub batch: usize,
    pub lr: f64,
    pub eval_episodes: usize,
    pub samples: usize,
    pub iterations: usize,
    pub elites: usize,
    pub budget: usize,
    pub image_size: usize,
    pub seeds: Vec<u64>,
}

impl Recipe {
    fn new(a: &Args) -> Self {
        let (steps, batch, eval_episodes, samples, iterations, elites) = if a.quick {
            (4, 4, 2, 20, 2, 4)
        } else {
            (300, 32, 50, 300, 30, 30)
        };
        Recipe {
            preset: a.preset.clone(),
            train_steps: a.steps.unwrap_or(steps),
            batch: a.batch.unwrap_or(batch),
            lr: a.lr.unwrap_or(1e-3),
            eval_episodes: a.eval_episodes.unwrap_or(eval_episodes),
            samples,
            iterations,
            elites,
            budget: 50,
            image_size: 64,
            seeds: a.seeds.clone(),
        }
    }

    fn episodes(&self, a: &Args, env: &fastlewm_env::EnvSpec) -> usize {
        a.episodes.unwrap_or(if a.quick {
            env.episodes.quick
        } else {
            env.episodes.suite
        })
    }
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
    pub fn eval(&self, env: &str, row: &str, seed: u64) -> PathBuf {
        self.root.join("eval").join(env).join(format!("{row}-seed{seed}.json"))
    }
    pub fn openloop(&self, env: &str) -> PathBuf {
        self.root.join("openloop").join(env)
    }
}

type Work<'a> = Box<dyn FnOnce() -> anyhow::Result<()> + 'a>;

fn collect_stage<'a>(
    a: &'a Args,
    r: &'a Recipe,
    l: &Layout,
    spec: &'static fastlewm_env::EnvSpec,
) -> (Stage, Work<'a>) {
    let env = spec.name;
    let out = l.data(env);
    let episodes = r.episodes(a, spec);
    let policy = spec.policies[0].name.to_string();
    let st = Stage {
        name: format!("collect {env}"),
        root: out.clone(),
        outputs: vec![out.clone()],
        inputs: vec![],
        spec: format!(
            "episodes={episodes} policy={policy} size={} seed={}",
            r.image_size, a.seed
        ),
        weight: 1.0,
    };
    let work = Box::new(move || {
        let cfg = CollectConfig {
            env: env.to_string(),
            policy,
            episodes,
            image_size: r.image_size,
            seed: a.seed,
            max_steps: None,
            full_length: false,
            out,
            overwrite: true,
        };
        let pb = bar(episodes as u64, "episodes");
        let meta = collect(&cfg, |e, _| pb.set_position(e as u64))?;
        pb.finish_and_clear();
        println!("      {} episodes, {} frames", meta.episodes, meta.frames);
        Ok(())
    });
    (st, work)
}

fn train_stage<'a>(
    a: &'a Args,
    r: &'a Recipe,
    l: &Layout,
    env: &'a str,
    (key, model, variant): (&'a str, &'a str, &'a str),
) -> (Stage, Work<'a>) {
    let (data, out) = (l.data(env), l.run(env, key));
    let dir = RunDir::new(&out);
    let st = Stage {
        name: format!("train {env} {key}"),
        root: out.clone(),
        outputs: vec![dir.config(), dir.weights(), dir.metrics()],
        inputs: vec![data.join("meta.json"), data.join("action.npy")],
        spec: format!(
            "{model} {variant} preset={} steps={} batch={} lr={} seed={}",
            r.preset, r.train_steps, r.batch, r.lr, a.seed
        ),
        weight: if model == "lewm" { 6.0 } else { 8.0 } * r.train_steps as f64 / 300.0,
    };
    let work = Box::new(move || {
        let ds = Dataset::open(&data)?;
        let config = model_config(model, variant, &r.preset, ds.action_dim())?;
        let device = crate::engine::open_device(a.engine.device.device)?;
        let o = short_run(
            &out,
            &ds,
            config,
            ShortRun {
                batch: r.batch,
                steps: r.train_steps,
                lr: r.lr,
                seed: a.seed,
            },
            &device,
        )?;
        println!(
            "      loss {:.4}, validation prediction {}",
            o.last.loss,
            o.val.map_or("n/a".into(), |v| format!("{:.4}", v.prediction))
        );
        Ok(())
    });
    (st, work)
}

fn eval_stage<'a>(
    a: &'a Args,
    r: &'a Recipe,
    l: &Layout,
    env: &'a str,
    (row, model, beta): (&str, &str, f32),
    seed: u64,
) -> (Stage, Work<'a>) {
    let (data, run, out) = (l.data(env), l.run(env, model), l.eval(env, row, seed));
    let dir = RunDir::new(&run);
    let cost = match (model.starts_with("lewm"), beta > 0.0) {
        (true, _) => 10.0,
        (false, true) => 9.0,
        (false, false) => 5.0,
    };
    let st = Stage {
        name: format!("eval {env} {row} seed {seed}"),
        root: out.clone(),
        outputs: vec![out.clone()],
        inputs: vec![dir.config(), dir.weights(), data.join("meta.json")],
        spec: format!(
            "beta={beta} episodes={} cem={}x{}x{} budget={} engine={}",
            r.eval_episodes,
            r.samples,
            r.iterations,
            r.elites,
            r.budget,
            a.engine.name()
        ),
        weight: cost * r.eval_episodes as f64 / 50.0 * (r.samples * r.iterations) as f64 / 9000.0,
    };
    let work = Box::new(move || {
        let cem = (r.samples, r.iterations, r.elites);
        let args = eval::Args {
            beta,
            seed,
            budget: r.budget,
            ..eval::Args::protocol(run, data, r.eval_episodes, cem, a.engine)
        };
        let report = eval::evaluate_run(&args)?;
        println!(
            "      success {}/{} ({:.0}%), do-nothing {:.0}%, {:.2} s per plan",
            report.successes,
            report.episodes,
            100.0 * report.success_rate,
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

/// The suite's stages in run order: per env, data, models, evaluations, open loop.
fn plan<'a>(a: &'a Args, r: &'a Recipe, l: &Layout) -> anyhow::Result<Vec<(Stage, Work<'a>)>> {
    let ablations = match a.variants.as_str() {
        "all" => true,
        "full" => false,
        v => anyhow::bail!("--variants: 'all' or 'full', got '{v}'"),
    };
    let mut stages = Vec::new();
    for env in &a.envs {
        let spec = fastlewm_env::env_spec(env).map_err(|e| anyhow::anyhow!("--envs: {e}"))?;
        stages.push(collect_stage(a, r, l, spec));
        let models: Vec<_> = MAIN_MODELS
            .iter()
            .chain(if ablations { &ABLATION_MODELS[..] } else { &[] })
            .copied()
            .collect();
        for m in &models {
            stages.push(train_stage(a, r, l, env, *m));
        }
        for (row, model, beta) in evaluations(ablations) {
            for &seed in &r.seeds {
                stages.push(eval_stage(a, r, l, env, (&row, model, beta), seed));
            }
        }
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

pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(!a.seeds.is_empty(), "--seeds: give at least one seed");
    anyhow::ensure!(!a.envs.is_empty(), "--envs: give at least one env");
    let t0 = Instant::now();
    let r = Recipe::new(&a);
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
        "suite: {} envs, {} stages ({} to run, {} finished), preset {}, seeds {:?} -> {}",
        a.envs.len(),
        n,
        pending.iter().filter(|p| **p).count(),
        pending.iter().filter(|p| !**p).count(),
        r.preset,
        r.seeds,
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
            timings.push((st.name.clone(), m.map_or(0.0, |m| m.seconds), false));
            continue;
        }
        println!("[{}/{n}] {}{eta}", i + 1, st.name);
        let (secs, ran) = ledger.run(&st, work)?;
        if ran {
            done_weight += st.weight;
            spent += secs;
            println!("      done in {}", fmt_duration(secs));
        }
        timings.push((st.name.clone(), secs, ran));
    }
    let md = report::write(&a, &r, &layout, &timings)?;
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
