//! The suite's report: the paper's tables (main success, ablation, efficiency, open-loop) with
//! our numbers beside docs/model.md §7's, the set-up (preset, data sizes, seeds, machine), how long
//! each stage took, and where our relations differ from the paper's. Read back from the
//! stages' files, so a resumed suite reports everything it holds.

use std::fmt::Write;

use fastlewm_data::{Dataset, Starts};
use fastlewm_plan::eval::EpisodeRecord;
use fastlewm_plan::{EvalReport, Interval, McNemar, mcnemar, wilson95};
use serde::Serialize;

use super::paper;
use super::{ABLATION_MODELS, Args, Layout, Recipe, read_report};

/// Which evaluations a table reads: the start set and the seeds.
#[derive(Clone, Copy)]
pub struct Sel<'r> {
    pub r: &'r Recipe,
    pub starts: Starts,
}

/// Success (%) of one row on one env over the seeds.
#[derive(Serialize, Clone, Copy)]
pub struct Cell {
    pub mean: f64,
    /// Over seeds; NaN (serialised as null) for the average over envs.
    pub sd: f64,
    pub seeds: usize,
    /// The 95% Wilson interval (as a fraction) of the seeds' episodes pooled; none for the
    /// average over envs.
    pub interval: Option<Interval>,
}

fn cell(values: &[f64]) -> Option<Cell> {
    if values.is_empty() {
        return None;
    }
    let (mean, sd) = crate::commands::eval::mean_sd(values);
    Some(Cell {
        mean,
        sd,
        seeds: values.len(),
        interval: None,
    })
}

fn show(c: Option<Cell>) -> String {
    let interval = |c: &Cell| {
        c.interval.map_or(String::new(), |i| {
            format!(" [{:.0}, {:.0}]", 100.0 * i.lower, 100.0 * i.upper)
        })
    };
    match c {
        None => "–".into(),
        Some(c) if c.sd.is_nan() => format!("{:.1}", c.mean),
        Some(c) if c.seeds > 1 => format!("{:.1} ± {:.1}{}", c.mean, c.sd, interval(&c)),
        Some(c) => format!("{:.0}{}", c.mean, interval(&c)),
    }
}

fn show_with_paper(c: Option<Cell>, p: Option<f64>) -> String {
    match p {
        Some(p) => format!("{} ({p:.0})", show(c)),
        None => show(c),
    }
}

/// Reports of `row` on `env`, one per seed that has finished.
fn reports(l: &Layout, q: Sel, env: &str, row: &str) -> Vec<EvalReport> {
    q.r.seeds
        .iter()
        .filter_map(|&s| read_report(&l.eval(env, row, q.starts, s)).ok())
        .collect()
}

/// The success (%) of `row` on `env` by the per-episode outcome `solved` (the model's, the
/// do-nothing or the random policy's), over the seeds, with the pooled interval.
pub fn success(l: &Layout, q: Sel, env: &str, row: &str, solved: fn(&EpisodeRecord) -> bool) -> Option<Cell> {
    let reports = reports(l, q, env, row);
    let counts: Vec<(usize, usize)> = reports
        .iter()
        .map(|e| (e.per_episode.iter().filter(|x| solved(x)).count(), e.per_episode.len()))
        .collect();
    let v: Vec<f64> = counts
        .iter()
        .map(|&(k, n)| 100.0 * k as f64 / n.max(1) as f64)
        .collect();
    let (k, n) = counts.iter().fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    cell(&v).map(|c| Cell {
        interval: Some(wilson95(k, n)),
        ..c
    })
}

/// The exact McNemar test of row `a` against row `b` on `env`, their episodes paired within
/// each seed and the discordant counts summed over the seeds both have finished; `None`
/// before any, the reason when the reports do not pair.
pub fn paired(l: &Layout, q: Sel, env: &str, [a, b_row]: [&str; 2]) -> Option<Result<McNemar, String>> {
    let (mut b, mut c, mut any) = (0, 0, false);
    for &s in &q.r.seeds {
        let (fast, lewm) = (l.eval(env, a, q.starts, s), l.eval(env, b_row, q.starts, s));
        let (Ok(f), Ok(m)) = (read_report(&fast), read_report(&lewm)) else {
            continue;
        };
        let names = [fast.display().to_string(), lewm.display().to_string()];
        match mcnemar(&f, &m, [&names[0], &names[1]]) {
            Ok(t) => (b, c, any) = (b + t.b, c + t.c, true),
            Err(e) => return Some(Err(e)),
        }
    }
    any.then(|| Ok(McNemar::exact(b, c)))
}

