//! Splitting the evaluation protocol's episodes into shards run anywhere (other processes,
//! machines, Ray tasks), and merging their reports back into the one an unsharded run writes.
//!
//! Shard `K/N` (1-based) evaluates the protocol's episodes `i` with `i % N == K - 1`. Every
//! episode keeps its index-derived seeds (planning and baselines), so the merged report's
//! episodes are exactly the unsharded run's; only the timing is a sum over processes.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::eval::{EvalReport, TimingReport};

/// One part of a split evaluation: `index` of `count`, 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Whether protocol episode `episode` (0-based) belongs to this shard.
    pub fn holds(&self, episode: usize) -> bool {
        episode % self.count == self.index - 1
    }
}

impl FromStr for Shard {
    type Err = String;

    /// `K/N` with `1 <= K <= N`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("shard '{s}': expected K/N with 1 <= K <= N, e.g. 1/4");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What must agree between shards of one evaluation, as text for the error message.
fn identity(r: &EvalReport) -> String {
    format!(
        "env {}, model {}/{}, planner {} {}, receding {}, beta {}, hops {:?}, seed {}, starts {} ({} episodes), {} protocol episodes",
        r.env,
        r.model,
        r.variant,
        r.planner,
        r.planner_settings,
        r.receding_horizon,
        r.beta,
        r.consistency_blocks,
        r.seed,
        r.starts,
        r.start_episodes,
        r.protocol_episodes
    )
}

/// Merges the reports of shards `1/N ..= N/N` of one evaluation into the report the
/// unsharded evaluation writes: every shard once, the same settings, each protocol episode
/// exactly once. `names[i]` says where `reports[i]` came from, for the errors.
pub fn merge(reports: &[EvalReport], names: &[String]) -> Result<EvalReport, String> {
    let first = reports.first().ok_or("nothing to merge: no shard reports given")?;
    let count = first
        .shard
        .ok_or_else(|| format!("{}: not a shard's report (written without --shard)", names[0]))?
        .count;
    let mut seen = vec![None::<&str>; count];
    for (r, name) in reports.iter().zip(names) {
        let shard = r
            .shard
            .ok_or_else(|| format!("{name}: not a shard's report (written without --shard)"))?;
        if shard.count != count {
            return Err(format!("{name}: shard {shard}, but {} is a shard of {count}", names[0]));
        }
        if let Some(other) = seen[shard.index - 1] {
            return Err(format!("{name}: shard {shard} is also {other}"));
        }
        seen[shard.index - 1] = Some(name);
        if identity(r) != identity(first) {
            return Err(format!(
                "{name}: another evaluation than {}: {} against {}",
                names[0],
                identity(r),
                identity(first)
            ));
        }
    }
    if let Some(missing) = seen.iter().position(Option::is_none) {
        return Err(format!("shard {}/{count} is missing", missing + 1));
    }
    let mut episodes: Vec<_> = reports.iter().flat_map(|r| r.per_episode.iter().cloned()).collect();
    episodes.sort_by_key(|e| e.episode);
    let total = first.protocol_episodes;
    if episodes.len() != total || episodes.iter().enumerate().any(|(i, e)| e.episode != i) {
        return Err(format!(
            "the shards hold {} episodes, not the protocol's {total} once each",
            episodes.len()
        ));
    }
    let (dynamics_s, cem_s): (f64, f64) = reports
        .iter()
        .map(|r| (r.timing.dynamics_s, r.timing.cem_s))
        .fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    let plans: usize = reports.iter().map(|r| r.timing.plans).sum();
    let candidates: f64 = reports
        .iter()
        .map(|r| r.timing.candidates_per_plan * r.timing.plans as f64)
        .sum();
    let mut merged = EvalReport {
        shard: None,
        timing: TimingReport::from_totals(
            dynamics_s,
            cem_s,
            plans,
            first.timing.model_calls_per_candidate,
            candidates,
        ),
        per_episode: episodes,
        ..first.clone()
    };
    // The counts, rates and intervals of the whole protocol, not of the first shard.
    merged.recount();
    Ok(merged)
}
