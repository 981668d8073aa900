//! The fused encoder alone: one frame per call (what a plan encodes), median wall time over
//! repeats at a preset, on randomised weights, with the FLOPs of the ViT + projector.
//!
//! `cargo run --release -p fastlewm-bench --example encode_time -- [preset] [repeats] [frames]`

use std::time::Instant;

use burn::prelude::*;
use fastlewm_engine::{Engine, randomise};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};

/// Matrix-product FLOPs of encoding one frame (patch embedding, every layer, CLS projector).
fn encoder_flops(c: &ModelConfig) -> f64 {
    let e = &c.encoder;
    let t = (e.image_size / e.patch_size).pow(2) + 1;
    let w = e.width;
    let patch = 2.0 * ((t - 1) * 3 * e.patch_size * e.patch_size * w) as f64;
    let layer = 2.0 * (t * (3 * w * w + w * w + 2 * w * e.mlp_dim)) as f64 + 4.0 * (t * t * w) as f64;
    let projector = 2.0 * (2 * w * c.projector_hidden) as f64;
    patch + e.depth as f64 * layer + projector
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map_or("paper", String::as_str);
    let repeats: usize = args.get(1).map_or(Ok(20), |s| s.parse())?;
    let n: usize = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let config = ModelConfig::preset(preset, ModelKind::FastLewm, 2)?;
    let device = Device::flex();
    device.seed(0);
    let model = randomise(WorldModel::new(&config, &device)?, 0.05);
    let engine = Engine::from_model(&model)?;
    let s = config.encoder.image_size;
    let frames: Vec<u8> = (0..n * s * s * 3).map(|i| (i * 31 % 251) as u8).collect();
    engine.encode(&frames, n)?;
    let times: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t0 = Instant::now();
            std::hint::black_box(engine.encode(&frames, n).expect("encode"));
            t0.elapsed().as_secs_f64()
        })
        .collect();
    let t = fastlewm_bench::stats::spread(times.iter().copied());
    let median = t.median;
    let flop = encoder_flops(&config) * n as f64;
    println!(
        "{preset} encoder, {n} frame(s) per call: median {:.2} ms [{:.2}, {:.2}] over {repeats}, {:.2} GFLOP, {:.1} GFLOP/s",
        1e3 * median,
        1e3 * t.min,
        1e3 * t.max,
        flop / 1e9,
        flop / median / 1e9
    );
    Ok(())
}
