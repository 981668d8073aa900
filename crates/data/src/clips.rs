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

/// Every valid clip `(episode, start)` of a set of episodes and its length in frames.
/// Fixed-length ([`ClipIndex::new`]): `num_steps` frames each, `start + num_steps * frameskip
/// <= len`, so all frames and all action blocks of the clip exist. Max-adaptive
/// ([`ClipIndex::max_adaptive`]): every start gets the longest clip that fits, as the
/// Fast-LeWM release samples them.
#[derive(Debug, Clone)]
pub struct ClipIndex {
    pub clips: Vec<(u32, u32)>,
    /// Frames of each clip (parallel to `clips`).
    pub steps: Vec<u8>,
    /// The longest clip's frames.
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
            steps: vec![num_steps as u8; clips.len()],
            clips,
            num_steps,
            frameskip,
        }
    }

    /// The release's "max_adaptive" clips: every start with at least `min_steps` frames after
    /// it, each with as many frames as fit, up to `max_steps`. A clip of `t` frames needs its
    /// rows `start ..= start + (t - 1) * frameskip` (the release's rule); its last action block,
    /// which no loss reads, is zero where it runs past the episode.
    pub fn max_adaptive(
        ds: &Dataset,
        episodes: &[usize],
        min_steps: usize,
        max_steps: usize,
        frameskip: usize,
    ) -> Self {
        assert!(1 <= min_steps && min_steps <= max_steps && max_steps <= u8::MAX as usize && frameskip >= 1);
        let (mut clips, mut steps) = (Vec::new(), Vec::new());
        for &e in episodes {
            let len = ds.ep_len()[e] as usize;
            for start in 0..len {
                let fit = (len - start - 1) / frameskip + 1;
                if fit >= min_steps {
                    clips.push((e as u32, start as u32));
                    steps.push(fit.min(max_steps) as u8);
                }
            }
        }
        ClipIndex {
            clips,
            steps,
            num_steps: max_steps,
            frameskip,
        }
    }

    /// Whether every clip has the same length.
    pub fn fixed(&self) -> bool {
        self.steps.iter().all(|&t| t as usize == self.num_steps)
    }

    pub fn len(&self) -> usize {
        self.clips.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// Gathers the clips at `which` (indices into `clips`, all of one length).
    pub fn load(&self, ds: &Dataset, stats: &ActionStats, which: &[usize]) -> ClipBatch {
        let t = which.first().map_or(self.num_steps, |&i| self.steps[i] as usize);
        assert!(
            which.iter().all(|&i| self.steps[i] as usize == t),
            "a clip batch mixes clip lengths"
        );
        let (fs, a) = (self.frameskip, ds.action_dim());
        let fb = ds.frame_bytes();
        let mut frames = Vec::with_capacity(which.len() * t * fb);
        let mut actions = Vec::with_capacity(which.len() * t * fs * a);
        for &i in which {
            let (e, start) = self.clips[i];
            let first = ds.ep_offset()[e as usize] as usize;
            let (row0, end) = (first + start as usize, first + ds.ep_len()[e as usize] as usize);
            for k in 0..t {
                frames.extend_from_slice(ds.frame(row0 + k * fs));
            }
            for r in row0..row0 + t * fs {
                let n = actions.len();
                if r < end {
                    actions.extend_from_slice(ds.action(r));
                    stats.normalise(&mut actions[n..]);
                } else {
                    actions.resize(n + a, 0.0);
                }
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
/// resumed run sees exactly the batches an uninterrupted one would have seen. A max-adaptive
/// index is batched as the release's sampler does it: one clip length per batch, each
/// length's clips shuffled and cut into full batches, the batches in shuffled order.
#[derive(Debug, Clone)]
pub struct ClipSampler {
    pub index: ClipIndex,
    pub batch_size: usize,
    seed: u64,
    cached: Option<(u64, Vec<Vec<usize>>)>,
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

    /// Clip indices by length, ascending.
    fn buckets(&self) -> Vec<Vec<usize>> {
        let mut buckets = vec![Vec::new(); self.index.num_steps + 1];
        for (i, &t) in self.index.steps.iter().enumerate() {
            buckets[t as usize].push(i);
        }
        buckets.retain(|b| !b.is_empty());
        buckets
    }

    /// Full batches per epoch (ragged tails are dropped; at least one batch when any clip
    /// exists, smaller than `batch_size` if the index is tiny).
    pub fn batches_per_epoch(&self) -> usize {
        if self.index.is_empty() {
            return 0;
        }
        if self.index.fixed() {
            return (self.index.len() / self.batch_size).max(1);
        }
        self.buckets()
            .iter()
            .map(|b| b.len() / self.batch_size)
            .sum::<usize>()
            .max(1)
    }

    /// Every batch of `epoch`, in order.
    fn epoch(&self, epoch: u64) -> Vec<Vec<usize>> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch);
        let b = self.batch_size;
        if self.index.fixed() {
            let mut order: Vec<usize> = (0..self.index.len()).collect();
            order.shuffle(&mut rng);
            let b = b.min(order.len());
            return order.chunks_exact(b).map(<[usize]>::to_vec).collect();
        }
        let mut buckets = self.buckets();
        let mut batches = Vec::new();
        for bucket in &mut buckets {
            bucket.shuffle(&mut rng);
            batches.extend(bucket.chunks_exact(b).map(<[usize]>::to_vec));
        }
        if batches.is_empty() {
            // Every length holds fewer clips than a batch: one smaller batch of the most common.
            let most = buckets.iter().max_by_key(|b| b.len()).expect("clips exist");
            batches.push(most.clone());
        }
        batches.shuffle(&mut rng);
        batches
    }

    /// Clip indices of global batch number `step`.
    pub fn batch_indices(&mut self, step: u64) -> Vec<usize> {
        let per_epoch = self.batches_per_epoch() as u64;
        assert!(per_epoch > 0, "no clips to sample from");
        let (epoch, pos) = (step / per_epoch, (step % per_epoch) as usize);
        if self.cached.as_ref().is_none_or(|(e, _)| *e != epoch) {
            self.cached = Some((epoch, self.epoch(epoch)));
        }
        self.cached.as_ref().expect("cached batches").1[pos].clone()
    }

    pub fn batch(&mut self, ds: &Dataset, stats: &ActionStats, step: u64) -> ClipBatch {
        let which = self.batch_indices(step);
        self.index.load(ds, stats, &which)
    }
}
