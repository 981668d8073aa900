//! `suite --planners`: every planner on Two-Room and PushT with LeWM's protocol (the same starts
//! for all: the first seed), both main models, at a few budgets each; the report's "Planners"
//! section gives success with its 95% Wilson interval against seconds per plan, as a table and a
//! chart per env and model (docs/planners.md). CEM at 300 x 30 is the suite's own main
//! evaluation, read from its report; every other point is a stage of its own (resumable).

use std::fmt::Write as _;
use std::path::PathBuf;

use fastlewm_analysis::tradeoff::{Point, Series, write_tradeoff};
use fastlewm_data::Starts;
use fastlewm_train::RunDir;

use super::stage::Stage;
use super::{Args, Layout, MAIN_MODELS, Recipe, Work, read_report};
use crate::commands::eval::{self, write_json};
use crate::commands::planner_args::PlannerArgs;

/// The envs the comparison runs on.
pub const ENVS: [&str; 2] = ["two-room", "pusht"];

/// A planner at one budget: its label (also its file name) and flags.
pub struct Setting {
    pub label: &'static str,
    pub planner: PlannerArgs,
}

fn with(planner: &str, samples: usize, iterations: Option<usize>, elites: usize) -> PlannerArgs {
    PlannerArgs {
        planner: planner.into(),
        iterations,
        ..PlannerArgs::cem(samples, 0, elites)
    }
}

/// The budgets compared (besides CEM 300 x 30, the main evaluation): roughly 1/3 and 1/10 of
/// CEM's 9,000 candidates per plan for each sampler, and gradient planning alone and as a
/// hybrid. `--quick` shrinks them to seconds.
pub fn settings(quick: bool) -> Vec<Setting> {
    if quick {
        let grad = PlannerArgs {
            starts: Some(2),
            steps: Some(2),
            ..with("grad", 10, None, 2)
        };
        return vec![
            Setting {
                label: "icem-10x2",
                planner: with("icem", 10, Some(2), 2),
            },
            Setting {
                label: "mppi-10x2",
                planner: with("mppi", 10, Some(2), 2),
            },
            Setting {
                label: "grad-2x2",
                planner: grad,
            },
        ];
    }
    let grad = |starts, steps, cem| PlannerArgs {
        starts: Some(starts),
        steps: Some(steps),
        cem_iterations: cem,
        ..with("grad", 300, None, 30)
    };
    vec![
        Setting {
            label: "cem-300x10",
            planner: with("cem", 300, Some(10), 30),
        },
        Setting {
            label: "cem-100x9",
            planner: with("cem", 100, Some(9), 10),
        },
        Setting {
            label: "icem-300x10",
            planner: with("icem", 300, Some(10), 30),
        },
        Setting {
            label: "icem-100x10",
            planner: with("icem", 100, Some(10), 10),
        },
        Setting {
            label: "mppi-300x30",
            planner: with("mppi", 300, Some(30), 30),
        },
        Setting {
            label: "mppi-300x10",
            planner: with("mppi", 300, Some(10), 30),
        },
        Setting {
            label: "mppi-100x9",
            planner: with("mppi", 100, Some(9), 10),
        },
        Setting {
            label: "grad-16x30",
            planner: grad(16, 30, None),
        },
        Setting {
            label: "grad-cem3+16x10",
            planner: grad(16, 10, Some(3)),
        },
    ]
}

fn out_path(l: &Layout, env: &str, model: &str, label: &str) -> PathBuf {
    l.root.join("planners").join(env).join(format!("{model}-{label}.json"))
}

/// One comparison stage: `setting` on `model` in `env`, the first seed's starts.
pub fn stage<'a>(
    a: &'a Args,
    r: &'a Recipe,
    l: &Layout,
    env: &'a str,
    model: &'a str,
    setting: Setting,
) -> (Stage, Work<'a>) {
    let (data, run, out) = (l.data(env), l.run(env, model), out_path(l, env, model, setting.label));
    let dir = RunDir::new(&run);
    let p = setting.planner;
    let (seed, starts) = (r.seeds[0], r.starts[0]);
    let st = Stage {
        name: format!("planner {env} {model} {}", setting.label),
        root: out.clone(),
        outputs: vec![out.clone()],
        inputs: vec![dir.config(), dir.weights(), data.join("meta.json")],
        spec: format!(
            "{p:?} episodes={} budget={} seed={seed} engine={}{}",
            r.eval_episodes,
            r.budget,
            a.engine.name(),
            // Older directories' stages ran on every episode's starts.
            if starts == Starts::All {
                String::new()
            } else {
                format!(" starts={starts}")
            }
        ),
        weight: if model == "lewm" { 4.0 } else { 2.0 } * r.eval_episodes as f64 / 50.0,
        resumable: false,
    };
    let work = Box::new(move || {
        let args = eval::Args {
            planner: p,
            ..r.protocol((run, data), r.eval_episodes, (starts, seed), a.engine)
        };
        let report = eval::evaluate_run(&args)?;
        println!(
            "      success {}/{} ({:.0}%), {:.3} s and {:.0} candidates per plan",
            report.successes,
            report.episodes,
            100.0 * report.success_rate,
            report.timing.cem_per_plan_s,
            report.timing.candidates_per_plan
        );
        write_json(&out, &report)
    });
    (st, work)
}

