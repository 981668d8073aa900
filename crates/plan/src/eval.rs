//! LeWM's evaluation protocol (docs/model.md §5) with the do-nothing and random baselines on the
//! same start/goal pairs, and the timing of the paper's efficiency table.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use fastlewm_data::{Dataset, EvalPair, Starts, eval_pairs_of};
use fastlewm_env::{Env, make_env};

use crate::mpc::{Goal, PlanTiming, Planner, run_episode};
use fastlewm_infer::PlanningModel;

use crate::PlanError;
use crate::shard::Shard;
use crate::stats::{Interval, McNemar, wilson95};

/// Protocol settings; the defaults are LeWM's.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalConfig {
    pub episodes: usize,
    /// Seed of the start-row draw.
    pub seed: u64,
    /// Env steps per episode.
    pub budget: usize,
    /// Seed of CEM's sampling (episode i uses `plan_seed + 1000 i + replan`).
    pub plan_seed: u64,
    /// Only this shard's episodes (`eval --shard K/N`; crate::shard), each with the seeds it has
    /// in the whole protocol.
    #[serde(default)]
    pub shard: Option<Shard>,
    /// Which episodes the starts come from (the report records it).
    #[serde(default)]
    pub starts: Starts,
    /// The episode ids `starts` resolved to for this run and dataset (`None`: all); resolving
    /// needs the run's split, so the caller does it (fastlewm_train::start_episodes).
    #[serde(default)]
    pub start_episodes: Option<Vec<usize>>,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 50,
            seed: 42,
            budget: 50,
            plan_seed: 0,
            shard: None,
            starts: Starts::All,
            start_episodes: None,
        }
    }
}

/// One evaluated start/goal pair.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Index in the protocol's pairs (what seeds the episode's planning and baselines).
    #[serde(default)]
    pub episode: usize,
    pub start_row: usize,
    pub goal_row: usize,
    pub success: bool,
    pub steps_used: usize,
    pub noop_success: bool,
    pub random_success: bool,
}

/// Planning time as the paper's efficiency table reports it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimingReport {
    /// Total dynamics time (action encoding + latent prediction) over the eval, seconds.
    pub dynamics_s: f64,
    /// Total CEM solve time (adds image encoding, costs, sampling, data handling), seconds.
    pub cem_s: f64,
    pub plans: usize,
    pub dynamics_per_plan_s: f64,
    pub cem_per_plan_s: f64,
    pub model_calls_per_candidate: usize,
    /// Candidate plans evaluated per plan (the planner's budget).
    #[serde(default)]
    pub candidates_per_plan: f64,
}

/// Everything `fastlewm eval` writes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub env: String,
    pub model: String,
    pub variant: String,
    /// The optimiser (`cem`, `icem`, `mppi`) and its settings.
    #[serde(default = "default_planner")]
    pub planner: String,
    #[serde(default)]
    pub planner_settings: serde_json::Value,
    /// Action blocks executed per plan (LeWM: the horizon).
    #[serde(default)]
    pub receding_horizon: usize,
    /// The inference path (`fastlewm`, `fastlewm-bf16`, `burn`) and the device it ran on, as
    /// the caller that loaded the model fills them in (empty where it did not).
    #[serde(default)]
    pub engine: String,
    #[serde(default)]
    pub device: String,
    pub beta: f32,
    /// Blocks per self-consistency hop (read only when beta is not 0).
    #[serde(default)]
    pub consistency_blocks: Vec<usize>,
    /// Seed of the start-row draw.
    #[serde(default)]
    pub seed: u64,
    /// The episodes the starts were drawn from: `all` (LeWM's protocol as written; reports
    /// before this field), `train` (those the model trained on) or `held-out`.
    #[serde(default)]
    pub starts: Starts,
    /// How many episodes the starts were drawn from.
    #[serde(default)]
    pub start_episodes: usize,
    /// Episodes of the whole protocol; `episodes` of a shard's report is its own share.
    #[serde(default)]
    pub protocol_episodes: usize,
    /// The shard this report covers (`None`: every episode).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub noop_success_rate: f64,
    pub random_success_rate: f64,
    /// 95% Wilson intervals of the three rates (crate::stats), so that a reader sees how far
    /// 50 episodes pin a rate down. Reports written before them load with [0, 1] until
    /// [`EvalReport::recount`].
    #[serde(default)]
    pub success_interval: Interval,
    #[serde(default)]
    pub noop_interval: Interval,
    #[serde(default)]
    pub random_interval: Interval,
    pub timing: TimingReport,
    /// Every evaluated episode in protocol order: what the rates are counted from and what
    /// pairs two models' outcomes for [`mcnemar`].
    pub per_episode: Vec<EpisodeRecord>,
}

