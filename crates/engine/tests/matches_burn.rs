//! The fused forward against burn's, on small configs with every parameter randomised (AdaLN-zero
//! would otherwise hide the modulation paths) and non-trivial BatchNorm running statistics.

use burn::prelude::*;
use burn::tensor::TensorData;
use fastlewm_engine::Engine;
use fastlewm_model::{ModelConfig, ModelKind, Variant, WorldModel, frames_tensor};

/// A small model of the given kind/variant: 32 px frames, 8 px patches, latent 48.
fn small_config(kind: ModelKind, variant: Variant) -> ModelConfig {
    let mut c = ModelConfig::preset("tiny", kind, 2).unwrap();
    c.latent_dim = 48;
    c.projector_hidden = 64;
    c.encoder.image_size = 32;
    c.encoder.patch_size = 8;
    c.encoder.width = 40;
    c.encoder.heads = 2;
    c.encoder.mlp_dim = 96;
    c.action_embedder.hidden = 64;
    c.lewm.depth = 2;
    c.lewm.heads = 4;
    c.lewm.head_dim = 20;
    c.lewm.mlp_dim = 128;
    c.fast.token_dim = 16;
    c.fast.token_hidden = 64;
    c.fast.latent_hidden = 64;
    c.fast.prefix_depth = 2;
    c.fast.prefix_heads = 4;
    c.fast.prefix_head_dim = 16;
    c.fast.prefix_mlp_dim = 96;
    c.fast.fusion_hidden = 80;
    c.fast.predictor_depth = 2;
    c.fast.value_heads = 2;
    c.fast.value_head_dim = 40;
    c.fast.predictor_mlp_dim = 128;
    c.with_variant(variant).unwrap()
}

/// The device RNG is global: tests running side by side must not interleave seed and draws.
static RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn random_model(config: &ModelConfig, seed: u64) -> (WorldModel, Device) {
    let _guard = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let device = Device::flex();
    device.seed(seed);
    let model = WorldModel::new(config, &device).unwrap();
    // Gammas 1 + N(0, 0.1^2), running variances U(0.5, 2), the rest N(0, 0.08^2).
    let model = fastlewm_engine::randomise(model, 0.08);
    (model, device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap()
}

fn normal(n: usize, seed: u64) -> Vec<f32> {
    // A small deterministic generator (xorshift + Box-Muller): inputs need no quality.
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut uniform = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| ((-2.0 * uniform().ln()).sqrt() * (2.0 * std::f64::consts::PI * uniform()).cos()) as f32)
        .collect()
}

/// max |a - b| relative to max |reference|; also returns the scale.
fn rel_diff(fused: &[f32], reference: &[f32]) -> (f32, f32) {
    assert_eq!(fused.len(), reference.len());
    let scale = reference.iter().fold(0f32, |m, v| m.max(v.abs()));
    let diff = fused.iter().zip(reference).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    (diff / scale, scale)
}

fn burn_predict(
    model: &WorldModel,
    device: &Device,
    z: &[f32],
    blocks: &[f32],
    batch: usize,
    nblocks: usize,
) -> Vec<f32> {
    let d = model.config().latent_dim;
    let bd = model.config().frameskip * model.config().action_dim;
    let rows = z.len() / d;
    let zt = Tensor::<2>::from_data(TensorData::new(z.to_vec(), [rows, d]), device);
    let zt = if rows == 1 { zt.repeat_dim(0, batch) } else { zt };
    let a = Tensor::<3>::from_data(TensorData::new(blocks.to_vec(), [batch, nblocks, bd]), device);
    to_vec(model.predict(zt, a).unwrap())
}

const TOL: f32 = 1e-4;

/// encode, then predict with a shared anchor (H = 5) and per-candidate anchors (H = 5 and 3).
fn check(kind: ModelKind, variant: Variant, seed: u64) {
    check_config(small_config(kind, variant), seed);
}