/// A p-value to the precision a reader acts on.
pub fn show_p(t: &McNemar) -> String {
    let p = if t.p < 0.001 {
        "< 0.001".to_string()
    } else {
        format!("{:.3}", t.p)
    };
    format!("{p} (b {}, c {})", t.b, t.c)
}

/// One env's paired test in `tables.json`.
#[derive(Serialize)]
struct PairedRow {
    env: String,
    starts: Starts,
    /// Fast-LeWM solved, LeWM did not (episodes, over the seeds).
    b: usize,
    /// LeWM solved, Fast-LeWM did not.
    c: usize,
    p: f64,
}

#[derive(Serialize)]
struct Row {
    label: String,
    starts: Starts,
    per_env: Vec<(String, Option<Cell>)>,
    average: Option<Cell>,
}

fn table_row(label: &str, starts: Starts, envs: &[String], get: impl Fn(&str) -> Option<Cell>) -> Row {
    let per_env: Vec<(String, Option<Cell>)> = envs.iter().map(|e| (e.clone(), get(e))).collect();
    let means: Vec<f64> = per_env.iter().filter_map(|(_, c)| c.map(|c| c.mean)).collect();
    let average = if means.len() == envs.len() { cell(&means) } else { None };
    Row {
        label: label.into(),
        starts,
        per_env,
        // The average over envs has no seed spread of its own.
        average: average.map(|c| Cell { sd: f64::NAN, ..c }),
    }
}

fn markdown(rows: &[Row], envs: &[String], paper_table: &[(&str, [f64; 4])], paper_names: &[Option<&str>]) -> String {
    let mut s = format!(
        "| | {} | Avg |\n|---|{}---|\n",
        envs.join(" | "),
        "---|".repeat(envs.len())
    );
    for (row, pname) in rows.iter().zip(paper_names) {
        let cells: Vec<String> = row
            .per_env
            .iter()
            .map(|(e, c)| show_with_paper(*c, pname.and_then(|p| paper::lookup(paper_table, p, e))))
            .collect();
        let paper_avg = pname.and_then(|p| {
            let v: Vec<f64> = envs.iter().filter_map(|e| paper::lookup(paper_table, p, e)).collect();
            (v.len() == envs.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        });
        let _ = writeln!(
            s,
            "| {} | {} | {} |",
            row.label,
            cells.join(" | "),
            show_with_paper(row.average, paper_avg)
        );
    }
    s
}

/// Open-loop summary of one model on one env, read from `openloop.json`.
#[derive(Serialize)]
struct OpenLoopRow {
    env: String,
    label: String,
    first_t: usize,
    first_error: f64,
    last_t: usize,
    last_error: f64,
    slope: Option<f64>,
    intercept: Option<f64>,
}

fn openloop_rows(l: &Layout, env: &str) -> Vec<OpenLoopRow> {
    let path = l.openloop(env).join("openloop.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return vec![];
    };
    let Ok(curves) = serde_json::from_str::<Vec<serde_json::Value>>(&text) else {
        return vec![];
    };
    curves
        .iter()
        .filter_map(|c| {
            let t: Vec<usize> = serde_json::from_value(c["t"].clone()).ok()?;
            let mean: Vec<f64> = serde_json::from_value(c["mean"].clone()).ok()?;
            Some(OpenLoopRow {
                env: env.into(),
                label: c["label"].as_str()?.into(),
                first_t: *t.first()?,
                first_error: *mean.first()?,
                last_t: *t.last()?,
                last_error: *mean.last()?,
                slope: c["fit"]["slope"].as_f64(),
                intercept: c["fit"]["intercept"].as_f64(),
            })
        })
        .collect()
}

#[derive(Serialize)]
struct EfficiencyRow {
    env: String,
    model: String,
    calls_per_candidate: usize,
    plans: usize,
    dynamics_per_plan_s: f64,
    cem_per_plan_s: f64,
    dynamics_total_s: f64,
    cem_total_s: f64,
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|k| k.parse::<f64>().ok()))
        })
        .map_or("?".into(), |kb| format!("{:.0} GiB", kb / 1024.0 / 1024.0));
    format!("{cpu}, {cores} cores, {mem}, no GPU used")
}

/// What a start set means, under its heading.
fn starts_meaning(s: Starts) -> &'static str {
    match s {
        Starts::HeldOut => "Starts and goals from the episodes every model of the env held out of training.",
        Starts::Train => "LeWM's protocol on the episodes the models trained on (comparable with the paper's).",
        Starts::All => "LeWM's protocol as written: starts from every episode of the dataset.",
    }
}

