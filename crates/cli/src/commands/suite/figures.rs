//! The suite report's figures: a learning curve per env (crates/analysis) and the links to the
//! episode videos its held-out Fast-LeWM evaluation filmed.

use std::fmt::Write as _;
use std::path::Path;

use fastlewm_analysis::{LearningPoint, LearningSeries, Reference, write_learning_curve};

use super::curve::CurvePoint;
use super::{Layout, Recipe, read_report};

/// `curves/ENV.png`: success with its interval and the validation loss against training steps
/// for each model, the do-nothing and random rates of the same starts as reference lines.
pub fn learning_curve(
    png: &Path,
    env: &str,
    series: &[(String, Vec<CurvePoint>)],
    l: &Layout,
    r: &Recipe,
) -> anyhow::Result<()> {
    let lines: Vec<LearningSeries> = series
        .iter()
        .map(|(label, pts)| LearningSeries {
            label: label.clone(),
            points: pts
                .iter()
                .map(|p| LearningPoint {
                    step: p.step,
                    success: p.success,
                    low: p.lower,
                    high: p.upper,
                    val_loss: p.val_prediction,
                })
                .collect(),
        })
        .collect();
    // The main evaluation's baselines: the same starts as the curve's last point.
    let references = read_report(&l.eval(env, "fast-lewm", super::curve::curve_starts(r), r.seeds[0]))
        .map(|rep| {
            vec![
                Reference {
                    label: "do nothing".into(),
                    success: rep.noop_success_rate,
                },
                Reference {
                    label: "random actions".into(),
                    success: rep.random_success_rate,
                },
            ]
        })
        .unwrap_or_default();
    let title = format!(
        "{env}: success on {} starts against training steps",
        super::curve::curve_starts(r)
    );
    write_learning_curve(png, &title, &lines, &references).map_err(|e| anyhow::anyhow!(e))
}

/// Links to the GIFs of each env's held-out Fast-LeWM evaluation; empty when none was filmed.
pub fn videos_section(r: &Recipe, l: &Layout, envs: &[String]) -> String {
    let mut md = String::new();
    for env in envs {
        let Ok(entries) = std::fs::read_dir(l.videos(env)) else {
            continue;
        };
        let mut names: Vec<String> = entries
            .flatten()
            .filter_map(|e| e.file_name().to_str().map(str::to_string))
            .filter(|n| n.ends_with(".gif"))
            .collect();
        names.sort();
        if names.is_empty() {
            continue;
        }
        let links: Vec<String> = names.iter().map(|n| format!("[{n}](videos/{env}/{n})")).collect();
        let _ = writeln!(md, "- {env}: {}", links.join(", "));
    }
    if md.is_empty() {
        return md;
    }
    format!(
        "\n## Episode videos (Fast-LeWM, held-out starts, seed {}, the first {} episodes)\n\n\
         Observation on the left, goal on the right; a green border marks success.\n\n{md}",
        r.seeds[0], r.videos
    )
}
