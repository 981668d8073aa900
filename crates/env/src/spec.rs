//! What the rest of fastlewm knows about an environment, in one entry beside its simulator:
//! name, constructor, data policies, default dataset sizes, the names other tools give its
//! files, and the state properties the probes read. The registry lists the entries; adding an
//! environment is its module (simulator + `SPEC`) plus one line there.

use crate::{Env, Policy, StateColumn};

/// A data-collection policy an environment offers.
pub struct PolicySpec {
    pub name: &'static str,
    pub make: fn(seed: u64) -> Box<dyn Policy>,
}

/// Default dataset sizes (episodes to collect) of the suite for this environment.
#[derive(Debug, Clone, Copy)]
pub struct Episodes {
    /// `suite`'s full run.
    pub suite: usize,
    /// `suite --quick` (seconds, for tests).
    pub quick: usize,
}

/// A physical property the probes regress from latents: values `offsets` of the dataset
/// column `column` (an angle is probed as its sine and cosine).
#[derive(Debug, Clone, Copy)]
pub struct Probe {
    pub name: &'static str,
    pub column: &'static str,
    pub offsets: &'static [usize],
    pub angle: bool,
}

/// One environment's registry entry.
pub struct EnvSpec {
    /// Registry name (`collect --env NAME`), the same as [`Env::name`].
    pub name: &'static str,
    pub make: fn() -> Box<dyn Env>,
    /// Action dimension, the same as [`Env::action_dim`].
    pub action_dim: usize,
    /// Data policies; the first is the default.
    pub policies: &'static [PolicySpec],
    pub episodes: Episodes,
    /// Lower-case fragments of stable-worldmodel / OGBench / dm_control file names that mean
    /// this environment (`pusht_expert_train.h5` -> pusht).
    pub file_aliases: &'static [&'static str],
    /// What `probe` measures (empty: the env has no probe table).
    pub probes: &'static [Probe],
}

impl EnvSpec {
    /// Names of the data policies, the default first.
    pub fn policy_names(&self) -> Vec<&'static str> {
        self.policies.iter().map(|p| p.name).collect()
    }

    /// Flat state indices of `probe`, from the env's column layout; None if the column or an
    /// offset does not exist.
    pub fn probe_indices(&self, probe: &Probe) -> Option<Vec<usize>> {
        let columns: &[StateColumn] = (self.make)().state_columns();
        let mut start = 0;
        for c in columns {
            if c.name == probe.column {
                return probe
                    .offsets
                    .iter()
                    .map(|&o| (o < c.width).then_some(start + o))
                    .collect();
            }
            start += c.width;
        }
        None
    }
}
