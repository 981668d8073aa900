use serde::Serialize;

use crate::{DataError, Dataset};

/// What `fastlewm dataset info` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub dir: String,
    pub env: String,
    /// The physics that produced it (`native`, `mujoco-3.17.0`, `imported`).
    pub simulator: String,
    pub policy: String,
    pub image_size: usize,
    pub episodes: usize,
    pub frames: usize,
    pub episode_len_mean: f64,
    pub episode_len_min: usize,
    pub episode_len_max: usize,
    /// Episodes that ended before the step limit, i.e. at success.
    pub episodes_ended_early: usize,
    pub max_episode_steps: usize,
    pub action_mean: Vec<f32>,
    pub action_std: Vec<f32>,
    pub disk_bytes: u64,
    pub columns: Vec<(String, String, Vec<usize>)>,
}

impl Summary {
    pub fn of(ds: &Dataset) -> Result<Summary, DataError> {
        let lens = ds.ep_len();
        let stats = ds.action_stats()?;
        Ok(Summary {
            dir: ds.dir.display().to_string(),
            env: ds.meta.env.clone(),
            simulator: ds.meta.simulator.clone(),
            policy: ds.meta.policy.clone(),
            image_size: ds.image_size(),
            episodes: ds.episodes(),
            frames: ds.len(),
            episode_len_mean: lens.iter().map(|&l| l as f64).sum::<f64>() / lens.len().max(1) as f64,
            episode_len_min: lens.iter().copied().min().unwrap_or(0) as usize,
            episode_len_max: lens.iter().copied().max().unwrap_or(0) as usize,
            max_episode_steps: ds.meta.max_episode_steps,
            episodes_ended_early: lens
                .iter()
                .filter(|&&l| (l as usize) <= ds.meta.max_episode_steps)
                .count(),
            action_mean: stats.mean,
            action_std: stats.std,
            disk_bytes: ds.disk_bytes(),
            columns: ds
                .columns()
                .into_iter()
                .map(|(n, d, s)| (n, d.to_string(), s))
                .collect(),
        })
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "dataset   {}", self.dir)?;
        writeln!(
            f,
            "env       {} on {} (policy {}), {}x{} px",
            self.env, self.simulator, self.policy, self.image_size, self.image_size
        )?;
        writeln!(f, "episodes  {}", self.episodes)?;
        writeln!(f, "frames    {}", self.frames)?;
        writeln!(
            f,
            "ep length mean {:.1}, min {}, max {}",
            self.episode_len_mean, self.episode_len_min, self.episode_len_max
        )?;
        writeln!(
            f,
            "ended at success before the {}-step limit: {} ({:.1}%)",
            self.max_episode_steps,
            self.episodes_ended_early,
            100.0 * self.episodes_ended_early as f64 / self.episodes.max(1) as f64
        )?;
        writeln!(f, "action    mean {:?}, std {:?}", self.action_mean, self.action_std)?;
        writeln!(f, "on disk   {:.1} MiB", self.disk_bytes as f64 / (1 << 20) as f64)?;
        writeln!(f, "columns")?;
        for (n, d, s) in &self.columns {
            writeln!(f, "  {n:<12} {d:<8} {s:?}")?;
        }
        Ok(())
    }
}
