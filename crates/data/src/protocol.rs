//! The evaluation start/goal rule of LeWM's protocol (docs/model.md §5).

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use crate::{DataError, Dataset};

/// The goal is the same episode's row this many env steps after the start.
pub const GOAL_OFFSET: usize = 25;

/// One evaluation episode: start row and goal row of the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EvalPair {
    pub start: usize,
    pub goal: usize,
}

/// Rows that can start an evaluation: `step_idx <= ep_len - GOAL_OFFSET - 1`, so the goal
/// row exists in the same episode.
#[allow(clippy::int_plus_one)] // written as docs/model.md §5 states the rule
pub fn valid_start_rows(ds: &Dataset) -> Vec<usize> {
    let (ep, step, len) = (ds.ep_idx(), ds.step_idx(), ds.ep_len());
    (0..ds.len())
        .filter(|&r| step[r] as i64 <= len[ep[r] as usize] as i64 - GOAL_OFFSET as i64 - 1)
        .collect()
}

/// `n` start rows drawn uniformly without replacement with `seed` from the valid rows, each
/// with its goal row `GOAL_OFFSET` later. The draw uses ChaCha8 (not numpy's PCG64), so the
/// rows differ from LeWM's for the same seed while the rule is the same.
pub fn eval_pairs(ds: &Dataset, n: usize, seed: u64) -> Result<Vec<EvalPair>, DataError> {
    let valid = valid_start_rows(ds);
    if valid.len() < n {
        return Err(DataError::new(
            &ds.dir,
            format!(
                "only {} rows can start a {GOAL_OFFSET}-step evaluation, {n} requested",
                valid.len()
            ),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok(sample(&mut rng, valid.len(), n)
        .into_iter()
        .map(|i| EvalPair {
            start: valid[i],
            goal: valid[i] + GOAL_OFFSET,
        })
        .collect())
}

/// Share of all valid (start, start + 25) pairs that the do-nothing policy already solves,
/// i.e. whose start state passes the env's success test against the goal state.
pub fn noop_share(ds: &Dataset, is_success: impl Fn(&[f32], &[f32]) -> bool) -> (usize, usize) {
    let valid = valid_start_rows(ds);
    let solved = valid
        .iter()
        .filter(|&&r| is_success(&ds.state(r), &ds.state(r + GOAL_OFFSET)))
        .count();
    (solved, valid.len())
}