impl EvalReport {
    /// Sets the episode and success counts, the rates and their intervals from `per_episode`,
    /// their one source (a fresh evaluation, a merge of shards, a report read back from a
    /// version that did not record the intervals).
    pub fn recount(&mut self) {
        let records = &self.per_episode;
        let n = records.len();
        let count = |f: fn(&EpisodeRecord) -> bool| records.iter().filter(|r| f(r)).count();
        let (successes, noop, random) = (
            count(|r| r.success),
            count(|r| r.noop_success),
            count(|r| r.random_success),
        );
        let rate = |k: usize| k as f64 / n.max(1) as f64;
        self.episodes = n;
        self.successes = successes;
        self.success_rate = rate(successes);
        self.noop_success_rate = rate(noop);
        self.random_success_rate = rate(random);
        self.success_interval = wilson95(successes, n);
        self.noop_interval = wilson95(noop, n);
        self.random_interval = wilson95(random, n);
    }
}

/// The exact McNemar test of report `a` against report `b` (crate::stats::McNemar): `b`
/// counts the episodes `a` solved and `b` did not, `c` the reverse. Only meaningful on the
/// same episodes, so it refuses reports of other envs, seeds or start/goal rows (the reports
/// do not name their dataset; its rows stand in for it). `names` say where the reports came
/// from, for the errors.
pub fn mcnemar(a: &EvalReport, b: &EvalReport, names: [&str; 2]) -> Result<McNemar, String> {
    for (r, name) in [(a, names[0]), (b, names[1])] {
        if r.per_episode.is_empty() {
            return Err(format!("{name}: no per-episode outcomes, which the paired test needs"));
        }
    }
    let protocol = |r: &EvalReport| {
        format!(
            "env {}, seed {}, {} of {} protocol episodes",
            r.env, r.seed, r.episodes, r.protocol_episodes
        )
    };
    if protocol(a) != protocol(b) {
        return Err(format!(
            "{} and {} are not the same episodes: {} against {}",
            names[0],
            names[1],
            protocol(a),
            protocol(b)
        ));
    }
    let (mut wins, mut losses) = (0, 0);
    for (x, y) in a.per_episode.iter().zip(&b.per_episode) {
        if (x.episode, x.start_row, x.goal_row) != (y.episode, y.start_row, y.goal_row) {
            return Err(format!(
                "{} and {} are not the same episodes: episode {} runs rows {} -> {} in one, episode {} rows {} -> {} in the other",
                names[0], names[1], x.episode, x.start_row, x.goal_row, y.episode, y.start_row, y.goal_row
            ));
        }
        match (x.success, y.success) {
            (true, false) => wins += 1,
            (false, true) => losses += 1,
            _ => {}
        }
    }
    Ok(McNemar::exact(wins, losses))
}

impl TimingReport {
    /// The report of `plans` plans that took `dynamics_s` and `cem_s` in all and evaluated
    /// `candidates` candidate plans.
    pub fn from_totals(
        dynamics_s: f64,
        cem_s: f64,
        plans: usize,
        model_calls_per_candidate: usize,
        candidates: f64,
    ) -> Self {
        let per = plans.max(1) as f64;
        TimingReport {
            dynamics_s,
            cem_s,
            plans,
            dynamics_per_plan_s: dynamics_s / per,
            cem_per_plan_s: cem_s / per,
            model_calls_per_candidate,
            candidates_per_plan: candidates / per,
        }
    }
}

