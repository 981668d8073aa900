//! The engine: weights taken once from a trained burn `WorldModel`, and the two planner verbs.
//! `predict` gives each pool thread one share of the candidates (sized to the threads' recent
//! speeds: `schedule`); every thread runs the whole dynamics for its share with its own reused
//! scratch, so the threads never wait on each other inside a call.

use std::ops::Range;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use fastlewm_infer::{InferError, PlanningModel};
use fastlewm_model::{Dynamics, ModelConfig, WorldModel};

use crate::bf16::Precision;
use crate::error::EngineError;
use crate::fast_lewm::FastLewmWeights;
use crate::gemm::tiles_of;
use crate::lewm::LewmWeights;
use crate::predictor::{self, AnchorFusion};
use crate::schedule::{Balance, on_each_thread, split_rows};
use crate::scratch::{Buf, Scratch, ScratchPool, grow};
use crate::vit::VitWeights;

/// Candidates per Fast-LeWM prefix-encoder chunk: enough rows (x H) for efficient GEMMs, few
/// enough that a chunk's activations stay in cache.
const PREFIX_CHUNK: usize = 48;
/// Most candidates per LeWM chunk: most rollout steps pass one new token per candidate through
/// each weight matrix (`c` rows), so the larger the chunk, the fewer times its ~36 MiB of
/// predictor weights come from L3 per FLOP. The cap holds a chunk's key/value cache (~150 KiB per candidate) near 40 MiB, and
/// is above any share of the planner's 300 candidates, so a share is one chunk.
const LEWM_CHUNK: usize = 256;

/// One per engine and never moved in a loop, so the variants' size difference does not matter.
#[allow(clippy::large_enum_variant)]
enum DynamicsWeights {
    Lewm(LewmWeights),
    FastLewm(FastLewmWeights),
}

/// What Fast-LeWM derives from the last shared anchor (the same z for a whole plan): the
/// latent token's keys/values and the predictor's folded fusion.
#[derive(Default)]
struct StateCache {
    z: Vec<f32>,
    kv: Vec<f32>,
    fusion: Option<Arc<AnchorFusion>>,
}

/// A fused fp32 CPU forward of a world model for planning.
pub struct Engine {
    config: ModelConfig,
    encoder: VitWeights,
    dynamics: DynamicsWeights,
    pool: ScratchPool,
    state_cache: Mutex<StateCache>,
    /// Fast-LeWM's prefix-encoder outputs for every wanted prefix of a call, kept for the next.
    prefixes: Mutex<Buf>,
    /// Number format of the dynamics' products (the encoder always runs fp32).
    precision: Precision,
    /// Each thread's recent speed, for the next call's shares.
    balance: Balance,
}

impl Engine {
    /// Copies (and folds) every weight of `model`. The model must be in eval form: BatchNorm
    /// running statistics are used, dropout is absent.
    pub fn from_model(model: &WorldModel) -> Result<Self, EngineError> {
        let dynamics = match &model.dynamics {
            Dynamics::Lewm(m) => DynamicsWeights::Lewm(LewmWeights::new(model, m)?),
            Dynamics::FastLewm(m) => DynamicsWeights::FastLewm(FastLewmWeights::new(model, m)?),
        };
        Ok(Self {
            config: model.config().clone(),
            encoder: VitWeights::new(model)?,
            dynamics,
            pool: ScratchPool::default(),
            state_cache: Mutex::new(StateCache::default()),
            prefixes: Mutex::new(Buf::default()),
            precision: Precision::F32,
            balance: Default::default(),
        })
    }

    /// The engine with its dynamics' products in `p`. `Precision::Bf16` needs AMX (and Linux's
    /// permission for it); where it is missing this is an error, not a silent fp32 run.
    pub fn with_precision(mut self, p: Precision) -> Result<Self, EngineError> {
        if p == Precision::Bf16 && !crate::bf16::amx_available() {
            return Err(EngineError::Unsupported(
                "bf16 needs AMX-BF16 and the kernel's tile-data permission",
            ));
        }
        self.precision = p;
        Ok(self)
    }

