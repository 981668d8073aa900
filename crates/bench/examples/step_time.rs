//! Time one training step (forward + backward + AdamW) of a preset on the CPU.
//!
//! `cargo run --release -p fastlewm-bench --example step_time -- <preset> <lewm|fast-lewm> <batch> [steps]`
//! (steps = 0: print the parameter counts only)

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map(String::as_str).unwrap_or("tiny");
    let kind: ModelKind = args.get(2).map(String::as_str).unwrap_or("fast-lewm").parse()?;
    let batch: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(128);
    let steps: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(3);
    let config = ModelConfig::preset(preset, kind, 2)?;
    let device = Device::flex().autodiff();
    device.seed(0);
    let mut model = WorldModel::new(&config, &device)?;
    println!(
        "{preset} {kind:?} A=2 B={batch}: parameters\n{}",
        model.parameter_counts()
    );
    if steps == 0 {
        return Ok(());
    }

    let (t, s) = (config.clip_frames(), config.encoder.image_size);
    let bytes: Vec<u8> = (0..batch * t * s * s * 3).map(|i| (i * 37 % 251) as u8).collect();
    let frames = Tensor::<5, Int>::from_data(TensorData::new(bytes, [batch, t, s, s, 3]), &device);
    let blocks = Tensor::<3>::random(
        [batch, t, config.action_block_dim()],
        Distribution::Normal(0.0, 1.0),
        &device,
    );
    let mut opt = AdamWConfig::new().with_weight_decay(1e-3).init();
    let mut times = Vec::new();
    for step in 0..steps + 1 {
        let start = Instant::now();
        let loss = model.loss(frames.clone(), blocks.clone())?;
        let grads = GradientsParams::from_grads(loss.total.backward(), &model);
        model = opt.step(5e-5, model, grads);
        let total = loss.total.into_scalar::<f32>();
        let elapsed = start.elapsed().as_secs_f64();
        println!("step {step}: {elapsed:.3} s (loss {total:.4})");
        if step > 0 {
            times.push(elapsed);
        }
    }
    println!(
        "median step (excluding the first): {:.3} s",
        fastlewm_bench::stats::median(times)
    );
    Ok(())
}
