use std::path::{Path, PathBuf};

use fastlewm_analysis::video::EpisodeVideo;
use fastlewm_data::{Dataset, Starts};
use fastlewm_plan::{EvalConfig, EvalReport, evaluate, markdown_table};

use super::planner_args::PlannerArgs;
use crate::engine::{EngineChoice, LoadedRun, load_run_for_planner};
use crate::progress::bar;

#[derive(clap::Args, Clone)]
pub struct Args {
    /// Run directory (from `fastlewm train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Dataset whose rows give the start/goal pairs.
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Self-consistency weight (the paper uses 1 for "+ self-consistency"; the release's eval
    /// configs 0).
    #[arg(long, default_value_t = 0.0)]
    pub beta: f32,
    /// Blocks per self-consistency hop, adding up to the horizon (the release's
    /// `action_num_blocks_per_step`; default 2 and the rest).
    #[arg(long, value_delimiter = ',')]
    pub consistency_blocks: Vec<usize>,
    /// Seed of the start-row draw.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Several start-row seeds (overrides --seed): one evaluation each, success averaged
    /// over them with the spread; the JSON then holds one report per seed.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Env steps per episode.
    #[arg(long, default_value_t = 50)]
    pub budget: usize,
    /// Which episodes the starts come from: `all` (LeWM's protocol as written), `train` (the
    /// episodes the run trained on) or `held-out` (its validation episodes, from RUN/split.json;
    /// or every episode when --data is a dataset the run did not train on).
    #[arg(long, default_value_t = Starts::All)]
    pub starts: Starts,
    #[command(flatten)]
    pub planner: PlannerArgs,
    #[command(flatten)]
    pub engine: EngineChoice,
    /// Evaluate only shard K of N (1-based) of the protocol's episodes: episode i when
    /// i % N == K - 1, with the seeds it has in the whole run; `fastlewm merge` joins the
    /// shards' JSON reports into the unsharded one (docs/commands.md).
    #[arg(long)]
    pub shard: Option<fastlewm_plan::Shard>,
    /// Write an animated GIF of each episode into this directory (observation, goal beside
    /// it, success marked): `episode-003-success.gif` (docs/commands.md "Figures and videos").
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Film only the first N episodes (with --video).
    #[arg(long)]
    pub video_episodes: Option<usize>,
    /// Where to write the JSON report.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

impl Args {
    /// LeWM's protocol (seed 42, budget 50, no self-consistency, fp32, no JSON) on `run` with a
    /// CEM of `(samples, iterations, elites)`: the evaluations `demo` and `suite` run.
    pub fn protocol(
        run: PathBuf,
        data: PathBuf,
        episodes: usize,
        (samples, iterations, elites): (usize, usize, usize),
        engine: EngineChoice,
    ) -> Self {
        Args {
            run,
            data,
            episodes,
            beta: 0.0,
            consistency_blocks: vec![],
            seed: 42,
            seeds: vec![],
            budget: 50,
            starts: Starts::All,
            planner: PlannerArgs::cem(samples, iterations, elites),
            engine,
            shard: None,
            video: None,
            video_episodes: None,
            out: None,
        }
    }
}

/// Evaluates a run with the protocol; shared by `eval`, `demo` and `suite`.
pub fn evaluate_run(a: &Args) -> anyhow::Result<EvalReport> {
    let ds = Dataset::open(&a.data)?;
    let mut loaded = load_run_for_planner(&a.run, a.engine, &ds, a.planner.planner == "grad")?;
    evaluate_loaded(&mut loaded, &ds, a, a.seed)
}

/// The protocol with start-row seed `seed` on a run already loaded (so `--seeds` builds the
/// engine once).
fn evaluate_loaded(loaded: &mut LoadedRun, ds: &Dataset, a: &Args, seed: u64) -> anyhow::Result<EvalReport> {
    let run = &loaded.run;
    let mut planner = a
        .planner
        .planner(a.beta, run.model.frameskip, run.action_stats.clone())?;
    if !a.consistency_blocks.is_empty() {
        planner.hops = a.consistency_blocks.clone();
    }
    let start_episodes = fastlewm_train::start_episodes(&a.run, run, ds, a.starts)?;
    let cfg = EvalConfig {
        episodes: a.episodes,
        seed,
        budget: a.budget,
        plan_seed: 0,
        shard: a.shard,
        starts: a.starts,
        start_episodes,
    };
    let names = run.model.names();
    let pb = bar(a.episodes as u64, "episodes");
    pb.set_message(format!("{} {}", names.0, names.1));
    let title = format!("{} {} {}", ds.meta.env, names.0, names.1);
    let films = Films {
        dir: a.video.as_deref(),
        size: ds.image_size(),
        title: &title,
        current: std::cell::RefCell::new(None),
        error: std::cell::RefCell::new(None),
    };
    let mut successes_before = 0;
    let mut progress = |done: usize, successes: usize, plan_s: f64| {
        pb.set_position(done as u64);
        pb.set_message(format!("{} successes {successes}/{done}, {plan_s:.2} s/plan", names.0));
        films.finish(successes > successes_before);
        successes_before = successes;
    };
    let limit = a.video_episodes.unwrap_or(usize::MAX);
    let wants = |episode: usize| episode < limit;
    let mut frame = |episode: usize, step: usize, frame: &[u8], goal: &[u8]| films.frame(episode, step, frame, goal);
    let film = a.video.as_ref().map(|_| fastlewm_plan::Filming {
        wants: &wants,
        frame: &mut frame,
    });
    let mut report = evaluate(loaded.model.as_mut(), &planner, ds, &cfg, &mut progress, film)?;
    pb.finish_and_clear();
    if let Some(e) = films.error.take() {
        return Err(e);
    }
    report.engine = loaded.engine.into();
    report.device = loaded.device.description.clone();
    Ok(report)
}

/// The episode being filmed for `--video`, written as a GIF once its outcome is known.
struct Films<'a> {
    dir: Option<&'a Path>,
    size: usize,
    title: &'a str,
    current: std::cell::RefCell<Option<(usize, EpisodeVideo)>>,
    /// The first failure; evaluation goes on and reports it at the end.
    error: std::cell::RefCell<Option<anyhow::Error>>,
}

impl Films<'_> {
    fn frame(&self, episode: usize, step: usize, frame: &[u8], goal: &[u8]) {
        let mut cur = self.current.borrow_mut();
        if cur.as_ref().is_none_or(|(e, _)| *e != episode) {
            match EpisodeVideo::new(self.size, goal) {
                Ok(v) => *cur = Some((episode, v.with_title(format!("{}, episode {episode}", self.title)))),
                Err(e) => return self.fail(anyhow::anyhow!(e)),
            }
        }
        if let Some((_, v)) = cur.as_mut()
            && let Err(e) = v.push(step, frame)
        {
            self.fail(anyhow::anyhow!(e));
        }
    }