fn default_planner() -> String {
    "cem".into()
}

/// Sets `env` to the pair's start state with the goal row's state as goal.
fn prepare(env: &mut dyn Env, ds: &Dataset, pair: EvalPair) -> Result<(), PlanError> {
    env.reset_to(&ds.state(pair.start), &ds.state(pair.goal))?;
    Ok(())
}

/// Runs a fixed policy for the budget; success if the test holds after any step.
fn run_baseline(
    env: &mut dyn Env,
    goal: &[f32],
    budget: usize,
    mut act: impl FnMut() -> Vec<f32>,
) -> Result<bool, PlanError> {
    for _ in 0..budget {
        env.step(&act())?;
        if env.is_success(&env.state(), goal) {
            return Ok(true);
        }
    }
    Ok(false)
}

/// The do-nothing and random policies on one pair.
pub fn baselines(ds: &Dataset, pair: EvalPair, budget: usize, seed: u64) -> Result<(bool, bool), PlanError> {
    let mut env = make_env(&ds.meta.env)?;
    let goal = ds.state(pair.goal);
    let a = env.action_dim();
    prepare(env.as_mut(), ds, pair)?;
    let noop = run_baseline(env.as_mut(), &goal, budget, || vec![0.0; a])?;
    prepare(env.as_mut(), ds, pair)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let random = run_baseline(env.as_mut(), &goal, budget, || {
        (0..a).map(|_| rng.random_range(-1.0f32..=1.0)).collect()
    })?;
    Ok((noop, random))
}

/// Per-episode progress: (episodes done, successes so far, seconds of the last plan).
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize, f64);

/// Sees every frame of the episodes it is asked about: (episode, env steps taken, frame, goal
/// frame). `wants(episode)` says which; only those are rendered at every step.
pub struct Filming<'a> {
    pub wants: &'a dyn Fn(usize) -> bool,
    pub frame: FilmFrame<'a>,
}

/// (episode, env steps taken, frame, goal frame).
pub type FilmFrame<'a> = &'a mut dyn FnMut(usize, usize, &[u8], &[u8]);

