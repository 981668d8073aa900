//! Whole-model tests: exact parameter counts, gradient flow through every parameter and through
//! both loss branches, the planner interface, checkpoints.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};

use crate::config::{ModelConfig, ModelKind, Variant};
use crate::params::trainable_parameters;
use crate::sigreg::random_projections;
use crate::world_model::WorldModel;

/// A model small enough for a gradient test in well under a second.
fn micro(kind: ModelKind, variant: Variant) -> ModelConfig {
    let mut c = ModelConfig::preset("tiny", kind, 2)
        .unwrap()
        .with_variant(variant)
        .unwrap();
    c.latent_dim = 32;
    c.projector_hidden = 48;
    c.sigreg_projections = 64;
    c.encoder.image_size = 16;
    c.encoder.patch_size = 8;
    c.encoder.width = 24;
    c.encoder.depth = 1;
    c.encoder.heads = 2;
    c.encoder.mlp_dim = 48;
    c.action_embedder.hidden = 24;
    c.lewm.depth = 2;
    c.lewm.heads = 2;
    c.lewm.head_dim = 8;
    c.lewm.mlp_dim = 48;
    c.fast.token_dim = 8;
    c.fast.token_hidden = 24;
    c.fast.latent_hidden = 24;
    c.fast.prefix_depth = 2;
    c.fast.prefix_heads = 4;
    c.fast.prefix_head_dim = 8;
    c.fast.prefix_mlp_dim = 48;
    c.fast.fusion_hidden = 40;
    c.fast.predictor_depth = 2;
    c.fast.value_heads = 2;
    c.fast.value_head_dim = 12;
    c.fast.predictor_mlp_dim = 48;
    c.validate().unwrap();
    c
}

fn all_micro_configs() -> Vec<ModelConfig> {
    vec![
        micro(ModelKind::Lewm, Variant::Full),
        micro(ModelKind::Lewm, Variant::LongAction),
        micro(ModelKind::FastLewm, Variant::Full),
        micro(ModelKind::FastLewm, Variant::TerminalOnly),
        micro(ModelKind::FastLewm, Variant::NoStateToken),
    ]
}

/// A batch of random clips shaped for `c`: frames [B, T, S, S, 3] uint8, blocks [B, T, block].
fn clips(c: &ModelConfig, b: usize, seed: u64, dev: &Device) -> (Tensor<5, Int>, Tensor<3>) {
    let t = c.clip_frames();
    let s = c.encoder.image_size;
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let bytes: Vec<u8> = (0..b * t * s * s * 3)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 56) as u8
        })
        .collect();
    let frames = Tensor::<5, Int>::from_data(TensorData::new(bytes, [b, t, s, s, 3]), dev);
    let blocks = Tensor::random([b, t, c.action_block_dim()], Distribution::Normal(0.0, 1.0), dev);
    (frames, blocks)
}

#[test]
fn lewm_paper_parameter_count_is_exact() {
    let dev = Device::flex();
    let c = ModelConfig::preset("paper", ModelKind::Lewm, 2).unwrap();
    let counts = WorldModel::new(&c, &dev).unwrap().parameter_counts();
    assert_eq!(counts.get("encoder"), Some(5_501_376));
    assert_eq!(counts.get("projector"), Some(792_768));
    assert_eq!(counts.get("pred_proj"), Some(792_768));
    assert_eq!(counts.get("action_encoder"), Some(156_206));
    assert_eq!(counts.get("predictor"), Some(10_791_360));
    assert_eq!(counts.total, 18_034_478, "\n{counts}");
}

