//! Named suite recipes: per env, the data, model size and training budget a run uses, and the
//! evaluation every env shares (docs/presets.md "Recipes").
//!
//! `demo` is the demo's minutes-scale CPU recipe on every env (tiny preset, 300 steps). `cpu` is
//! the recipe measured on the project's 2-core machine for issue 25: per env, what reaches the
//! best success within 45 minutes of training per model (docs/results.md shows its learning
//! curves). `--quick` shrinks any recipe to a test-sized run; `--steps`, `--batch`, `--lr`,
//! `--episodes` and `--preset` override it on every env.

use std::collections::BTreeMap;

use fastlewm_data::Starts;
use serde::Serialize;

use super::Args;

/// How one env's data is collected and its models trained.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EnvRecipe {
    /// Episodes collected with the env's default data policy.
    pub episodes: usize,
    pub image_size: usize,
    /// Run every episode to the step limit (OGBench's Cube collection does).
    pub full_length: bool,
    pub preset: String,
    /// Optimizer steps of each main model (LeWM, Fast-LeWM).
    pub steps: u64,
    /// Optimizer steps of each ablation model.
    pub ablation_steps: u64,
    pub batch: usize,
    pub lr: f64,
    /// Evaluated snapshots of each main model before its last step, evenly spaced (the
    /// learning curve); 0 for none.
    pub curve_points: usize,
}

/// A whole suite run's sizes.
#[derive(Debug, Clone, Serialize)]
pub struct Recipe {
    pub name: String,
    pub envs: BTreeMap<String, EnvRecipe>,
    /// Evaluation episodes per seed and start set (the protocol: 50).
    pub eval_episodes: usize,
    /// Episodes of each learning-curve point (held-out starts, first seed).
    pub curve_episodes: usize,
    pub samples: usize,
    pub iterations: usize,
    pub elites: usize,
    pub budget: usize,
    pub seeds: Vec<u64>,
    /// The start sets every main evaluation runs on.
    pub starts: Vec<Starts>,
    /// GIFs written of the first episodes of each env's Fast-LeWM held-out evaluation.
    pub videos: usize,
}

/// The recipe names `--recipe` takes.
pub const NAMES: &str = "demo, cpu";

/// The `demo` recipe's env: the demo's CPU training (docs/presets.md) at the env's suite size.
fn demo_env(spec: &fastlewm_env::EnvSpec) -> EnvRecipe {
    EnvRecipe {
        episodes: spec.episodes.suite,
        image_size: 64,
        full_length: false,
        preset: "tiny".into(),
        steps: 300,
        ablation_steps: 300,
        batch: 32,
        lr: 1e-3,
        curve_points: 0,
    }
}

/// The `cpu` recipe's env (issue 25's measurements, docs/results.md "Recipe search").
fn cpu_env(spec: &fastlewm_env::EnvSpec) -> EnvRecipe {
    let base = EnvRecipe {
        curve_points: 3,
        ..demo_env(spec)
    };
    match spec.name {
        // Measured 2026-12-22 (docs/results.md "Issue 25 in progress"): at 1,500 steps both
        // models solve 90-98% of held-out starts; the curve's snapshots show where it levels.
        "two-room" => EnvRecipe {
            steps: 1500,
            ablation_steps: 1500,
            ..base
        },
        // OGBench collects Cube episodes to the step limit, the oracle moving on to new targets.
        "cube" => EnvRecipe {
            full_length: true,
            ..base
        },
        _ => base,
    }
}

impl Recipe {
    pub fn new(a: &Args) -> anyhow::Result<Self> {
        let per_env: fn(&fastlewm_env::EnvSpec) -> EnvRecipe = match a.recipe.as_str() {
            "demo" => demo_env,
            "cpu" => cpu_env,
            other => anyhow::bail!("--recipe: unknown recipe '{other}' (known: {NAMES})"),
        };
        let mut envs = BTreeMap::new();
        for env in &a.envs {
            let spec = fastlewm_env::env_spec(env).map_err(|e| anyhow::anyhow!("--envs: {e}"))?;
            let mut r = per_env(spec);
            if a.quick {
                r = EnvRecipe {
                    episodes: spec.episodes.quick,
                    steps: 4,
                    ablation_steps: 4,
                    batch: 4,
                    curve_points: r.curve_points.min(1),
                    ..r
                };
            }
            if let Some(p) = &a.preset {
                r.preset = p.clone();
            }
            if let Some(s) = a.steps {
                (r.steps, r.ablation_steps) = (s, s);
            }
            r.batch = a.batch.unwrap_or(r.batch);
            r.lr = a.lr.unwrap_or(r.lr);
            r.episodes = a.episodes.unwrap_or(r.episodes);
            anyhow::ensure!(
                r.curve_points == 0 || r.steps > r.curve_points as u64,
                "--steps {}: a learning curve of {} points needs more steps",
                r.steps,
                r.curve_points
            );
            envs.insert(env.clone(), r);
        }
        let (eval_episodes, samples, iterations, elites) = if a.quick { (2, 20, 2, 4) } else { (50, 300, 30, 30) };
        let eval_episodes = a.eval_episodes.unwrap_or(eval_episodes);
        Ok(Recipe {
            name: a.recipe.clone(),
            envs,
            eval_episodes,
            curve_episodes: eval_episodes,
            samples,
            iterations,
            elites,
            budget: 50,
            seeds: a.seeds.clone(),
            starts: a.starts.clone(),
            videos: if a.quick { 1 } else { 4 },
        })
    }

    /// `eval`'s arguments for this recipe's protocol on `run` and `data`: `episodes` episodes
    /// from start set `starts` drawn with `seed`.
    pub fn protocol(
        &self,
        (run, data): (std::path::PathBuf, std::path::PathBuf),
        episodes: usize,
        (starts, seed): (Starts, u64),
        engine: crate::engine::EngineChoice,
    ) -> crate::commands::eval::Args {
        let cem = (self.samples, self.iterations, self.elites);
        crate::commands::eval::Args {
            seed,
            budget: self.budget,
            starts,
            ..crate::commands::eval::Args::protocol(run, data, episodes, cem, engine)
        }
    }

    /// The recipe of `env` (one of `--envs`).
    pub fn env(&self, env: &str) -> &EnvRecipe {
        &self.envs[env]
    }
}

impl EnvRecipe {
    /// Steps between learning-curve snapshots (and checkpoints); the whole run without a curve.
    pub fn snapshot_spacing(&self) -> u64 {
        (self.steps / (self.curve_points as u64 + 1)).max(1)
    }

    /// The training steps of the snapshots on the learning curve, the last step excluded.
    pub fn snapshot_steps(&self) -> Vec<u64> {
        let d = self.snapshot_spacing();
        (1..=self.curve_points as u64)
            .map(|k| k * d)
            .filter(|&s| s < self.steps)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapshots_are_evenly_spaced_before_the_last_step() {
        let mut r = demo_env(fastlewm_env::env_spec("pusht").unwrap());
        (r.steps, r.curve_points) = (3000, 3);
        assert_eq!(r.snapshot_steps(), vec![750, 1500, 2250]);
        r.steps = 3001;
        assert_eq!(r.snapshot_steps(), vec![750, 1500, 2250]);
        r.curve_points = 0;
        assert!(r.snapshot_steps().is_empty());
    }
}
