//! The dynamics of CEM iterations alone (one `predict` of 300 candidates x H = 5 per iteration)
//! at a preset, on randomised weights: wall-clock GFLOP/s and GFLOP per CPU-second of this
//! process. On a machine shared with other work the second is the steadier figure (the CPU time
//! only counts while our threads run); times the thread count it estimates the idle throughput.
//!
//! `cargo run --release -p fastlewm-bench --example predict_time -- [preset] [iterations] [kinds] [f32,bf16] [all|terminal]`
//!
//! `terminal` times what the planner's cost asks for (the last latent only; Fast-LeWM then runs
//! its predictor on the last prefix alone), `all` (default) every latent.

use std::time::Instant;

use burn::prelude::*;
use fastlewm_engine::{Engine, Precision, dynamics_flops, plan_dynamics_flops, randomise};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};

/// User + system CPU seconds of this process so far (Linux; 0 elsewhere).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')').map_or(0, |i| i + 2)..];
    let f: Vec<f64> = rest.split(' ').map(|v| v.parse().unwrap_or(0.0)).collect();
    (f[11] + f[12]) / 100.0
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map_or("paper", String::as_str);
    let iterations: usize = args.get(1).map_or(Ok(30), |s| s.parse())?;
    let kinds = args.get(2).map_or("fast-lewm,lewm", String::as_str);
    let precisions = args.get(3).map_or("f32", String::as_str);
    let terminal = args.get(4).is_some_and(|s| s == "terminal");
    let (candidates, horizon, a) = (300, 5, 2);
    let threads = rayon::current_num_threads();
    for kind in kinds.split(',') {
        let kind: ModelKind = kind.parse()?;
        let config = ModelConfig::preset(preset, kind, a)?;
        let device = Device::flex();
        device.seed(0);
        let model = randomise(WorldModel::new(&config, &device)?, 0.05);
        for precision in precisions.split(',') {
            let p = if precision == "bf16" {
                Precision::Bf16
            } else {
                Precision::F32
            };
            let engine = Engine::from_model(&model)?.with_precision(p)?;
            let d = config.latent_dim;
            let pb = engine.planner_block_dim();
            let z: Vec<f32> = (0..d).map(|i| ((i * 37) % 17) as f32 / 17.0 - 0.5).collect();
            let blocks: Vec<f32> = (0..candidates * horizon * pb)
                .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
                .collect();
            let last = [horizon - 1];
            let outputs = terminal.then_some(&last[..]);
            engine.predict_outputs(&z, &blocks, candidates, horizon, outputs)?;
            let (t0, c0) = (Instant::now(), cpu_seconds());
            for _ in 0..iterations {
                std::hint::black_box(engine.predict_outputs(&z, &blocks, candidates, horizon, outputs)?);
            }
            let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_seconds() - c0);
            let flops = if terminal {
                plan_dynamics_flops(&config, candidates, horizon)
            } else {
                dynamics_flops(&config, candidates, horizon)
            };
            let flop = flops.executed * iterations as f64;
            println!(
                "{kind:?} {preset} {precision}: {iterations} iterations in {wall:.3} s wall ({:.1} GFLOP/s), {cpu:.2} CPU-s \
             ({:.1} GFLOP per CPU-s, x {threads} threads = {:.1})",
                flop / wall / 1e9,
                flop / cpu / 1e9,
                flop / cpu / 1e9 * threads as f64
            );
        }
    }
    Ok(())
}