#[test]
fn fast_lewm_paper_parameter_count_equals_the_release() {
    // The release's 17,913,184 at A = 2, part by part (docs/model.md §2.4 has the arithmetic).
    let dev = Device::flex();
    let c = ModelConfig::preset("paper", ModelKind::FastLewm, 2).unwrap();
    let counts = WorldModel::new(&c, &dev).unwrap().parameter_counts();
    assert_eq!(counts.get("encoder"), Some(5_501_376));
    assert_eq!(counts.get("projector"), Some(792_768));
    assert_eq!(counts.get("prefix_encoder"), Some(1_802_848));
    assert_eq!(counts.get("predictor"), Some(9_023_424));
    assert_eq!(counts.get("pred_proj"), Some(792_768));
    assert_eq!(counts.total, 17_913_184, "\n{counts}");
    // No latent token: its MLP, Linear(192, 768) + Linear(768, 192), is gone.
    let no_latent = c.with_variant(Variant::NoStateToken).unwrap();
    let counts = WorldModel::new(&no_latent, &dev).unwrap().parameter_counts();
    assert_eq!(counts.get("prefix_encoder"), Some(1_802_848 - 295_872));
    assert_eq!(counts.total, 17_913_184 - 295_872);
}

/// Paths of parameters whose gradient is missing or zero.
fn dead_parameters(model: &WorldModel, c: &ModelConfig, seed: u64, dev: &Device) -> Vec<String> {
    let (frames, blocks) = clips(c, 6, seed, dev);
    let loss = model.loss(frames, blocks).unwrap();
    let grads = loss.total.backward();
    trainable_parameters(model, Some(&grads))
        .into_iter()
        .filter(|p| !p.grad_abs_sum.is_some_and(|g| g > 0.0))
        .map(|p| p.path)
        .collect()
}

#[test]
fn every_parameter_gets_a_gradient_once_the_gates_open() {
    let dev = Device::flex().autodiff();
    for c in all_micro_configs() {
        dev.seed(11);
        let mut model = WorldModel::new(&c, &dev).unwrap();
        // At init the zero-initialised gates block the branches they gate, but the gates
        // themselves (and the encoder) must learn.
        let dead = dead_parameters(&model, &c, 1, &dev);
        assert!(
            !dead.is_empty(),
            "{:?}: AdaLN-zero should silence some branches",
            c.variant
        );
        assert!(
            dead.iter()
                .all(|p| p.starts_with("dynamics.")
                    && !["adaln", "modulation", "fusion_fc2"].iter().any(|g| p.contains(g))),
            "{:?}: unexpected dead parameters at init: {dead:?}",
            c.variant
        );
        // One optimiser step opens the gates; then nothing may be left without a gradient.
        let (frames, blocks) = clips(&c, 6, 2, &dev);
        let grads = model.loss(frames, blocks).unwrap().total.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        let mut opt = AdamWConfig::new().init();
        model = opt.step(1e-3, model, grads);
        let dead = dead_parameters(&model, &c, 3, &dev);
        assert!(
            dead.is_empty(),
            "{:?} {:?}: no gradient for {dead:?}",
            c.kind,
            c.variant
        );
    }
}

#[test]
fn gradient_reaches_latents_through_prediction_and_target_branches() {
    // Latent 0 is only an input of the dynamics, the last latent only a target: both must get
    // a gradient from the prediction loss alone, so the encoder learns through both branches.
    let dev = Device::flex().autodiff();
    for c in all_micro_configs() {
        dev.seed(12);
        let model = WorldModel::new(&c, &dev).unwrap();
        let t = c.clip_frames();
        let latents = Tensor::<3>::random([4, t, c.latent_dim], Distribution::Normal(0.0, 1.0), &dev).require_grad();
        let blocks = Tensor::random([4, t, c.action_block_dim()], Distribution::Normal(0.0, 1.0), &dev);
        let grads = model.prediction_loss(latents.clone(), blocks).unwrap().backward();
        let g = latents.grad(&grads).expect("latent gradient");
        let per_step: Vec<f32> = g.abs().sum_dim(2).sum_dim(0).into_data().try_into_vec::<f32>().unwrap();
        assert!(
            per_step[0] > 0.0,
            "{:?}: no gradient through the prediction branch",
            c.variant
        );
        assert!(per_step[t - 1] > 0.0, "{:?}: target branch detached", c.variant);
        if c.variant == Variant::TerminalOnly {
            // Intermediate targets are not in the terminal-only loss.
            assert!(per_step[1..t - 1].iter().all(|v| *v == 0.0), "{per_step:?}");
        }
    }
}