/// Evaluates `model` with the protocol on `ds` (its env, its start/goal rule); `film`, when
/// given, sees the frames of the episodes it wants (`eval --video`).
pub fn evaluate(
    model: &mut dyn PlanningModel,
    planner: &Planner,
    ds: &Dataset,
    cfg: &EvalConfig,
    progress: Progress,
    mut film: Option<Filming>,
) -> Result<EvalReport, PlanError> {
    planner.check()?;
    ds.meta
        .check_env_states()
        .map_err(|m| PlanError::Mismatch(format!("{}: {m}", ds.dir.join("meta.json").display())))?;
    if cfg.episodes == 0 {
        return Err(PlanError::Unsupported(
            "0 evaluation episodes: a success rate needs at least 1".into(),
        ));
    }
    if model.image_size() != ds.image_size() {
        return Err(PlanError::Mismatch(format!(
            "{}: frames are {} px but the model encodes {} px",
            ds.dir.display(),
            ds.image_size(),
            model.image_size()
        )));
    }
    let pairs = eval_pairs_of(ds, cfg.start_episodes.as_deref(), cfg.episodes, cfg.seed)?;
    if let Some(shard) = cfg.shard
        && !(0..pairs.len()).any(|i| shard.holds(i))
    {
        return Err(PlanError::Unsupported(format!(
            "shard {shard} of {} episodes holds none: use at most {} shards",
            pairs.len(),
            pairs.len()
        )));
    }
    let mut env = make_env(&ds.meta.env)?;
    let mut timing = PlanTiming::default();
    let mut records = Vec::with_capacity(pairs.len());
    for (i, &pair) in pairs.iter().enumerate() {
        if cfg.shard.is_some_and(|s| !s.holds(i)) {
            continue;
        }
        prepare(env.as_mut(), ds, pair)?;
        let goal_frame = ds.frame(pair.goal);
        let goal_state = ds.state(pair.goal);
        let mut filming = film
            .as_mut()
            .filter(|f| (f.wants)(i))
            .map(|f| |step: usize, frame: &[u8]| (f.frame)(i, step, frame, goal_frame));
        let out = run_episode(
            model,
            planner,
            env.as_mut(),
            Goal {
                frame: goal_frame,
                state: &goal_state,
            },
            cfg.budget,
            cfg.plan_seed.wrapping_add(1000 * i as u64),
            filming.as_mut().map(|f| f as crate::mpc::OnFrame),
        )?;
        timing.add(&out.timing);
        let (noop, random) = baselines(ds, pair, cfg.budget, cfg.plan_seed ^ (0xba5e_0000 + i as u64))?;
        records.push(EpisodeRecord {
            episode: i,
            start_row: pair.start,
            goal_row: pair.goal,
            success: out.success,
            steps_used: out.steps,
            noop_success: noop,
            random_success: random,
        });
        let successes = records.iter().filter(|r| r.success).count();
        let last_plan = out.timing.total.as_secs_f64() / out.timing.plans.max(1) as f64;
        progress(records.len(), successes, last_plan);
    }
    let names = model.names();
    let mut report = EvalReport {
        env: ds.meta.env.clone(),
        model: names.0.to_string(),
        variant: names.1.to_string(),
        planner: planner.optimiser.name().into(),
        planner_settings: planner.optimiser.settings(),
        receding_horizon: planner.executed_blocks(),
        engine: String::new(),
        device: String::new(),
        beta: planner.beta,
        consistency_blocks: planner.hops.clone(),
        seed: cfg.seed,
        starts: cfg.starts,
        start_episodes: cfg.start_episodes.as_ref().map_or(ds.episodes(), Vec::len),
        protocol_episodes: pairs.len(),
        shard: cfg.shard,
        // Counted by `recount` below.
        episodes: 0,
        successes: 0,
        success_rate: 0.0,
        noop_success_rate: 0.0,
        random_success_rate: 0.0,
        success_interval: Interval::default(),
        noop_interval: Interval::default(),
        random_interval: Interval::default(),
        timing: TimingReport::from_totals(
            timing.dynamics.as_secs_f64(),
            timing.total.as_secs_f64(),
            timing.plans,
            model.model_calls_per_candidate(planner.horizon()),
            timing.candidates as f64,
        ),
        per_episode: records,
    };
    report.recount();
    Ok(report)
}

/// A Markdown table of several reports (one row per report); each rate with its 95% Wilson
/// interval in percent, `21/50: 42.0% [29.4, 55.8]`.
pub fn markdown_table(reports: &[EvalReport]) -> String {
    let mut s = String::from(
        "| env | model | variant | planner | beta | starts | success [95% Wilson] | do-nothing | random | calls/cand | candidates/plan | dynamics/plan (s) | solve/plan (s) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} ({} ep.) | {}/{}: {:.1}% {} | {:.1}% {} | {:.1}% {} | {} | {:.0} | {:.3} | {:.3} |\n",
            r.env,
            r.model,
            r.variant,
            r.planner,
            r.beta,
            r.starts,
            r.start_episodes,
            r.successes,
            r.episodes,
            100.0 * r.success_rate,
            r.success_interval,
            100.0 * r.noop_success_rate,
            r.noop_interval,
            100.0 * r.random_success_rate,
            r.random_interval,
            r.timing.model_calls_per_candidate,
            r.timing.candidates_per_plan,
            r.timing.dynamics_per_plan_s,
            r.timing.cem_per_plan_s
        );
    }
    s
}
