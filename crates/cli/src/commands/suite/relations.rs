//! The paper's relations, tested on the suite's numbers (issue 25 item 8): per env and start
//! set, whether Fast-LeWM beats LeWM (with the paired test), whether self-consistency helps,
//! whether the ablations keep the paper's order, and whether Fast-LeWM's open-loop error
//! starts lower and grows slower.

use std::fmt::Write as _;

use fastlewm_data::Starts;
use serde::Serialize;

use super::report::{Sel, paired, show_p, success};
use super::{ABLATION_MODELS, Layout, Recipe};

/// One relation on one env and start set.
#[derive(Debug, Clone, Serialize)]
pub struct Relation {
    pub env: String,
    pub relation: String,
    /// `None` for the open-loop relations, which do not depend on starts.
    pub starts: Option<Starts>,
    /// `None`: not measured yet.
    pub holds: Option<bool>,
    /// The numbers behind it.
    pub detail: String,
}

fn rate(l: &Layout, q: Sel, env: &str, row: &str) -> Option<f64> {
    success(l, q, env, row, |x| x.success).map(|c| c.mean)
}

/// `a >= b` in success with the McNemar test of `a` against `b`.
fn at_least(l: &Layout, q: Sel, env: &str, (a, b): (&str, &str)) -> Verdict {
    let (Some(x), Some(y)) = (rate(l, q, env, a), rate(l, q, env, b)) else {
        return (None, "not measured".into());
    };
    let p = match paired(l, q, env, [a, b]) {
        Some(Ok(t)) => format!(", McNemar p {}", show_p(&t)),
        _ => String::new(),
    };
    (Some(x >= y), format!("{x:.0} vs {y:.0}{p}"))
}

/// The ablation order the paper reports on every env (docs/model.md §7).
const ABLATION_RELATIONS: [&str; 2] = ["full >= every ablation", "Long-Action LeWM lowest"];

/// [`ABLATION_RELATIONS`] on one start set: the full model at least as good as each ablation,
/// and Long-Action LeWM the lowest of all.
fn ablation_order(l: &Layout, q: Sel, env: &str) -> [Verdict; 2] {
    let full = rate(l, q, env, "fast-lewm");
    let abl: Option<Vec<(&str, f64)>> = ABLATION_MODELS
        .iter()
        .map(|(k, _, _)| rate(l, q, env, k).map(|v| (*k, v)))
        .collect();
    let (Some(full), Some(abl)) = (full, abl) else {
        return [(None, "not measured".into()), (None, "not measured".into())];
    };
    let detail = format!(
        "full {full:.0}, {}",
        abl.iter()
            .map(|(k, v)| format!("{k} {v:.0}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    // ABLATION_MODELS[0] is Long-Action LeWM.
    let long = abl[0].1;
    let lowest = long <= full && abl[1..].iter().all(|(_, v)| long <= *v);
    [
        (Some(abl.iter().all(|(_, v)| full >= *v)), detail.clone()),
        (Some(lowest), detail),
    ]
}

fn cell(holds: Option<bool>, detail: &str) -> String {
    match holds {
        None => "–".into(),
        Some(true) => format!("holds ({detail})"),
        Some(false) => format!("**does not** ({detail})"),
    }
}

/// Whether a relation holds on one start set (`None`: not measured), and its numbers.
type Verdict = (Option<bool>, String);

/// (first error, least-squares slope) of an env's open-loop curve by model label.
pub type OpenLoopOf<'a> = &'a dyn Fn(&str, &str) -> Option<(f64, Option<f64>)>;

/// The relations table; `openloop(env, label)` gives (first error, slope) of a curve.
pub fn section(
    l: &Layout,
    r: &Recipe,
    envs: &[String],
    ablations: bool,
    openloop: OpenLoopOf,
) -> (String, Vec<Relation>) {
    let mut out = Vec::new();
    let mut md = format!(
        "\n## The paper's relations, tested\n\nEach cell: whether the relation holds on our numbers, with them; success relations per start set, \
         the paired test where two models ran on the same episodes (a relation that holds with p >= 0.05 is within chance).\n\n\
         | env | relation | {} |\n|---|---|{}\n",
        r.starts
            .iter()
            .map(|s| format!("{s} starts"))
            .collect::<Vec<_>>()
            .join(" | "),
        "---|".repeat(r.starts.len())
    );
    for env in envs {
        let mut rows: Vec<(String, Vec<Verdict>)> = Vec::new();
        let per_starts = |f: &dyn Fn(Sel) -> Verdict| -> Vec<Verdict> {
            r.starts.iter().map(|&starts| f(Sel { r, starts })).collect()
        };
        rows.push((
            "Fast-LeWM >= LeWM".into(),
            per_starts(&|q| at_least(l, q, env, ("fast-lewm", "lewm"))),
        ));
        rows.push((
            "self-consistency >= Fast-LeWM".into(),
            per_starts(&|q| at_least(l, q, env, ("fast-lewm-sc", "fast-lewm"))),
        ));
        if ablations {
            for (i, name) in ABLATION_RELATIONS.iter().enumerate() {
                let cells = per_starts(&|q| ablation_order(l, q, env)[i].clone());
                rows.push((name.to_string(), cells));
            }
        }
        for (relation, cells) in &rows {
            let _ = writeln!(
                md,
                "| {env} | {relation} | {} |",
                cells.iter().map(|(h, d)| cell(*h, d)).collect::<Vec<_>>().join(" | ")
            );
            for ((h, d), &starts) in cells.iter().zip(&r.starts) {
                out.push(Relation {
                    env: env.clone(),
                    relation: relation.clone(),
                    starts: Some(starts),
                    holds: *h,
                    detail: d.clone(),
                });
            }
        }
        let (lewm, fast) = (openloop(env, "lewm"), openloop(env, "fast-lewm"));
        let ol: [(String, Option<bool>, String); 2] = match (lewm, fast) {
            (Some((le, ls)), Some((fe, fs))) => [
                (
                    "lower initial open-loop error".into(),
                    Some(fe < le),
                    format!("{fe:.4} vs {le:.4}"),
                ),
                match (fs, ls) {
                    (Some(fs), Some(ls)) => (
                        "smaller open-loop slope".into(),
                        Some(fs < ls),
                        format!("{fs:.2e} vs {ls:.2e}"),
                    ),
                    _ => ("smaller open-loop slope".into(), None, "no fit".into()),
                },
            ],
            _ => [
                ("lower initial open-loop error".into(), None, "not measured".into()),
                ("smaller open-loop slope".into(), None, "not measured".into()),
            ],
        };
        for (relation, h, d) in ol {
            // One measurement on the validation episodes: the same in every column.
            let c = cell(h, &d);
            let _ = writeln!(md, "| {env} | {relation} | {} |", vec![c; r.starts.len()].join(" | "));
            out.push(Relation {
                env: env.clone(),
                relation,
                starts: None,
                holds: h,
                detail: d,
            });
        }
    }
    let held: Vec<&Relation> = out.iter().filter(|x| x.holds.is_some()).collect();
    let _ = writeln!(
        md,
        "\n{} of {} measured relations hold.",
        held.iter().filter(|x| x.holds == Some(true)).count(),
        held.len()
    );
    (md, out)
}