#[test]
fn predict_gives_every_prefix_latent_for_each_model() {
    let dev = Device::flex();
    for c in all_micro_configs() {
        dev.seed(13);
        let model = WorldModel::new(&c, &dev).unwrap();
        let (frames, _) = clips(&c, 3, 4, &dev);
        let s = c.encoder.image_size;
        let z = model.encode(frames.narrow(1, 0, 1).reshape([3, s, s, 3])).unwrap();
        assert_eq!(z.dims(), [3, c.latent_dim]);
        // The planner always hands over H blocks of 5 primitive actions.
        let plan = Tensor::random(
            [3, c.horizon, c.frameskip * c.action_dim],
            Distribution::Normal(0.0, 1.0),
            &dev,
        );
        let out = model.predict(z.clone(), plan.clone()).unwrap();
        assert_eq!(out.dims(), [3, c.predicted_steps(), c.latent_dim], "{:?}", c.variant);
        if c.variant == Variant::LongAction {
            let joined = plan.reshape([3, 1, c.action_block_dim()]);
            let direct = model.predict(z.clone(), joined).unwrap();
            assert_eq!((out - direct).abs().max().into_scalar::<f32>(), 0.0);
        }
        let wrong = Tensor::zeros([3, c.horizon, 3], &dev);
        assert!(model.predict(z, wrong).is_err());
    }
}

#[test]
fn predict_outputs_are_the_chosen_rows_of_predict() {
    let dev = Device::flex().autodiff();
    for c in all_micro_configs() {
        dev.seed(17);
        let mut model = WorldModel::new(&c, &dev).unwrap();
        // A large optimiser step opens the zero-initialised gates, so prefixes really differ.
        let (frames, blocks) = clips(&c, 6, 5, &dev);
        let grads = GradientsParams::from_grads(model.loss(frames, blocks).unwrap().total.backward(), &model);
        model = AdamWConfig::new().init().step(0.05, model, grads);
        let model = model.valid();
        let inner = Device::flex();
        let z = Tensor::<2>::random([4, c.latent_dim], Distribution::Normal(0.0, 1.0), &inner);
        let plan = Tensor::random(
            [4, c.horizon, c.frameskip * c.action_dim],
            Distribution::Normal(0.0, 1.0),
            &inner,
        );
        let all = model.predict(z.clone(), plan.clone()).unwrap();
        let p = all.dims()[1];
        let mut subsets = vec![vec![p - 1], vec![0]];
        if p > 2 {
            subsets.push(vec![1, p - 1]);
            // The pick must matter: the first and last latents differ.
            let gap = (all.clone().narrow(1, 0, 1) - all.clone().narrow(1, p - 1, 1))
                .abs()
                .max();
            assert!(gap.into_scalar::<f32>() > 1e-3, "{:?}", c.variant);
        }
        for wanted in subsets {
            let part = model.predict_outputs(z.clone(), plan.clone(), &wanted).unwrap();
            assert_eq!(part.dims(), [4, wanted.len(), c.latent_dim]);
            for (j, &o) in wanted.iter().enumerate() {
                let diff = (part.clone().narrow(1, j, 1) - all.clone().narrow(1, o, 1)).abs().max();
                assert!(diff.into_scalar::<f32>() < 1e-5, "{:?} {wanted:?}", c.variant);
            }
        }
        for bad in [&[][..], &[1, 0], &[p]] {
            assert!(model.predict_outputs(z.clone(), plan.clone(), bad).is_err(), "{bad:?}");
        }
    }
}

#[test]
fn bad_frame_shapes_are_errors() {
    let dev = Device::flex();
    let c = micro(ModelKind::FastLewm, Variant::Full);
    let model = WorldModel::new(&c, &dev).unwrap();
    let frames = Tensor::<4, Int>::zeros([2, 8, 8, 3], &dev);
    let err = model.encode(frames).unwrap_err().to_string();
    assert!(err.contains("frames"), "{err}");
}

