//! Learning curves: each main model's snapshots (suite::training) evaluated on held-out starts
//! with the first seed, beside its validation loss at the same step, so the recipe's training
//! budget can be read off (issue 25 item 3). The last point is the main evaluation itself.

use std::fmt::Write as _;
use std::path::Path;

use fastlewm_data::Starts;
use fastlewm_plan::EvalReport;
use fastlewm_train::RunDir;

use super::stage::Stage;
use super::{Args, Layout, MAIN_MODELS, Recipe, Work, read_report, training};
use crate::commands::eval::{self, write_json};

/// The start set the curve is measured on: held-out where the suite evaluates it.
pub fn curve_starts(r: &Recipe) -> Starts {
    if r.starts.contains(&Starts::HeldOut) {
        Starts::HeldOut
    } else {
        r.starts[0]
    }
}

/// The curve's evaluation stages of `env`: every snapshot of both main models.
pub fn stages<'a>(a: &'a Args, r: &'a Recipe, l: &Layout, env: &'a str) -> Vec<(Stage, Work<'a>)> {
    let er = r.env(env);
    let (seed, starts) = (r.seeds[0], curve_starts(r));
    let mut v: Vec<(Stage, Work<'a>)> = Vec::new();
    for (key, model, _) in MAIN_MODELS {
        for step in er.snapshot_steps() {
            let run = training::snapshot(&l.run(env, key), step);
            let (data, out) = (l.data(env), l.curve(env, key, step));
            let dir = RunDir::new(&run);
            let st = Stage {
                name: format!("curve {env} {key} step {step}"),
                root: out.clone(),
                outputs: vec![out.clone()],
                inputs: vec![dir.config(), dir.weights(), data.join("meta.json")],
                spec: format!(
                    "episodes={} cem={}x{}x{} budget={} seed={seed} starts={starts} engine={}",
                    r.curve_episodes,
                    r.samples,
                    r.iterations,
                    r.elites,
                    r.budget,
                    a.engine.name()
                ),
                weight: super::eval_weight(r, model, 0.0, r.curve_episodes),
                resumable: false,
            };
            let work: Work<'a> = Box::new(move || {
                let args = r.protocol((run, data), r.curve_episodes, (starts, seed), a.engine);
                let report = eval::evaluate_run(&args)?;
                println!(
                    "      step {step}: success {}/{} ({:.0}%)",
                    report.successes,
                    report.episodes,
                    100.0 * report.success_rate
                );
                write_json(&out, &report)
            });
            v.push((st, work));
        }
    }
    v
}

/// One point of a learning curve.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CurvePoint {
    pub step: u64,
    /// Training seconds up to this step (over every invocation), when recorded.
    pub train_seconds: Option<f64>,
    /// The validation prediction loss logged nearest this step, at or before it.
    pub val_prediction: Option<f64>,
    pub successes: usize,
    pub episodes: usize,
    pub success: f64,
    pub lower: f64,
    pub upper: f64,
}

/// The validation prediction losses of `metrics.csv` as (step, loss).
pub fn val_losses(run: &Path) -> Vec<(u64, f64)> {
    let Ok(text) = std::fs::read_to_string(RunDir::new(run).metrics()) else {
        return vec![];
    };
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            (f.get(2) == Some(&"val")).then_some(())?;
            Some((f.first()?.parse().ok()?, f.get(4)?.parse().ok()?))
        })
        .collect()
}

fn point(step: u64, seconds: Option<f64>, val: &[(u64, f64)], rep: &EvalReport) -> CurvePoint {
    CurvePoint {
        step,
        train_seconds: seconds,
        val_prediction: val.iter().rev().find(|(s, _)| *s <= step).map(|(_, v)| *v),
        successes: rep.successes,
        episodes: rep.episodes,
        success: rep.success_rate,
        lower: rep.success_interval.lower,
        upper: rep.success_interval.upper,
    }
}

/// The curve of `key` on `env` so far: its finished snapshot evaluations and the main one.
pub fn points(r: &Recipe, l: &Layout, env: &str, key: &str) -> Vec<CurvePoint> {
    let er = r.env(env);
    let run = l.run(env, key);
    let val = val_losses(&run);
    let mut v: Vec<CurvePoint> = er
        .snapshot_steps()
        .into_iter()
        .filter_map(|step| {
            let rep = read_report(&l.curve(env, key, step)).ok()?;
            let secs = training::read_seconds(&training::snapshot(&run, step)).map(|s| s.seconds);
            Some(point(step, secs, &val, &rep))
        })
        .collect();
    if let Ok(rep) = read_report(&l.eval(env, key, curve_starts(r), r.seeds[0])) {
        let secs = training::read_seconds(&run)
            .filter(|s| s.step == er.steps)
            .map(|s| s.seconds);
        v.push(point(er.steps, secs, &val, &rep));
    }
    v
}

/// One model's learning curve on one env: (env, model key, points).
pub type Curve = (String, String, Vec<CurvePoint>);

/// The report's learning-curve section (a table, and a figure per env under `curves/`) and its
/// curves; empty when the recipe draws no curve.
pub fn section(r: &Recipe, l: &Layout, envs: &[String]) -> anyhow::Result<(String, Vec<Curve>)> {
    let mut md = String::new();
    let mut all = Vec::new();
    for env in envs {
        if r.env(env).curve_points == 0 {
            continue;
        }
        let mut series = Vec::new();
        for (key, _, _) in MAIN_MODELS {
            let pts = points(r, l, env, key);
            for p in &pts {
                let _ = writeln!(
                    md,
                    "| {env} | {key} | {} | {} | {} | {}/{}: {:.0} [{:.0}, {:.0}] |",
                    p.step,
                    p.train_seconds.map_or("–".into(), |s| format!("{:.1}", s / 60.0)),
                    p.val_prediction.map_or("–".into(), |v| format!("{v:.4}")),
                    p.successes,
                    p.episodes,
                    100.0 * p.success,
                    100.0 * p.lower,
                    100.0 * p.upper
                );
            }
            if !pts.is_empty() {
                series.push((key.to_string(), pts));
            }
        }
        if series.is_empty() {
            continue;
        }
        let png = l.root.join("curves").join(format!("{env}.png"));
        super::figures::learning_curve(&png, env, &series, l, r)?;
        let _ = writeln!(md, "\n![{env} learning curve](curves/{env}.png)\n");
        all.extend(series.into_iter().map(|(k, p)| (env.clone(), k, p)));
    }
    if md.is_empty() {
        return Ok((md, all));
    }
    Ok((
        format!(
            "\n## Learning curves ({} starts, seed {}, {} episodes per point)\n\n\
             Success of each main model's snapshots against training steps, with the validation prediction loss \
             at the same step; the last point is the main evaluation.\n\n\
             | env | model | step | training (min) | validation prediction loss | success % [95% Wilson] |\n\
             |---|---|---|---|---|---|\n{md}",
            curve_starts(r),
            r.seeds[0],
            r.curve_episodes
        ),
        all,
    ))
}