    /// The episode just evaluated ended with `success`: writes its video, if it was filmed.
    fn finish(&self, success: bool) {
        let (Some(dir), Some((episode, video))) = (self.dir, self.current.borrow_mut().take()) else {
            return;
        };
        let name = |outcome: &str| dir.join(format!("episode-{episode:03}-{outcome}.gif"));
        let (path, other) = if success {
            (name("success"), name("failure"))
        } else {
            (name("failure"), name("success"))
        };
        // This episode's video from an earlier evaluation with the other outcome (fastlewm's
        // own file, by its name) would contradict the new one.
        let _ = std::fs::remove_file(other);
        let written = std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))
            .and_then(|_| video.write(&path, success).map_err(|e| anyhow::anyhow!(e)));
        if let Err(e) = written {
            self.fail(e);
        }
    }

    fn fail(&self, e: anyhow::Error) {
        self.error.borrow_mut().get_or_insert(e);
    }
}

/// Writes JSON whole or not at all (fastlewm-files).
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)? + "\n";
    fastlewm_files::write_file(path, text.as_bytes()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    for out in a.out.iter().chain(&a.video) {
        fastlewm_data::replace::check_outside(out, &[&a.run, &a.data])?;
    }
    anyhow::ensure!(
        a.video.is_none() || a.seeds.is_empty(),
        "--video films one evaluation: give one --seed, not --seeds"
    );
    if let Some(dir) = &a.video {
        // An unwritable directory fails now, not after the whole evaluation.
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    }
    if a.seeds.is_empty() {
        let report = evaluate_run(&a)?;
        print!("{}", markdown_table(std::slice::from_ref(&report)));
        if let Some(out) = &a.out {
            write_json(out, &report)?;
            println!("wrote {}", out.display());
        }
        return Ok(());
    }
    let ds = Dataset::open(&a.data)?;
    let mut loaded = load_run_for_planner(&a.run, a.engine, &ds, a.planner.planner == "grad")?;
    let mut reports = Vec::new();
    for &seed in &a.seeds {
        reports.push(evaluate_loaded(&mut loaded, &ds, &a, seed)?);
    }
    print!("{}", markdown_table(&reports));
    let rates: Vec<f64> = reports.iter().map(|r| 100.0 * r.success_rate).collect();
    let (mean, sd) = mean_sd(&rates);
    let noop: Vec<f64> = reports.iter().map(|r| 100.0 * r.noop_success_rate).collect();
    let (noop_mean, noop_sd) = mean_sd(&noop);
    // Every seed's episodes together: the interval of the rate over all of them.
    let (successes, episodes) = reports
        .iter()
        .fold((0, 0), |t, r| (t.0 + r.successes, t.1 + r.episodes));
    println!(
        "success over seeds {:?}: {mean:.1} ± {sd:.1}% (min {:.0}, max {:.0}; pooled {successes}/{episodes} {}); do-nothing {noop_mean:.1} ± {noop_sd:.1}%",
        a.seeds,
        rates.iter().copied().fold(f64::INFINITY, f64::min),
        rates.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        fastlewm_plan::wilson95(successes, episodes)
    );
    if let Some(out) = &a.out {
        write_json(out, &reports)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// Mean and (population) standard deviation.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt())
}