    pub fn precision(&self) -> Precision {
        self.precision
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Planner block length (frameskip * A).
    pub fn planner_block_dim(&self) -> usize {
        self.config.planner_block_dim()
    }

    /// uint8 frames `[n, S, S, 3]` -> latents `[n, D]`.
    pub fn encode(&self, frames: &[u8], n: usize) -> Result<Vec<f32>, EngineError> {
        let s = self.config.encoder.image_size;
        if frames.len() != n * s * s * 3 {
            return Err(EngineError::Shape {
                what: "frames",
                expected: format!("{n} x {s} x {s} x 3 bytes"),
                got: format!("{} bytes", frames.len()),
            });
        }
        // On a pool thread, as in `predict_outputs`.
        Ok(rayon::scope(|_| self.encoder.encode(frames, n, &self.pool)))
    }

    /// Predicted latents `[batch, P, D]` from anchors `z` (`[1, D]` shared or `[batch, D]`) and
    /// planner blocks `[batch, nblocks, frameskip * A]`; P = nblocks, or nblocks / 5 for
    /// Long-Action LeWM (its blocks are regrouped into blocks of 25 primitive actions).
    pub fn predict(&self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, EngineError> {
        self.predict_outputs(z, blocks, batch, nblocks, None)
    }

    /// [`Self::predict`] restricted to the output indices `outputs` (ascending; None: all):
    /// `[batch, outputs.len(), D]`. Fast-LeWM runs its prefix encoder on every block (the
    /// causal attention needs them all) but its pointwise predictor only on the wanted prefixes,
    /// since predictor token k reads prefix k alone; a CEM cost that reads the terminal latent
    /// needs one of the H predictor rows per candidate. LeWM's rollout needs every step anyway.
    pub fn predict_outputs(
        &self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: Option<&[usize]>,
    ) -> Result<Vec<f32>, EngineError> {
        let d = self.config.latent_dim;
        let pb = self.planner_block_dim();
        let mb = self.config.action_block_dim();
        if z.len() != d && z.len() != batch * d {
            return Err(EngineError::Shape {
                what: "z",
                expected: format!("[1, {d}] or [{batch}, {d}]"),
                got: format!("{} values", z.len()),
            });
        }
        if blocks.len() != batch * nblocks * pb || !(nblocks * pb).is_multiple_of(mb) || nblocks * pb < mb {
            return Err(EngineError::Shape {
                what: "action blocks",
                expected: format!("[{batch}, nblocks, {pb}] with nblocks * {pb} a multiple of {mb}"),
                got: format!("{} values for nblocks {nblocks}", blocks.len()),
            });
        }
        let m = nblocks * pb / mb;
        let all: Vec<usize> = (0..m).collect();
        let outputs = outputs.unwrap_or(&all);
        if outputs.is_empty() || outputs.windows(2).any(|w| w[0] >= w[1]) || outputs[outputs.len() - 1] >= m {
            return Err(EngineError::Shape {
                what: "outputs",
                expected: format!("ascending indices below {m}"),
                got: format!("{outputs:?}"),
            });
        }
        let w = outputs.len();
        let mut out = vec![0f32; batch * w * d];
        if batch == 0 {
            return Ok(out);
        }
        // On a pool thread from the start: the serial steps between parallel ones then run
        // there, instead of on a caller thread that sleeps through every parallel step and
        // wakes to compete with the spinning workers.
        rayon::scope(|_| self.dynamics_into(z, blocks, batch, m, outputs, &mut out));
        Ok(out)
    }

    /// The dynamics of [`Self::predict_outputs`] after its checks: `m` model blocks per
    /// candidate, `out` `[batch, outputs.len(), D]`, one share of the candidates per thread.
    fn dynamics_into(&self, z: &[f32], blocks: &[f32], batch: usize, m: usize, outputs: &[usize], out: &mut [f32]) {
        let d = self.config.latent_dim;
        let mb = self.config.action_block_dim();
        let w = outputs.len();
        let shares = self.balance.shares(batch, rayon::current_num_threads());
        let outs = split_rows(out, &shares, w * d);
        let shared = z.len() == d && batch > 1 || batch == 1;
        // The anchor rows of candidates `r` (one shared row when z is broadcast).
        let anchors = |r: &Range<usize>| if shared { &z[..d] } else { &z[r.start * d..r.end * d] };
        let blocks_of = |r: &Range<usize>| &blocks[r.start * m * mb..r.end * m * mb];
        match &self.dynamics {
            DynamicsWeights::Lewm(lewm) => {
                let items = shares.into_iter().zip(outs).collect();
                self.balanced(items, |share, out| {
                    let mut s = self.pool.take();
                    for (start, c) in tiles_of(share.len(), LEWM_CHUNK) {
                        let r = share.start + start..share.start + start + c;
                        let o = &mut out[start * w * d..(start + c) * w * d];
                        let (zc, bc) = (anchors(&r), blocks_of(&r));
                        if w == m {
                            lewm.predict_chunk(zc, bc, c, m, o, &mut s, self.precision);
                        } else {
                            // The rollout needs every step; keep the wanted ones.
                            let mut full = std::mem::take(&mut s.full);
                            let all = grow(&mut full, c * m * d);
                            lewm.predict_chunk(zc, bc, c, m, all, &mut s, self.precision);
                            for cand in 0..c {
                                for (j, &k) in outputs.iter().enumerate() {
                                    o[(cand * w + j) * d..(cand * w + j + 1) * d]
                                        .copy_from_slice(&all[(cand * m + k) * d..(cand * m + k + 1) * d]);
                                }
                            }
                            s.full = full;
                        }
                    }
                    self.pool.put(s);
                });
            }
            DynamicsWeights::FastLewm(fast) => {
                let (cache, fusion) = if shared {
                    let mut cache = self.state_cache.lock().unwrap_or_else(|e| e.into_inner());
                    if cache.z != z[..d] || cache.fusion.is_none() {
                        let mut kv = Vec::new();
                        if fast.latent.is_some() {
                            kv.resize(fast.state_kv_len(), 0.0);
                            let mut s = self.pool.take();
                            fast.state_kv(&z[..d], 1, &mut s, &mut kv, self.precision);
                            self.pool.put(s);
                        }
                        cache.z = z[..d].to_vec();
                        cache.kv = kv;
                        cache.fusion = Some(Arc::new(AnchorFusion::new(&fast.predictor.fusion_fc1, &z[..d])));
                    }
                    (fast.latent.is_some().then(|| cache.kv.clone()), cache.fusion.clone())
                } else {
                    (None, None)
                };
                let mut prefixes = self.prefixes.lock().unwrap_or_else(|e| e.into_inner());
                let prefixes = split_rows(grow(&mut prefixes, batch * w * d), &shares, w * d);
                let items = shares.into_iter().zip(outs.into_iter().zip(prefixes)).collect();
                self.balanced(items, |r, (o, p)| {
                    let mut s = self.pool.take();
                    let (zc, bc) = (anchors(&r), blocks_of(&r));
                    self.fast_task(
                        fast,
                        cache.as_deref(),
                        fusion.as_deref(),
                        zc,
                        shared,
                        bc,
                        r.len(),
                        m,
                        outputs,
                        p,
                        o,
                        &mut s,
                    );
                    self.pool.put(s);
                });
            }
        }
    }

    /// Runs `f` on each thread's share of the candidates, and records how fast each went.
    fn balanced<T: Send>(&self, items: Vec<(Range<usize>, T)>, f: impl Fn(Range<usize>, T) + Sync) {
        on_each_thread(items, |thread, (share, item)| {
            let (t0, n) = (Instant::now(), share.len());
            if n > 0 {
                f(share, item);
                self.balance.record(thread, n, t0.elapsed().as_secs_f64());
            }
        });
    }

    /// One Fast-LeWM task, end to end: `c` candidates' prefixes in chunks of PREFIX_CHUNK,
    /// then the predictor on all of their rows. `cache`: the shared anchor's state-token
    /// keys/values (else they are computed per chunk from `z`, one anchor per candidate, or the
    /// one shared row); `fusion`: the predictor's fusion folded for a shared anchor.
    /// `prefixes` and `out` are the task's `[c, outputs.len(), D]`.
    #[allow(clippy::too_many_arguments)]
    fn fast_task(
        &self,
        fast: &FastLewmWeights,
        cache: Option<&[f32]>,
        fusion: Option<&AnchorFusion>,
        z: &[f32],
        shared: bool,
        blocks: &[f32],
        c: usize,
        m: usize,
        outputs: &[usize],
        prefixes: &mut [f32],
        out: &mut [f32],
        s: &mut Scratch,
    ) {
        let d = self.config.latent_dim;
        let (w, mb) = (outputs.len(), self.config.action_block_dim());
        for (start, n) in tiles_of(c, PREFIX_CHUNK) {
            let bc = &blocks[start * m * mb..(start + n) * m * mb];
            let pc = &mut prefixes[start * w * d..(start + n) * w * d];
            match cache {
                Some(kv) => fast.prefix_chunk(kv, true, bc, n, m, outputs, pc, s, self.precision),
                None => {
                    let mut kv = std::mem::take(&mut s.kv);
                    let rows: &[f32] = if fast.latent.is_some() {
                        let zc = if shared {
                            &z[..d]
                        } else {
                            &z[start * d..(start + n) * d]
                        };
                        let rows = grow(&mut kv, n * fast.state_kv_len());
                        fast.state_kv(zc, n, s, rows, self.precision);
                        rows
                    } else {
                        &[]
                    };
                    fast.prefix_chunk(rows, false, bc, n, m, outputs, pc, s, self.precision);
                    s.kv = kv;
                }
            }
        }
        // Each row's anchor.
        let mut full = std::mem::take(&mut s.full);
        let anchors = grow(&mut full, c * w * d);
        for (r, zr) in anchors.chunks_exact_mut(d).enumerate() {
            let cand = r / w;
            zr.copy_from_slice(if shared { &z[..d] } else { &z[cand * d..(cand + 1) * d] });
        }
        predictor::run(&fast.predictor, fusion, d, prefixes, anchors, out, s, self.precision);
        s.full = full;
    }
}

impl PlanningModel for Engine {
    fn names(&self) -> (&'static str, &'static str) {
        self.config.names()
    }

    fn latent_dim(&self) -> usize {
        self.config.latent_dim
    }

    fn block_dim(&self) -> usize {
        self.planner_block_dim()
    }

    fn image_size(&self) -> usize {
        self.config.encoder.image_size
    }

    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        self.config.model_calls_per_candidate(blocks)
    }

    fn blocks_per_output(&self) -> usize {
        self.config.blocks_per_output()
    }

    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError> {
        let s = self.image_size();
        let frames = frames.get(..n * s * s * 3).unwrap_or(frames);
        Ok(Engine::encode(self, frames, n)?)
    }

    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError> {
        Ok(Engine::predict(self, z, blocks, batch, nblocks)?)
    }

    fn predict_outputs(
        &mut self,
        z: &[f32],
        blocks: &[f32],
        batch: usize,
        nblocks: usize,
        outputs: &[usize],
    ) -> Result<Vec<f32>, InferError> {
        Ok(Engine::predict_outputs(self, z, blocks, batch, nblocks, Some(outputs))?)
    }
}
