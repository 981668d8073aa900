//! `RUN/split.json`: which episodes of its dataset a run trained on and which it held out, so
//! an evaluation can draw its starts from either (`eval --starts train|held-out`).
//!
//! The split is a pure function of the episode count, `val_fraction` and `seed`
//! ([`split_episodes`]); the file records its outcome so a reader needs neither the rule nor
//! fastlewm's version to know it, and runs written before the file existed recompute it.

use std::path::Path;

use serde::{Deserialize, Serialize};

use fastlewm_data::{Dataset, Starts, split_episodes};

use crate::TrainError;
use crate::run::{RunConfig, RunDir};
use crate::trainer::dataset_digest;

/// The episodes of the run's dataset on each side of its split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSplit {
    /// The dataset directory as training saw it.
    pub dataset: String,
    pub dataset_digest: u64,
    /// Episodes in that dataset.
    pub episodes: usize,
    pub val_fraction: f64,
    pub seed: u64,
    /// Episode ids trained on, ascending.
    pub train: Vec<usize>,
    /// Episode ids held out (validation), ascending.
    pub validation: Vec<usize>,
    /// How the dataset was collected (absent in splits written before it was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collection: Option<Collection>,
}

/// What makes two collections' episodes the same: collection draws episode `e` from the policy,
/// the seed and the simulator alone, so a dataset collected with all three equal repeats the
/// training episodes, whatever its size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collection {
    pub policy: String,
    pub seed: u64,
    pub simulator: String,
}

impl Collection {
    pub fn of(ds: &Dataset) -> Collection {
        Collection {
            policy: ds.meta.policy.clone(),
            seed: ds.meta.seed,
            simulator: ds.meta.simulator.clone(),
        }
    }
}

impl RunSplit {
    /// The split training makes for `cfg` on `ds`.
    pub fn of(cfg: &RunConfig, ds: &Dataset) -> RunSplit {
        let (train, validation) = split_episodes(ds.episodes(), cfg.train.val_fraction, cfg.train.seed);
        RunSplit {
            dataset: cfg.dataset.clone(),
            dataset_digest: dataset_digest(ds),
            episodes: ds.episodes(),
            val_fraction: cfg.train.val_fraction,
            seed: cfg.train.seed,
            train,
            validation,
            collection: Some(Collection::of(ds)),
        }
    }

    pub fn write(&self, run: &RunDir) -> Result<(), TrainError> {
        let path = run.split();
        let text = serde_json::to_string(self).expect("a split serialises") + "\n";
        fastlewm_files::write_file(&path, text.as_bytes()).map_err(|e| TrainError::file(&path, e))
    }

    /// `RUN/split.json`, or `None` for a run written before it was kept.
    pub fn read(run: &RunDir) -> Result<Option<RunSplit>, TrainError> {
        let path = run.split();
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| TrainError::file(&path, e))?;
        let split: RunSplit =
            serde_json::from_str(&text).map_err(|e| TrainError::file(&path, format!("invalid split: {e}")))?;
        let mut all: Vec<usize> = split.train.iter().chain(&split.validation).copied().collect();
        all.sort_unstable();
        if all != (0..split.episodes).collect::<Vec<_>>() {
            return Err(TrainError::file(
                &path,
                format!(
                    "train and validation episodes do not partition the {} episodes",
                    split.episodes
                ),
            ));
        }
        Ok(Some(split))
    }
}

/// The episodes of `ds` whose rows an evaluation of the run in `run_dir` (config `cfg`) may
/// start from under `starts`: `None` for every episode. `Train` needs the dataset the run
/// trained on; `HeldOut` takes that dataset's validation episodes, or every episode of another
/// dataset of the same env. Runs that record no dataset (imports) allow only `All`.
pub fn start_episodes(
    run_dir: &Path,
    cfg: &RunConfig,
    ds: &Dataset,
    starts: Starts,
) -> Result<Option<Vec<usize>>, TrainError> {
    if starts == Starts::All {
        return Ok(None);
    }
    let run = RunDir::new(run_dir);
    let Some(trained_on) = cfg.dataset_digest else {
        return Err(TrainError::file(
            &run.config(),
            format!("records no training dataset (an imported run?): --starts {starts} needs one; use --starts all"),
        ));
    };
    let same = trained_on == dataset_digest(ds);
    let split = match RunSplit::read(&run)? {
        Some(s) => {
            if s.dataset_digest != trained_on {
                return Err(TrainError::file(
                    &run.split(),
                    "is of another dataset than config.json names",
                ));
            }
            if (s.val_fraction, s.seed) != (cfg.train.val_fraction, cfg.train.seed) {
                return Err(TrainError::file(
                    &run.split(),
                    format!(
                        "records val_fraction {} and seed {}, config.json {} and {}: not this run's split",
                        s.val_fraction, s.seed, cfg.train.val_fraction, cfg.train.seed
                    ),
                ));
            }
            s
        }
        None if same => RunSplit::of(cfg, ds),
        None => RunSplit {
            dataset: cfg.dataset.clone(),
            dataset_digest: trained_on,
            episodes: 0,
            val_fraction: cfg.train.val_fraction,
            seed: cfg.train.seed,
            train: vec![],
            validation: vec![],
            collection: Dataset::open(Path::new(&cfg.dataset)).ok().map(|d| Collection::of(&d)),
        },
    };
    match (starts, same) {
        (Starts::Train, true) => Ok(Some(split.train)),
        (Starts::Train, false) => Err(TrainError::file(
            &ds.dir,
            format!(
                "is not the dataset the run trained on ({}): --starts train needs that one",
                cfg.dataset
            ),
        )),
        (Starts::HeldOut, true) if split.validation.is_empty() => Err(TrainError::file(
            &ds.dir,
            "the run held out no episode of it (--val-fraction 0): --starts held-out needs another dataset",
        )),
        (Starts::HeldOut, true) => Ok(Some(split.validation)),
        (Starts::HeldOut, false) if split.collection.as_ref() == Some(&Collection::of(ds)) => Err(TrainError::file(
            &ds.dir,
            format!(
                "was collected with the policy, seed and simulator of the run's training data ({}): its episodes repeat \
                 the training episodes; collect the held-out data with another --seed",
                cfg.dataset
            ),
        )),
        (Starts::HeldOut, false) => Ok(Some((0..ds.episodes()).collect())),
        (Starts::All, _) => unreachable!("returned above"),
    }
}