/// The main table (LeWM, Fast-LeWM, + self-consistency, do-nothing, random) on one start set.
fn main_rows(l: &Layout, q: Sel, envs: &[String]) -> Vec<Row> {
    let st = q.starts;
    vec![
        table_row("LeWM", st, envs, |e| success(l, q, e, "lewm", |x| x.success)),
        table_row("Fast-LeWM", st, envs, |e| success(l, q, e, "fast-lewm", |x| x.success)),
        table_row("Fast-LeWM + self-consistency", st, envs, |e| {
            success(l, q, e, "fast-lewm-sc", |x| x.success)
        }),
        table_row("do-nothing", st, envs, |e| {
            success(l, q, e, "fast-lewm", |x| x.noop_success)
        }),
        table_row("random", st, envs, |e| {
            success(l, q, e, "fast-lewm", |x| x.random_success)
        }),
    ]
}

/// The set-up table: per env its data (simulator, policy, sizes, the do-nothing share of all
/// its 25-step pairs) and the recipe's model and budget.
fn setup(r: &Recipe, l: &Layout, envs: &[String]) -> String {
    let mut md = String::from(
        "| env | simulator | policy | episodes | frames | image | do-nothing share of all pairs | preset | steps (main / ablation) | batch | lr |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for env in envs {
        let er = r.env(env);
        let Ok(ds) = Dataset::open(&l.data(env)) else {
            continue;
        };
        let share = fastlewm_env::make_env(env)
            .ok()
            .filter(|e| e.simulator() == ds.meta.simulator)
            .map(|e| fastlewm_data::noop_share(&ds, |s, g| e.is_success(s, g)))
            .filter(|(_, n)| *n > 0)
            .map_or("–".into(), |(k, n)| {
                let mut cell = format!("{:.1}%", 100.0 * k as f64 / n as f64);
                if let Some((orig, what)) = original_noop_share(env, &ds, er.full_length) {
                    let _ = write!(cell, " ({what}: {orig:.1}%)");
                }
                cell
            });
        let _ = writeln!(
            md,
            "| {env} | {} | {}{} | {} | {} | {} px | {share} | `{}` | {} / {} | {} | {:e} |",
            ds.meta.simulator,
            ds.meta.policy,
            if er.full_length { " (full length)" } else { "" },
            ds.meta.episodes,
            ds.meta.frames,
            ds.image_size(),
            er.preset,
            er.steps,
            er.ablation_steps,
            er.batch,
            er.lr
        );
    }
    md
}

/// The original's do-nothing share for a dataset collected as the original collects it
/// (docs/mujoco.md "do-nothing share"): OGBench's cube-single, episodes run to 200 steps.
fn original_noop_share(env: &str, ds: &Dataset, full_length: bool) -> Option<(f64, &'static str)> {
    (env == "cube" && ds.meta.simulator == fastlewm_env::MUJOCO && ds.meta.policy == "oracle" && full_length)
        .then_some((29.0, "OGBench cube-single-v0"))
}

/// Host facts the report records: commit, CPU, load average now.
fn commit() -> String {
    let out = std::process::Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .output();
    match out {
        Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).trim().to_string(),
        _ => format!("unknown (fastlewm {})", env!("CARGO_PKG_VERSION")),
    }
}

/// `/proc/loadavg`'s three averages.
pub fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut v = text.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some([v.next()??, v.next()??, v.next()??])
}

/// One invocation's facts, for the report's header.
pub struct Invocation {
    pub load_at_start: Option<[f64; 3]>,
    pub seconds: f64,
}