fn check_config(config: ModelConfig, seed: u64) {
    let (kind, variant) = (config.kind, config.variant);
    let (model, device) = random_model(&config, seed);
    let engine = Engine::from_model(&model).unwrap();
    let (d, s) = (config.latent_dim, config.encoder.image_size);
    let bd = config.frameskip * config.action_dim;

    let n = 3;
    let mut state = seed as u32 | 1;
    let frames: Vec<u8> = (0..n * s * s * 3)
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect();
    let want = to_vec(
        model
            .encode(frames_tensor(frames.clone(), [n, s, s, 3], &device))
            .unwrap(),
    );
    let got = engine.encode(&frames, n).unwrap();
    let (diff, scale) = rel_diff(&got, &want);
    eprintln!("{kind:?}/{variant:?} encode: rel diff {diff:e}, scale {scale}");
    assert!(
        diff <= TOL,
        "{kind:?}/{variant:?} encode: rel diff {diff:e} (scale {scale})"
    );

    // Two tasks of 51 and 50 candidates, each over two Fast-LeWM prefix chunks (48 at most):
    // every offset into the anchors and blocks is exercised.
    let batch = 101;
    let nblocks_list: &[usize] = if variant == Variant::LongAction { &[5] } else { &[5, 3] };
    for &nblocks in nblocks_list {
        let blocks = normal(batch * nblocks * bd, seed + nblocks as u64);
        for per_candidate in [false, true] {
            let z = if per_candidate {
                normal(batch * d, seed + 100)
            } else {
                got[..d].to_vec()
            };
            let want = burn_predict(&model, &device, &z, &blocks, batch, nblocks);
            let fused = engine.predict(&z, &blocks, batch, nblocks).unwrap();
            let (diff, scale) = rel_diff(&fused, &want);
            eprintln!(
                "{kind:?}/{variant:?} nblocks {nblocks} per-candidate {per_candidate}: rel diff {diff:e}, scale {scale}"
            );
            assert!(
                diff <= TOL,
                "{kind:?}/{variant:?} predict nblocks {nblocks} per-candidate z {per_candidate}: rel diff {diff:e} (scale {scale})"
            );
            // The planner's subsets (terminal; self-consistency's re-anchor + terminal; the
            // first): the same latents as the full prediction.
            let outs = want.len() / (batch * d);
            let mut subsets = vec![vec![outs - 1], vec![0]];
            if outs > 2 {
                subsets.push(vec![1, outs - 1]);
            }
            for wanted in subsets {
                let part = engine
                    .predict_outputs(&z, &blocks, batch, nblocks, Some(&wanted))
                    .unwrap();
                let (diff, _) = rel_diff(
                    &part,
                    &fastlewm_infer::pick_outputs(&want, batch, outs, d, &wanted).unwrap(),
                );
                assert!(
                    diff <= TOL,
                    "{kind:?}/{variant:?} outputs {wanted:?}: rel diff {diff:e}"
                );
                let (same, _) = rel_diff(
                    &part,
                    &fastlewm_infer::pick_outputs(&fused, batch, outs, d, &wanted).unwrap(),
                );
                assert!(
                    same <= 1e-6,
                    "{kind:?}/{variant:?} outputs {wanted:?} vs all outputs: {same:e}"
                );
            }
            // The comparison must be able to fail: outputs really depend on the candidate's
            // actions, by well over the tolerance.
            let first = &want[..outs * d];
            let second = &want[outs * d..2 * outs * d];
            let spread = first.iter().zip(second).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                spread > 10.0 * TOL * scale,
                "outputs barely depend on the candidate ({spread})"
            );
        }
    }
}

#[test]
fn fast_lewm_matches_burn() {
    check(ModelKind::FastLewm, Variant::Full, 11);
}

#[test]
fn fast_lewm_terminal_only_matches_burn() {
    check(ModelKind::FastLewm, Variant::TerminalOnly, 12);
}

#[test]
fn fast_lewm_without_state_token_matches_burn() {
    check(ModelKind::FastLewm, Variant::NoStateToken, 13);
}

#[test]
fn lewm_matches_burn() {
    check(ModelKind::Lewm, Variant::Full, 14);
}

/// 16 heads of 32: the engine's LeWM attention runs in two groups of 8 heads (keys/values
/// regrouped in the cache, the output projection summed over groups).
#[test]
fn lewm_in_head_groups_matches_burn() {
    let mut config = small_config(ModelKind::Lewm, Variant::Full);
    config.lewm.heads = 16;
    config.lewm.head_dim = 32;
    let engine_groups = fastlewm_engine::lewm::head_groups(16, 32);
    assert_eq!(engine_groups, 2);
    check_config(config, 16);
}

#[test]
fn long_action_lewm_matches_burn() {
    check(ModelKind::Lewm, Variant::LongAction, 15);
}

