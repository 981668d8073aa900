use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::Env;

/// A data-collection policy: maps the env's current state to a primitive action.
///
/// Policies read the env through its public interface only (`state`, `goal_state`), so
/// the same policy object can drive an env restored from a dataset row.
pub trait Policy: Send {
    /// Called at the start of each episode, after `env.reset`.
    fn begin_episode(&mut self, _env: &dyn Env, _seed: u64) {}
    /// The next primitive action, of length `env.action_dim()`.
    fn act(&mut self, env: &dyn Env) -> Vec<f32>;
}

/// Uniform random actions in [-1, 1]^A.
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn begin_episode(&mut self, _env: &dyn Env, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0005_eed0_fa11_u64);
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        (0..env.action_dim())
            .map(|_| self.rng.random_range(-1.0f32..=1.0))
            .collect()
    }
}

/// stable-worldmodel's `ExpertPolicy` noise on an OGBench oracle's action: Gaussian of standard
/// deviations `[xi, xi, xi, 3 xi, 10 xi]` (position, yaw, gripper), then clipped to [-1, 1].
pub(crate) fn expert_noise(a: &[f64; 5], xi: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    const SCALES: [f64; 5] = [1.0, 1.0, 1.0, 3.0, 10.0];
    a.iter()
        .zip(SCALES)
        .map(|(&v, s)| {
            let n: f64 = StandardNormal.sample(rng);
            (v + xi * s * n).clamp(-1.0, 1.0) as f32
        })
        .collect()
}
