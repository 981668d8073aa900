//! Training the decoder on frozen latents: pixel MSE on [0, 1] RGB, AdamW, seeded batches.
//! The world model is not touched; only (latent, frame) pairs go in, so any model's latent
//! space can be visualised the same way.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::net::{ConvDecoder, DecoderConfig};

/// Optimisation settings.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FitConfig {
    pub steps: usize,
    pub batch: usize,
    pub lr: f64,
    pub seed: u64,
    /// Extra loss weight of foreground pixels (those more than 0.1 away from the mean frame
    /// in any channel). Scenes like Two-Room are a few agent pixels on a fixed background; an
    /// unweighted MSE is already near its floor at the mean frame and barely moves.
    pub foreground_weight: f32,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            steps: 600,
            batch: 32,
            lr: 2e-3,
            seed: 0,
            foreground_weight: 20.0,
        }
    }
}

/// Pixel MSEs ([0, 1] scale) after training, with the mean-image baseline beside them so a
/// reader can tell a decoder that learned something from one that paints the average frame.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct FitReport {
    pub steps: usize,
    pub train_pairs: usize,
    pub val_pairs: usize,
    pub train_mse: f64,
    pub val_mse: f64,
    pub val_mse_mean_image: f64,
    pub seconds: f64,
}

/// A trained decoder (on the plain device it trained on) with its report.
pub struct DecoderFit {
    pub decoder: ConvDecoder,
    /// Where `decoder` lives: `decode` builds its inputs there.
    pub device: Device,
    pub config: DecoderConfig,
    pub report: FitReport,
}

/// (latent, frame) pairs: latents [n, d], frames [n, S, S, 3] u8.
pub struct Pairs<'a> {
    pub latents: &'a [f32],
    pub frames: &'a [u8],
}

impl Pairs<'_> {
    fn len(&self, d: usize) -> usize {
        self.latents.len() / d
    }
}

fn images_tensor(frames: &[u8], n: usize, s: usize, device: &Device) -> Tensor<4> {
    let data: Vec<f32> = frames.iter().map(|&v| v as f32 / 255.0).collect();
    Tensor::<4>::from_data(TensorData::new(data, [n, s, s, 3]), device).permute([0, 3, 1, 2])
}

fn latents_tensor(latents: &[f32], n: usize, d: usize, device: &Device) -> Tensor<2> {
    Tensor::<2>::from_data(TensorData::new(latents.to_vec(), [n, d]), device)
}

/// Mean pixel MSE of `decoder` on `pairs`, in chunks to bound memory.
fn mse(decoder: &ConvDecoder, c: &DecoderConfig, pairs: &Pairs, device: &Device) -> f64 {
    let (d, s) = (c.latent_dim, c.image_size);
    let n = pairs.len(d);
    let mut sum = 0.0;
    for start in (0..n).step_by(64) {
        let m = (n - start).min(64);
        let z = latents_tensor(&pairs.latents[start * d..(start + m) * d], m, d, device);
        let x = images_tensor(&pairs.frames[start * s * s * 3..(start + m) * s * s * 3], m, s, device);
        let err = (decoder.forward(z) - x).powi_scalar(2).sum().into_scalar::<f32>();
        sum += err as f64;
    }
    sum / (n * s * s * 3).max(1) as f64
}

/// The mean training frame, [S, S, 3] in [0, 1].
fn mean_image(train: &[u8], pixels: usize) -> Vec<f64> {
    let nt = train.len() / pixels;
    let mut mean = vec![0f64; pixels];
    for f in train.chunks(pixels) {
        for (m, &v) in mean.iter_mut().zip(f) {
            *m += v as f64 / 255.0 / nt as f64;
        }
    }
    mean
}

/// MSE of always answering the mean training image: the bar a useful decoder must clear.
fn mean_image_mse(mean: &[f64], val: &[u8], pixels: usize) -> f64 {
    let nv = val.len() / pixels;
    let mut sum = 0.0;
    for f in val.chunks(pixels) {
        sum += f
            .iter()
            .zip(mean)
            .map(|(&v, m)| (v as f64 / 255.0 - m).powi(2))
            .sum::<f64>();
    }
    sum / (nv * pixels).max(1) as f64
}

/// Per-pixel loss weights [n, S, S]: 1, or 1 + `extra` where the frame differs from the mean
/// frame by more than 0.1 in any channel.
fn foreground_weights(frames: &[u8], mean: &[f64], extra: f32, s: usize) -> Vec<f32> {
    frames
        .chunks(s * s * 3)
        .flat_map(|f| {
            f.chunks(3).zip(mean.chunks(3)).map(move |(px, m)| {
                let far = px.iter().zip(m).any(|(&v, &mu)| (v as f64 / 255.0 - mu).abs() > 0.1);
                if far { 1.0 + extra } else { 1.0 }
            })
        })
        .collect()
}