#[test]
fn checkpoint_round_trip_gives_identical_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let train_dev = Device::flex().autodiff();
    for c in [
        micro(ModelKind::Lewm, Variant::Full),
        micro(ModelKind::FastLewm, Variant::Full),
    ] {
        train_dev.seed(14);
        let model = WorldModel::new(&c, &train_dev).unwrap();
        // A training forward moves the BatchNorm running statistics off their initial values.
        let (frames, blocks) = clips(&c, 4, 5, &train_dev);
        let proj = random_projections(c.latent_dim, c.sigreg_projections, &train_dev);
        let _ = model.loss_with_projections(frames, blocks, proj).unwrap();
        let model = model.valid();
        let path = dir.path().join("model.safetensors");
        model.save(&path).unwrap();

        let dev = Device::flex();
        dev.seed(99);
        let loaded = WorldModel::load(&c, &path, &dev).unwrap();
        let (frames, blocks) = clips(&c, 3, 6, &dev);
        let s = c.encoder.image_size;
        let first = frames.narrow(1, 0, 1).reshape([3, s, s, 3]);
        let plan = blocks.narrow(1, 0, c.predicted_steps().min(c.clip_frames() - 1));
        let (za, zb) = (model.encode(first.clone()).unwrap(), loaded.encode(first).unwrap());
        assert_eq!((za.clone() - zb.clone()).abs().max().into_scalar::<f32>(), 0.0);
        let pa = model.predict(za, plan.clone()).unwrap();
        let pb = loaded.predict(zb, plan).unwrap();
        assert_eq!((pa - pb).abs().max().into_scalar::<f32>(), 0.0);

        // A fresh model of the same architecture differs (the test can fail).
        let fresh = WorldModel::new(&c, &dev).unwrap();
        let (frames, _) = clips(&c, 3, 6, &dev);
        let first = frames.narrow(1, 0, 1).reshape([3, s, s, 3]);
        let diff = (fresh.encode(first.clone()).unwrap() - loaded.encode(first).unwrap())
            .abs()
            .max();
        assert!(diff.into_scalar::<f32>() > 0.0);
    }
    // A checkpoint of another architecture is refused with the file's name.
    let path = dir.path().join("model.safetensors");
    let other = micro(ModelKind::Lewm, Variant::Full);
    let err = WorldModel::load(&other, &path, &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(err.contains("model.safetensors"), "{err}");
    let missing = WorldModel::load(&other, &dir.path().join("nope.safetensors"), &Device::flex());
    assert!(missing.is_err());
}

