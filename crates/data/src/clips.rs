//! Training clips (docs/model.md §3.2): `num_steps` frames at stride `frameskip` and the action
//! blocks between them, z-scored, NaN -> 0, each block = `frameskip` primitive actions
//! concatenated with the first one first.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::{ActionStats, Dataset};

/// Primitive actions per model action block (and frame stride).
pub const FRAMESKIP: usize = 5;

/// Splits episode ids into (train, validation) by episode, seeded. Splitting by episode
/// keeps every clip of a validation episode out of training (a clip-level split, as LeWM
/// does, leaks overlapping clips across the split).
pub fn split_episodes(episodes: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut ids: Vec<usize> = (0..episodes).collect();
    ids.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5b11_7000));
    let mut n_val = (episodes as f64 * val_fraction).round() as usize;
    if val_fraction > 0.0 && episodes >= 2 {
        n_val = n_val.clamp(1, episodes - 1);
    }
    let mut val = ids.split_off(episodes - n_val);
    ids.sort_unstable();
    val.sort_unstable();
    (ids, val)
}

/// Every valid clip `(episode, start)` of a set of episodes: `start + num_steps * frameskip
/// <= len`, so all frames and all action blocks of the clip exist.
#[derive(Debug, Clone)]
pub struct ClipIndex {
    pub clips: Vec<(u32, u32)>,
    pub num_steps: usize,
    pub frameskip: usize,
}

/// A batch of clips, laid out for the model: frames `[B, T, S, S, 3]` uint8 and action
/// blocks `[B, T, frameskip * A]` f32.
#[derive(Debug, Clone)]
pub struct ClipBatch {
    pub batch: usize,
    pub steps: usize,
    pub image_size: usize,
    pub block_dim: usize,
    pub frames: Vec<u8>,
    pub actions: Vec<f32>,
}

impl ClipIndex {
    pub fn new(ds: &Dataset, episodes: &[usize], num_steps: usize, frameskip: usize) -> Self {
        assert!(num_steps >= 1 && frameskip >= 1);
        let span = num_steps * frameskip;
        let mut clips = Vec::new();
        for &e in episodes {
            let len = ds.ep_len()[e] as usize;
            for start in 0..=len.saturating_sub(span) {
                if start + span <= len {
                    clips.push((e as u32, start as u32));
                }
            }
        }
        ClipIndex {
            clips,
            num_steps,
            frameskip,
        }
    }

    pub fn len(&self) -> usize {
        self.clips.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// Gathers the clips at `which` (indices into `clips`).
    pub fn load(&self, ds: &Dataset, stats: &ActionStats, which: &[usize]) -> ClipBatch {
        let (t, fs, a) = (self.num_steps, self.frameskip, ds.action_dim());
        let fb = ds.frame_bytes();
        let mut frames = Vec::with_capacity(which.len() * t * fb);
        let mut actions = Vec::with_capacity(which.len() * t * fs * a);
        for &i in which {
            let (e, start) = self.clips[i];
            let row0 = ds.ep_offset()[e as usize] as usize + start as usize;
            for k in 0..t {
                frames.extend_from_slice(ds.frame(row0 + k * fs));
            }
            for r in row0..row0 + t * fs {
                let n = actions.len();
                actions.extend_from_slice(ds.action(r));
                stats.normalise(&mut actions[n..]);
            }
        }
        ClipBatch {
            batch: which.len(),
            steps: t,
            image_size: ds.image_size(),
            block_dim: fs * a,
            frames,
            actions,
        }
    }
}

/// Seeded, epoch-wise shuffled batches. The order is a pure function of (seed, step), so a
/// resumed run sees exactly the batches an uninterrupted one would have seen.
#[derive(Debug, Clone)]
pub struct ClipSampler {
    pub index: ClipIndex,
    pub batch_size: usize,
    seed: u64,
    cached: Option<(u64, Vec<usize>)>,
}

impl ClipSampler {
    pub fn new(index: ClipIndex, batch_size: usize, seed: u64) -> Self {
        assert!(batch_size >= 1);
        ClipSampler {
            index,
            batch_size,
            seed,
            cached: None,
        }
    }

    /// Full batches per epoch (the ragged tail is dropped; at least one batch when any clip
    /// exists, smaller than `batch_size` if the index is tiny).
    pub fn batches_per_epoch(&self) -> usize {
        if self.index.is_empty() {
            0
        } else {
            (self.index.len() / self.batch_size).max(1)
        }
    }

    /// Clip indices of global batch number `step`.
    pub fn batch_indices(&mut self, step: u64) -> Vec<usize> {
        let per_epoch = self.batches_per_epoch() as u64;
        assert!(per_epoch > 0, "no clips to sample from");
        let (epoch, pos) = (step / per_epoch, (step % per_epoch) as usize);
        if self.cached.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let mut order: Vec<usize> = (0..self.index.len()).collect();
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch);
            order.shuffle(&mut rng);
            self.cached = Some((epoch, order));
        }
        let order = &self.cached.as_ref().expect("cached order").1;
        let b = self.batch_size.min(order.len());
        order[pos * b..(pos + 1) * b].to_vec()
    }

    pub fn batch(&mut self, ds: &Dataset, stats: &ActionStats, step: u64) -> ClipBatch {
        let which = self.batch_indices(step);
        self.index.load(ds, stats, &which)
    }
}
