//! An exact analytic Two-Room "world model": its latent is the agent position read off the
//! frame (the red-weighted centroid), its dynamics the env's own step rule. A ground truth for
//! testing planners and analyses: with it, planning failures and open-loop errors can only come
//! from the code under test, not from a learned model. A test oracle, not part of any crate's
//! API: the plan and analysis tests include this file.

use fastlewm_data::ActionStats;
use fastlewm_env::two_room::{TwoRoom, WORLD};

use fastlewm_infer::{InferError, PlanningModel};

pub struct ExactTwoRoom {
    pub stats: ActionStats,
    pub size: usize,
    /// Added to every predicted latent once per `predict` call (0 = consistent).
    pub bias: f32,
}

impl ExactTwoRoom {
    pub fn new(stats: ActionStats, size: usize) -> Self {
        ExactTwoRoom { stats, size, bias: 0.0 }
    }
}

impl PlanningModel for ExactTwoRoom {
    fn names(&self) -> (&'static str, &'static str) {
        ("exact", "full")
    }
    fn latent_dim(&self) -> usize {
        2
    }
    fn block_dim(&self) -> usize {
        10
    }
    fn image_size(&self) -> usize {
        self.size
    }
    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        blocks
    }
    /// Red-weighted centroid of the frame, in world px.
    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError> {
        let s = self.size;
        let scale = WORLD / s as f32;
        let mut out = Vec::new();
        for f in frames.chunks_exact(s * s * 3).take(n) {
            let (mut wx, mut wy, mut w) = (0f32, 0f32, 0f32);
            for i in 0..s {
                for j in 0..s {
                    let p = &f[(i * s + j) * 3..][..3];
                    let red = (p[0] as f32 - p[1] as f32).max(0.0);
                    let red = red * red;
                    wx += red * ((j as f32 + 0.5) * scale - 0.5);
                    wy += red * ((i as f32 + 0.5) * scale - 0.5);
                    w += red;
                }
            }
            out.extend([wx / w, wy / w]);
        }
        Ok(out)
    }
    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError> {
        let mut out = Vec::with_capacity(batch * nblocks * 2);
        for b in 0..batch {
            let mut p = if z.len() == 2 {
                [z[0], z[1]]
            } else {
                [z[2 * b], z[2 * b + 1]]
            };
            for k in 0..nblocks {
                for j in 0..5 {
                    let mut a = blocks[(b * nblocks + k) * 10 + 2 * j..][..2].to_vec();
                    self.stats.denormalise(&mut a);
                    p = TwoRoom::next_position(p, [a[0], a[1]]);
                }
                out.extend([p[0] + self.bias, p[1] + self.bias]);
            }
        }
        Ok(out)
    }
}
