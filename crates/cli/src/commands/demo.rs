//! `fastlewm demo`: the whole pipeline on one task with the CPU `tiny` preset — collect,
//! train LeWM and Fast-LeWM, evaluate both with LeWM's protocol, print one comparison.

use std::path::{Path, PathBuf};
use std::time::Instant;

use fastlewm_data::{CollectConfig, Dataset, collect};
use fastlewm_plan::{EvalReport, markdown_table};

use crate::commands::eval::{self, write_json};
use crate::commands::train::{ShortRun, model_config, short_run};
use crate::progress::bar;

#[derive(clap::Args)]
pub struct Args {
    /// Environment (two-room).
    #[arg(long, default_value = "two-room")]
    pub env: String,
    /// Output directory (replaced atomically when the demo finishes).
    #[arg(long, default_value = "results/demo")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Inference path for planning.
    #[command(flatten)]
    pub engine: crate::engine::EngineChoice,
    /// A much smaller run (seconds), for tests: fewer episodes, steps and CEM samples.
    #[arg(long)]
    pub quick: bool,
}

/// The demo's sizes. The full demo keeps LeWM's protocol (50 episodes, CEM 300 x 30); its
/// training recipe is the CPU deviation documented in docs/presets.md (lr 1e-3, batch 32).
struct Recipe {
    episodes: usize,
    train_steps: u64,
    batch: usize,
    lr: f64,
    eval_episodes: usize,
    samples: usize,
    iterations: usize,
    elites: usize,
}

impl Recipe {
    fn new(quick: bool) -> Self {
        if quick {
            Recipe {
                episodes: 40,
                train_steps: 6,
                batch: 4,
                lr: 1e-3,
                eval_episodes: 2,
                samples: 20,
                iterations: 2,
                elites: 4,
            }
        } else {
            Recipe {
                episodes: 1000,
                train_steps: 300,
                batch: 32,
                lr: 1e-3,
                eval_episodes: 50,
                samples: 300,
                iterations: 30,
                elites: 30,
            }
        }
    }
}

fn stage(n: usize, what: &str) {
    println!("[{n}/4] {what}");
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let r = Recipe::new(a.quick);
    // Staged beside the output (fastlewm-files): removed on error or interrupt.
    let work = fastlewm_files::Staging::dir(&a.out).map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    let reports = run_in(&a, &r, work.path())?;
    work.commit().map_err(|e| anyhow::anyhow!("{}: {e}", a.out.display()))?;
    println!();
    print!("{}", summary_markdown(&reports));
    println!(
        "\nwrote {}/summary.json and summary.md in {:.1} min",
        a.out.display(),
        t0.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

fn run_in(a: &Args, r: &Recipe, work: &Path) -> anyhow::Result<Vec<EvalReport>> {
    stage(
        1,
        &format!("collecting {} {} episodes (expert policy, 64 px)", r.episodes, a.env),
    );
    let data = work.join("data");
    let cfg = CollectConfig {
        env: a.env.clone(),
        policy: fastlewm_env::policy_names(&a.env)?[0].to_string(),
        episodes: r.episodes,
        image_size: 64,
        seed: a.seed,
        max_steps: None,
        full_length: false,
        out: data.clone(),
        overwrite: false,
    };
    let pb = bar(r.episodes as u64, "episodes");
    collect(&cfg, |e, _| pb.set_position(e as u64))?;
    pb.finish_and_clear();
    let ds = Dataset::open(&data)?;
    println!("      {} frames", ds.len());

    let mut reports = Vec::new();
    for (i, model) in ["lewm", "fast-lewm"].into_iter().enumerate() {
        stage(
            2 + i,
            &format!(
                "training {model} (tiny preset, {} steps, batch {})",
                r.train_steps, r.batch
            ),
        );
        let config = model_config(model, "full", "tiny", ds.action_dim())?;
        let run_dir = work.join(model);
        let device = crate::engine::open_device(a.engine.device.device)?;
        let out = short_run(
            &run_dir,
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
            "      loss {:.4} (prediction {:.4}), validation prediction {}",
            out.last.loss,
            out.last.prediction,
            out.val.map_or("n/a".into(), |v| format!("{:.4}", v.prediction))
        );
        println!(
            "      evaluating {model}: {} episodes, CEM {} x {}",
            r.eval_episodes, r.samples, r.iterations
        );
        let cem = (r.samples, r.iterations, r.elites);
        let args = eval::Args::protocol(run_dir, data.clone(), r.eval_episodes, cem, a.engine);
        let report = eval::evaluate_run(&args)?;
        write_json(&work.join(format!("eval-{model}.json")), &report)?;
        println!(
            "      success {}/{} ({:.0}%), {:.2} s per plan",
            report.successes,
            report.episodes,
            100.0 * report.success_rate,
            report.timing.cem_per_plan_s
        );
        reports.push(report);
    }
    stage(4, "summary");
    write_json(&work.join("summary.json"), &reports)?;
    std::fs::write(work.join("summary.md"), summary_markdown(&reports))?;
    Ok(reports)
}

/// The comparison table: both models, the baselines, planning time and the speed-ups.
fn summary_markdown(reports: &[EvalReport]) -> String {
    let mut s = String::from("## fastlewm demo\n\n");
    s += &markdown_table(reports);
    if let [lewm, fast] = reports {
        s += &format!(
            "\n| policy | success |\n|---|---|\n| LeWM | {:.0}% |\n| Fast-LeWM | {:.0}% |\n| do-nothing | {:.0}% |\n| random | {:.0}% |\n",
            100.0 * lewm.success_rate,
            100.0 * fast.success_rate,
            100.0 * fast.noop_success_rate,
            100.0 * fast.random_success_rate
        );
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        s += &format!(
            "\nFast-LeWM / LeWM speed-up per plan: dynamics {:.2}x, whole CEM solve {:.2}x (paper, RTX 4090: 3.9x dynamics)\n",
            ratio(lewm.timing.dynamics_per_plan_s, fast.timing.dynamics_per_plan_s),
            ratio(lewm.timing.cem_per_plan_s, fast.timing.cem_per_plan_s)
        );
    }
    s
}