/// Trains a decoder for `image_size` px frames from `d`-dim latents on `device` (the CPU's
/// `Device::flex()` or a GPU's, docs/gpu.md); `progress(step, loss)` is called after every step.
/// The initial weights come from `device`'s generator seeded with `cfg.seed`.
pub fn fit_decoder(
    config: DecoderConfig,
    train: &Pairs,
    val: &Pairs,
    cfg: &FitConfig,
    device: &Device,
    mut progress: impl FnMut(usize, f32),
) -> DecoderFit {
    let t0 = std::time::Instant::now();
    let (d, s) = (config.latent_dim, config.image_size);
    let pixels = s * s * 3;
    let n = train.len(d);
    assert!(n > 0, "no training pairs");
    let base = device.clone();
    base.seed(cfg.seed);
    let device = base.clone().autodiff();
    let mean = mean_image(train.frames, pixels);
    let mean_f32: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    let mut decoder = ConvDecoder::new(&config, &device).with_mean_image(&mean_f32, &device);
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).init();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let b = cfg.batch.min(n).max(1);
    let mut last = f32::NAN;
    for step in 0..cfg.steps {
        let idx: Vec<usize> = (0..b).map(|_| rng.random_range(0..n)).collect();
        let z: Vec<f32> = idx
            .iter()
            .flat_map(|&i| train.latents[i * d..(i + 1) * d].to_vec())
            .collect();
        let x: Vec<u8> = idx
            .iter()
            .flat_map(|&i| train.frames[i * pixels..(i + 1) * pixels].to_vec())
            .collect();
        let weights = foreground_weights(&x, &mean, cfg.foreground_weight, s);
        let w = Tensor::<4>::from_data(TensorData::new(weights, [b, 1, s, s]), &device);
        let pred = decoder.forward(latents_tensor(&z, b, d, &device));
        let loss = ((pred - images_tensor(&x, b, s, &device)).powi_scalar(2) * w).mean();
        last = loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &decoder);
        // Cosine decay over the run: a short fit still ends on a small step.
        let lr = cfg.lr * 0.5 * (1.0 + (std::f64::consts::PI * step as f64 / cfg.steps as f64).cos());
        decoder = optim.step(lr, decoder, grads);
        progress(step + 1, last);
    }
    let decoder = decoder.valid();
    let report = FitReport {
        steps: cfg.steps,
        train_pairs: n,
        val_pairs: val.len(d),
        train_mse: if cfg.steps > 0 {
            mse(&decoder, &config, train, &base)
        } else {
            last as f64
        },
        val_mse: mse(&decoder, &config, val, &base),
        val_mse_mean_image: mean_image_mse(&mean, val.frames, pixels),
        seconds: t0.elapsed().as_secs_f64(),
    };
    DecoderFit {
        decoder,
        device: base,
        config,
        report,
    }
}

impl DecoderFit {
    /// Decodes latents [n, d] to u8 frames [n, S, S, 3].
    pub fn decode(&self, latents: &[f32]) -> Vec<u8> {
        let (d, s) = (self.config.latent_dim, self.config.image_size);
        let device = &self.device;
        let n = latents.len() / d;
        let mut out = Vec::with_capacity(n * s * s * 3);
        for start in (0..n).step_by(64) {
            let m = (n - start).min(64);
            let y = self
                .decoder
                .forward(latents_tensor(&latents[start * d..(start + m) * d], m, d, device))
                .permute([0, 2, 3, 1]);
            let v: Vec<f32> = y.into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 data");
            out.extend(v.iter().map(|p| (p.clamp(0.0, 1.0) * 255.0).round() as u8));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Images whose content is a function of the latent: a bright square whose position and
    /// colour come from latent dims. A decoder that learns must beat the mean image clearly.
    fn synthetic(n: usize, seed: u64) -> (Vec<f32>, Vec<u8>) {
        let (d, s) = (8, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut z, mut x) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let v: Vec<f32> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (cx, cy) = (((v[0] + 1.0) * 5.0) as usize, ((v[1] + 1.0) * 5.0) as usize);
            let red = ((v[2] + 1.0) * 127.0) as u8;
            for r in 0..s {
                for c in 0..s {
                    let inside = (cx..cx + 6).contains(&c) && (cy..cy + 6).contains(&r);
                    x.extend_from_slice(&if inside { [red, 220, 40] } else { [20, 20, 20] });
                }
            }
            z.extend(v);
        }
        (z, x)
    }

    #[test]
    fn decoder_learns_a_latent_to_image_map() {
        let (zt, xt) = synthetic(512, 1);
        let (zv, xv) = synthetic(128, 2);
        let cfg = FitConfig {
            steps: 250,
            batch: 32,
            lr: 3e-3,
            seed: 0,
            foreground_weight: 0.0,
        };
        let fit = fit_decoder(
            DecoderConfig::new(8, 16).unwrap(),
            &Pairs {
                latents: &zt,
                frames: &xt,
            },
            &Pairs {
                latents: &zv,
                frames: &xv,
            },
            &cfg,
            &Device::flex(),
            |_, _| {},
        );
        let r = fit.report;
        assert!(
            r.val_mse < 0.5 * r.val_mse_mean_image,
            "decoder {:.4} vs mean image {:.4}",
            r.val_mse,
            r.val_mse_mean_image
        );
        let img = fit.decode(&zv[..8]);
        assert_eq!(img.len(), 16 * 16 * 3);
    }
}