#[test]
fn shared_and_repeated_anchors_agree() {
    // A shared z row (latent token and fused anchor cached) and the same z repeated per candidate give the same
    // latents; a second call with another shared z must not reuse the first one's cache.
    let config = small_config(ModelKind::FastLewm, Variant::Full);
    let (model, _) = random_model(&config, 21);
    let engine = Engine::from_model(&model).unwrap();
    let (d, bd, batch) = (config.latent_dim, 10, 30);
    let blocks = normal(batch * 5 * bd, 1);
    for seed in [2, 3] {
        let z = normal(d, seed);
        let repeated: Vec<f32> = (0..batch).flat_map(|_| z.iter().copied()).collect();
        let a = engine.predict(&z, &blocks, batch, 5).unwrap();
        let b = engine.predict(&repeated, &blocks, batch, 5).unwrap();
        let (diff, _) = rel_diff(&a, &b);
        assert!(diff < 1e-6, "seed {seed}: {diff:e}");
    }
}

#[test]
fn thread_counts_give_the_same_latents() {
    // Each pool thread runs one share of the candidates (of the frames' token rows): 1, 2 and
    // 3 threads cut 61 candidates at different places, which must not change a bit.
    for kind in [ModelKind::FastLewm, ModelKind::Lewm] {
        let config = small_config(kind, Variant::Full);
        let (model, _) = random_model(&config, 22);
        let engine = Engine::from_model(&model).unwrap();
        let (d, bd, batch) = (config.latent_dim, 10, 61);
        let blocks = normal(batch * 5 * bd, 4);
        let z = normal(batch * d, 5);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| engine.predict(&z, &blocks, batch, 5).unwrap())
        };
        let one = run(1);
        for threads in [2, 3] {
            assert!(run(threads) == one, "{kind:?}: {threads} threads differ from 1");
        }
        // The encoder cuts the token rows of 3 frames (17 each) into shares that split frames.
        let s = config.encoder.image_size;
        let frames: Vec<u8> = (0..3 * s * s * 3).map(|i| (i * 7919 % 251) as u8).collect();
        let encode = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| engine.encode(&frames, 3).unwrap())
        };
        let one = encode(1);
        for threads in [2, 4] {
            let (diff, _) = rel_diff(&encode(threads), &one);
            assert!(
                diff < 1e-6,
                "{kind:?} encode: {threads} threads differ from 1 by {diff:e}"
            );
        }
    }
}

#[test]
fn bad_shapes_are_errors() {
    let config = small_config(ModelKind::Lewm, Variant::Full);
    let (model, _) = random_model(&config, 31);
    let engine = Engine::from_model(&model).unwrap();
    assert!(engine.encode(&[0u8; 10], 1).is_err());
    assert!(engine.predict(&[0.0; 47], &[0.0; 50], 1, 5).is_err());
    assert!(engine.predict(&[0.0; 48], &[0.0; 49], 1, 5).is_err());
    for bad in [&[][..], &[2, 1], &[5], &[1, 1]] {
        assert!(
            engine.predict_outputs(&[0.0; 48], &[0.0; 50], 1, 5, Some(bad)).is_err(),
            "{bad:?}"
        );
    }
}

#[test]
#[ignore = "needs AMX: .ci/run runs it with --ignored where the CPU has amx_tile"]
fn bf16_dynamics_stay_close_to_fp32() {
    // With AMX, the bf16 engine's latents stay within bf16's rounding of the fp32 ones (a few
    // parts in a thousand of the scale), and really differ (so bf16 really ran).
    assert!(fastlewm_engine::bf16::amx_available(), "this CPU has no AMX");
    for kind in [ModelKind::FastLewm, ModelKind::Lewm] {
        let config = small_config(kind, Variant::Full);
        let (model, _) = random_model(&config, 41);
        let fp32 = Engine::from_model(&model).unwrap();
        let bf16 = Engine::from_model(&model)
            .unwrap()
            .with_precision(fastlewm_engine::Precision::Bf16)
            .unwrap();
        let (d, bd, batch) = (config.latent_dim, 10, 37);
        let blocks = normal(batch * 5 * bd, 5);
        let z = normal(d, 6);
        let a = fp32.predict(&z, &blocks, batch, 5).unwrap();
        let b = bf16.predict(&z, &blocks, batch, 5).unwrap();
        let (diff, scale) = rel_diff(&b, &a);
        eprintln!("{kind:?} bf16 vs fp32: rel diff {diff:e}, scale {scale}");
        assert!(diff < 3e-2 && diff > 1e-6, "{kind:?} bf16 vs fp32: rel diff {diff:e}");
    }
}