/// The planner's terminal-cost gradients (gradient planning) match central finite differences
/// of the same cost through the plain forward, for every model; the running BatchNorm
/// statistics are used (the frozen copy does not train them).
#[test]
fn terminal_cost_gradients_match_finite_differences() {
    use crate::planning::BurnPlanning;
    use fastlewm_infer::PlanningModel;
    for c in all_micro_configs() {
        let dev = Device::flex();
        dev.seed(21);
        let model = WorldModel::new(&c, &dev).unwrap();
        let mut p = BurnPlanning::new(model, dev.clone());
        let (d, bd) = (p.latent_dim(), p.block_dim());
        let nblocks = 5;
        let batch = 2;
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let z0: Vec<f32> = (0..d).map(|_| next()).collect();
        let goal: Vec<f32> = (0..d).map(|_| next()).collect();
        let blocks: Vec<f32> = (0..batch * nblocks * bd).map(|_| next()).collect();
        let (costs, grads) = p.terminal_cost_gradient(&z0, &goal, &blocks, batch, nblocks).unwrap();
        let last = nblocks / p.blocks_per_output() - 1;
        let cost_of = |p: &mut BurnPlanning, b: &[f32]| -> Vec<f32> {
            let z = p.predict_outputs(&z0, b, batch, nblocks, &[last]).unwrap();
            (0..batch)
                .map(|i| {
                    z[i * d..(i + 1) * d]
                        .iter()
                        .zip(&goal)
                        .map(|(a, g)| (a - g).powi(2))
                        .sum()
                })
                .collect()
        };
        let plain = cost_of(&mut p, &blocks);
        for (a, b) in costs.iter().zip(&plain) {
            assert!(
                (a - b).abs() <= 1e-4 * b.abs().max(1.0),
                "{:?}: cost {a} vs {b}",
                c.names()
            );
        }
        let h = 1e-2f32;
        for k in [0, bd + 1, 3 * bd + 2, batch * nblocks * bd - 1] {
            let (mut up, mut down) = (blocks.clone(), blocks.clone());
            up[k] += h;
            down[k] -= h;
            let i = k / (nblocks * bd);
            let fd = (cost_of(&mut p, &up)[i] - cost_of(&mut p, &down)[i]) / (2.0 * h);
            let tol = 2e-2 * fd.abs().max(grads[k].abs()).max(1e-2);
            assert!(
                (fd - grads[k]).abs() <= tol,
                "{:?} value {k}: gradient {} vs finite difference {fd}",
                c.names(),
                grads[k]
            );
        }
    }
}

/// Precise BatchNorm: calibrated on one batch, the evaluation-mode encoder reproduces the
/// training-mode one on that batch (running statistics = that batch's); calibrated on two,
/// the statistics are the two batches' plain mean, not an exponential average; the weights
/// stay as they were.
#[test]
fn calibration_makes_evaluation_mode_match_training_mode() {
    let train_dev = Device::flex().autodiff();
    let c = micro(ModelKind::FastLewm, Variant::Full);
    train_dev.seed(21);
    let model = WorldModel::new(&c, &train_dev).unwrap();
    let s = c.encoder.image_size;
    let (frames, blocks) = clips(&c, 4, 5, &train_dev);
    let rows = frames.clone().reshape([4 * c.clip_frames(), s, s, 3]);
    let train_mode = model.encode(rows.clone()).unwrap();
    let before = model.valid().encode(rows.clone().inner()).unwrap();
    let gap = |a: Tensor<2>, b: Tensor<2>| (a - b).abs().max().into_scalar::<f32>();
    let fresh_gap = gap(train_mode.clone().inner(), before);
    assert!(fresh_gap > 1e-2, "initial statistics already match: {fresh_gap}");
    let weights = model.projector.fc1.weight.val().inner();
    let model = model.calibrate_batch_norm([(frames.clone(), blocks.clone())]).unwrap();
    let after = model.valid().encode(rows.clone().inner()).unwrap();
    assert!(gap(train_mode.inner(), after) < 1e-4);
    assert_eq!(gap(model.projector.fc1.weight.val().inner(), weights), 0.0);
    // Two batches: the mean of each one's statistics.
    let (f2, b2) = clips(&c, 4, 6, &train_dev);
    let one = |f: &Tensor<5, Int>, b: &Tensor<3>| {
        let m = model
            .clone()
            .calibrate_batch_norm([(f.clone(), b.clone())])
            .unwrap()
            .valid();
        m.projector.norm.running_mean.value()
    };
    let (m1, m2) = (one(&frames, &blocks), one(&f2, &b2));
    let both = model
        .calibrate_batch_norm([(frames, blocks), (f2, b2)])
        .unwrap()
        .valid();
    let mean = (m1 + m2) / 2.0;
    let d = (both.projector.norm.running_mean.value() - mean)
        .abs()
        .max()
        .into_scalar::<f32>();
    assert!(d < 1e-5, "{d}");
    // Evaluation-device models are refused: they have no training-mode forward.
    let dev = Device::flex();
    let (f, b) = clips(&c, 2, 7, &dev);
    let e = both.calibrate_batch_norm([(f, b)]).unwrap_err().to_string();
    assert!(e.contains("autodiff"), "{e}");
}
