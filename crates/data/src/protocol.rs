//! The evaluation start/goal rule of LeWM's protocol (docs/model.md §5).

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use crate::{DataError, Dataset};

/// The goal is the same episode's row this many env steps after the start.
pub const GOAL_OFFSET: usize = 25;

/// Which episodes an evaluation draws its start rows from (`eval --starts`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Starts {
    /// Every episode of the dataset: LeWM's protocol as written (reports before `--starts`).
    #[default]
    All,
    /// Only the episodes the run trained on: LeWM's protocol on what the model has seen.
    Train,
    /// Only episodes the run never trained on: its validation episodes, or every episode of a
    /// dataset it did not train on.
    HeldOut,
}

impl Starts {
    pub const NAMES: &str = "all, train, held-out";
    pub fn name(self) -> &'static str {
        match self {
            Starts::All => "all",
            Starts::Train => "train",
            Starts::HeldOut => "held-out",
        }
    }
}

impl std::fmt::Display for Starts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Starts {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "all" => Ok(Starts::All),
            "train" => Ok(Starts::Train),
            "held-out" => Ok(Starts::HeldOut),
            other => Err(format!("unknown start set '{other}' (known: {})", Starts::NAMES)),
        }
    }
}

/// One evaluation episode: start row and goal row of the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EvalPair {
    pub start: usize,
    pub goal: usize,
}

/// Rows that can start an evaluation: `step_idx <= ep_len - GOAL_OFFSET - 1`, so the goal
/// row exists in the same episode.
pub fn valid_start_rows(ds: &Dataset) -> Vec<usize> {
    valid_start_rows_of(ds, None)
}

/// [`valid_start_rows`] restricted to the episodes `episodes` says (all when `None`): the
/// held-out evaluation draws its starts from the validation episodes only.
#[allow(clippy::int_plus_one)] // written as docs/model.md §5 states the rule
pub fn valid_start_rows_of(ds: &Dataset, episodes: Option<&[usize]>) -> Vec<usize> {
    let (ep, step, len) = (ds.ep_idx(), ds.step_idx(), ds.ep_len());
    let keep: Option<Vec<bool>> = episodes.map(|eps| {
        let mut keep = vec![false; ds.episodes()];
        for &e in eps {
            if let Some(k) = keep.get_mut(e) {
                *k = true;
            }
        }
        keep
    });
    (0..ds.len())
        .filter(|&r| keep.as_ref().is_none_or(|k| k[ep[r] as usize]))
        .filter(|&r| step[r] as i64 <= len[ep[r] as usize] as i64 - GOAL_OFFSET as i64 - 1)
        .collect()
}

/// `n` start rows drawn uniformly without replacement with `seed` from the valid rows, each
/// with its goal row `GOAL_OFFSET` later. The draw uses ChaCha8 (not numpy's PCG64), so the
/// rows differ from LeWM's for the same seed while the rule is the same.
pub fn eval_pairs(ds: &Dataset, n: usize, seed: u64) -> Result<Vec<EvalPair>, DataError> {
    eval_pairs_of(ds, None, n, seed)
}

/// [`eval_pairs`] with the starts drawn from the rows of `episodes` only (all when `None`,
/// which is exactly [`eval_pairs`]).
pub fn eval_pairs_of(
    ds: &Dataset,
    episodes: Option<&[usize]>,
    n: usize,
    seed: u64,
) -> Result<Vec<EvalPair>, DataError> {
    let valid = valid_start_rows_of(ds, episodes);
    if valid.len() < n {
        let which = match episodes {
            None => String::new(),
            Some(e) => format!(" of the {} chosen episodes", e.len()),
        };
        return Err(DataError::new(
            &ds.dir,
            format!(
                "only {} rows{which} can start a {GOAL_OFFSET}-step evaluation, {n} requested",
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