/// Writes `report.md` and `tables.json` under the suite's root; returns the Markdown.
pub fn write(a: &Args, r: &Recipe, l: &Layout, timings: &[super::Timing], inv: &Invocation) -> anyhow::Result<String> {
    let envs = &a.envs;
    let ablations = a.variants == "all";
    let show_load =
        |l: Option<[f64; 3]>| l.map_or("unknown".into(), |l| format!("{:.2} / {:.2} / {:.2}", l[0], l[1], l[2]));
    let mut md = String::from("# fastlewm suite report\n\n");
    let _ = writeln!(
        md,
        "Command: `fastlewm {}`  \nCommit: `{}`  \nMachine: {}  \nLoad average (1 / 5 / 15 min) at this invocation's start: {}; at its end: {}  \n\
         This invocation: {}; every stage's time and the load at its end are in \"Time per stage\".  \n\
         Recipe `{}` (docs/presets.md \"Recipes\"); evaluation: LeWM's protocol, {} episodes per seed and start set, CEM {} x {} ({} elites), \
         budget {} env steps; seeds {:?}; start sets {}; engine {}.\n",
        std::env::args().skip(1).collect::<Vec<_>>().join(" "),
        commit(),
        machine(),
        show_load(inv.load_at_start),
        show_load(load_average()),
        super::fmt_duration(inv.seconds),
        r.name,
        r.eval_episodes,
        r.samples,
        r.iterations,
        r.elites,
        r.budget,
        r.seeds,
        r.starts.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "),
        a.engine.name()
    );
    md += &setup(r, l, envs);
    md += "\nCells: our success rate in % (mean ± sd over seeds when several) with the 95% Wilson interval of all its episodes \
           in square brackets, the paper's (docs/model.md §7) in parentheses. \
           Our datasets, preset and training budget are this machine's, so absolute numbers differ; the relations are what should hold. \
           \"McNemar p\": the exact two-sided McNemar test of Fast-LeWM against LeWM on the same episodes \
           (b: episodes only Fast-LeWM solved, c: only LeWM, summed over the seeds); a small p says the two differ beyond chance. \
           Held-out starts come from the episodes each run's split.json holds out (the same for every model of an env: one split seed).\n";

    let mut main_tables = Vec::new();
    let mut mcnemar_rows = Vec::new();
    let mut ablation = Vec::new();
    for &starts in &r.starts {
        let q = Sel { r, starts };
        let main = main_rows(l, q, envs);
        let _ = write!(
            md,
            "\n## Main results, {starts} starts (success %)\n\n{}\n\n",
            starts_meaning(starts)
        );
        md += &markdown(
            &main,
            envs,
            &paper::MAIN,
            &[
                Some("LeWM"),
                Some("Fast-LeWM"),
                Some("Fast-LeWM + self-consistency"),
                None,
                None,
            ],
        );
        let mut unpaired = Vec::new();
        let cells: Vec<String> = envs
            .iter()
            .map(|env| match paired(l, q, env, ["fast-lewm", "lewm"]) {
                None => "–".into(),
                Some(Ok(t)) => {
                    mcnemar_rows.push(PairedRow {
                        env: env.clone(),
                        starts,
                        b: t.b,
                        c: t.c,
                        p: t.p,
                    });
                    show_p(&t)
                }
                Some(Err(e)) => {
                    unpaired.push(e);
                    "not paired".into()
                }
            })
            .collect();
        let _ = writeln!(md, "| Fast-LeWM vs LeWM, McNemar p | {} | |", cells.join(" | "));
        for e in unpaired {
            let _ = writeln!(md, "\nNot paired: {e}");
        }
        main_tables.extend(main);
        if ablations {
            let labels = [
                ("Long-Action LeWM", ABLATION_MODELS[0].0),
                ("terminal-only", ABLATION_MODELS[1].0),
                ("full", "fast-lewm"),
                ("no state token", ABLATION_MODELS[2].0),
            ];
            let rows: Vec<Row> = labels
                .iter()
                .map(|(label, key)| table_row(label, starts, envs, |e| success(l, q, e, key, |x| x.success)))
                .collect();
            let _ = write!(md, "\n### Ablation, {starts} starts (success %)\n\n");
            md += &markdown(
                &rows,
                envs,
                &paper::ABLATION,
                &labels.iter().map(|(p, _)| Some(*p)).collect::<Vec<_>>(),
            );
            ablation.extend(rows);
        }
    }

    let (curve_md, curves) = super::curve::section(r, l, envs)?;
    md += &curve_md;
    md += &super::figures::videos_section(r, l, envs);

    let q0 = Sel { r, starts: r.starts[0] };
    let mut efficiency = Vec::new();
    let _ = write!(
        md,
        "\n## Efficiency (first seed, {} starts; per plan and over the whole evaluation)\n\n\
         | env | model | calls / candidate | plans | dynamics / plan (s) | CEM / plan (s) | dynamics total (s) | CEM total (s) |\n|---|---|---|---|---|---|---|---|\n",
        q0.starts
    );
    for env in envs {
        for (row, label) in [("lewm", "LeWM"), ("fast-lewm", "Fast-LeWM")] {
            if let Some(rep) = reports(l, q0, env, row).into_iter().next() {
                let t = &rep.timing;
                let _ = writeln!(
                    md,
                    "| {env} | {label} | {} | {} | {:.3} | {:.3} | {:.1} | {:.1} |",
                    t.model_calls_per_candidate,
                    t.plans,
                    t.dynamics_per_plan_s,
                    t.cem_per_plan_s,
                    t.dynamics_s,
                    t.cem_s
                );
                efficiency.push(EfficiencyRow {
                    env: env.clone(),
                    model: label.into(),
                    calls_per_candidate: t.model_calls_per_candidate,
                    plans: t.plans,
                    dynamics_per_plan_s: t.dynamics_per_plan_s,
                    cem_per_plan_s: t.cem_per_plan_s,
                    dynamics_total_s: t.dynamics_s,
                    cem_total_s: t.cem_s,
                });
            }
        }
    }
    for (m, calls, dy, cem) in paper::EFFICIENCY {
        let _ = writeln!(
            md,
            "| two-room (paper, RTX 4090) | {m} | {calls} | | | | {dy:.1} | {cem:.1} |"
        );
    }
    let speedups: Vec<String> = envs
        .iter()
        .filter_map(|e| {
            let d = |m: &str| {
                efficiency
                    .iter()
                    .find(|x| x.env == *e && x.model == m)
                    .map(|x| x.dynamics_per_plan_s)
            };
            Some(format!("{e} {:.2}x", d("LeWM")? / d("Fast-LeWM")?))
        })
        .collect();
    let _ = writeln!(
        md,
        "\nFast-LeWM / LeWM dynamics speed-up per plan: {} (paper: 3.9x on a GPU, where it is a latency effect; on a CPU the FLOP ratio bounds it, docs/bench-torch.md).",
        if speedups.is_empty() {
            "–".into()
        } else {
            speedups.join(", ")
        }
    );

    let mut openloop = Vec::new();
    md += "\n## Open-loop latent error (validation episodes)\n\n| env | model | error at first t | error at t = 50 | least-squares slope | intercept | figure |\n|---|---|---|---|---|---|---|\n";
    for env in envs {
        for row in openloop_rows(l, env) {
            let _ = writeln!(
                md,
                "| {env} | {} | {:.4} (t = {}) | {:.4} | {} | {} | [png](openloop/{env}/openloop.png) |",
                row.label,
                row.first_error,
                row.first_t,
                row.last_error,
                row.slope.map_or("–".into(), |v| format!("{v:.3e}")),
                row.intercept.map_or("–".into(), |v| format!("{v:.4}")),
            );
            openloop.push(row);
        }
    }

    let ol = |env: &str, label: &str| {
        openloop
            .iter()
            .find(|o| o.env == env && o.label == label)
            .map(|o| (o.first_error, o.slope))
    };
    let (relations_md, relations) = super::relations::section(l, r, envs, ablations, &ol);
    md += &relations_md;

    md += &super::planners::section(a, r, l)?;

    md += &time_per_stage(l, envs, timings);

    #[derive(Serialize)]
    struct Tables<'a> {
        recipe: &'a Recipe,
        main: Vec<Row>,
        /// Fast-LeWM against LeWM per env and start set (exact McNemar).
        mcnemar: Vec<PairedRow>,
        ablation: Vec<Row>,
        curves: Vec<super::curve::Curve>,
        efficiency: Vec<EfficiencyRow>,
        openloop: Vec<OpenLoopRow>,
        relations: Vec<super::relations::Relation>,
        stages: &'a [super::Timing],
    }
    crate::commands::eval::write_json(
        &l.root.join("tables.json"),
        &Tables {
            recipe: r,
            main: main_tables,
            mcnemar: mcnemar_rows,
            ablation,
            curves,
            efficiency,
            openloop,
            relations,
            stages: timings,
        },
    )?;
    let path = l.root.join("report.md");
    fastlewm_files::write_file(&path, md.as_bytes()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(md)
}

/// "Time per stage", with the training time of every model (over all invocations) first.
fn time_per_stage(l: &Layout, envs: &[String], timings: &[super::Timing]) -> String {
    let mut md = String::from(
        "\n## Training time per model (all invocations)\n\n| env | model | steps | training |\n|---|---|---|---|\n",
    );
    for env in envs {
        for (key, _, _) in super::MAIN_MODELS.iter().chain(&ABLATION_MODELS) {
            if let Some(s) = super::training::read_seconds(&l.run(env, key)) {
                let _ = writeln!(
                    md,
                    "| {env} | {key} | {} | {} |",
                    s.step,
                    super::fmt_duration(s.seconds)
                );
            }
        }
    }
    md += "\n## Time per stage\n\n| stage | time | this invocation | load average at its end |\n|---|---|---|---|\n";
    let mut total = 0.0;
    for t in timings {
        total += t.seconds;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            t.name,
            super::fmt_duration(t.seconds),
            if t.ran { "ran" } else { "skipped (finished earlier)" },
            t.load.map_or("–".into(), |l| format!("{:.2}", l[0]))
        );
    }
    let _ = writeln!(md, "| all stages | {} | | |", super::fmt_duration(total));
    md
}