/// Every comparison stage for the envs of `--envs` the comparison covers.
pub fn stages<'a>(a: &'a Args, r: &'a Recipe, l: &Layout) -> Vec<(Stage, Work<'a>)> {
    let mut v = Vec::new();
    for env in ENVS.iter().filter(|e| a.envs.iter().any(|x| x == *e)) {
        for (model, _, _) in MAIN_MODELS {
            for s in settings(a.quick) {
                v.push(stage(a, r, l, env, model, s));
            }
        }
    }
    v
}

/// The report's "Planners" section and its charts (`planners/ENV-MODEL.png`); empty when no
/// comparison stage has finished.
pub fn section(a: &Args, r: &Recipe, l: &Layout) -> anyhow::Result<String> {
    let (mut md, mut figures) = (String::new(), String::new());
    let mut rows = 0;
    for env in ENVS.iter().filter(|e| a.envs.iter().any(|x| x == *e)) {
        for (model, _, _) in MAIN_MODELS {
            let main = l.eval(env, model, r.starts[0], r.seeds[0]);
            let mut found: Vec<(String, fastlewm_plan::EvalReport)> = Vec::new();
            if let Ok(rep) = read_report(&main) {
                found.push((format!("cem-{}x{}", r.samples, r.iterations), rep));
            }
            for s in settings(a.quick) {
                if let Ok(rep) = read_report(&out_path(l, env, model, s.label)) {
                    found.push((s.label.to_string(), rep));
                }
            }
            if found.len() < 2 {
                continue;
            }
            let mut series: Vec<Series> = Vec::new();
            for (i, (label, rep)) in found.iter().enumerate() {
                let (lo, hi) = (rep.success_interval.lower, rep.success_interval.upper);
                rows += 1;
                // Reports written before the count was recorded: the main CEM's is its budget.
                let candidates = match rep.timing.candidates_per_plan {
                    c if c > 0.0 => c,
                    _ if i == 0 && label.starts_with("cem-") => (r.samples * r.iterations) as f64,
                    c => c,
                };
                let _ = writeln!(
                    md,
                    "| {env} | {model} | {label} | {:.0} | {:.3} | {:.0} [{:.0}, {:.0}] | {:.0} |",
                    candidates,
                    rep.timing.cem_per_plan_s,
                    100.0 * rep.success_rate,
                    100.0 * lo,
                    100.0 * hi,
                    100.0 * rep.noop_success_rate
                );
                let point = Point {
                    seconds: rep.timing.cem_per_plan_s,
                    success: rep.success_rate,
                    low: lo,
                    high: hi,
                };
                match series.iter_mut().find(|s| s.label == rep.planner) {
                    Some(s) => s.points.push(point),
                    None => series.push(Series {
                        label: rep.planner.clone(),
                        points: vec![point],
                    }),
                }
            }
            for s in &mut series {
                s.points.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
            }
            let png = l.root.join("planners").join(format!("{env}-{model}.png"));
            write_tradeoff(&png, &series, &format!("{env} {model}: success vs time per plan"))
                .map_err(|e| anyhow::anyhow!(e))?;
            let _ = writeln!(figures, "![{env} {model}](planners/{env}-{model}.png)\n");
        }
    }
    if rows == 0 {
        return Ok(String::new());
    }
    Ok(format!(
        "\n## Planners (success against time per plan; seed {}, {} starts, {} episodes)\n\n\
         | env | model | planner | candidates / plan | seconds / plan | success % [95% Wilson] | do-nothing % |\n\
         |---|---|---|---|---|---|---|\n{md}\n{figures}",
        r.seeds[0], r.starts[0], r.eval_episodes
    ))
}
