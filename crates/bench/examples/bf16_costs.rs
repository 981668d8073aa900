//! How far bf16 dynamics move the planner's costs and choices from fp32, at a preset, on
//! randomised weights: the terminal costs `||zhat_H - z_goal||^2` of the same 300 candidates
//! under both engines (relative differences, best candidate, rank agreement of the 30 elites),
//! then whole CEM plans from the same seed (first planned action, and both plans scored by the
//! fp32 model).
//!
//! `cargo run --release -p fastlewm-bench --example bf16_costs -- [preset] [plans]`

use burn::prelude::*;
use fastlewm_data::ActionStats;
use fastlewm_engine::{Engine, Precision, randomise};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner};

fn costs(engine: &Engine, z: &[f32], goal: &[f32], blocks: &[f32], n: usize, h: usize) -> Vec<f64> {
    let d = goal.len();
    let out = engine.predict(z, blocks, n, h).expect("shapes");
    let m = out.len() / (n * d);
    (0..n)
        .map(|c| {
            let last = &out[(c * m + m - 1) * d..(c * m + m) * d];
            last.iter().zip(goal).map(|(a, b)| ((a - b) as f64).powi(2)).sum()
        })
        .collect()
}

fn order(v: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|a, b| v[*a].total_cmp(&v[*b]));
    idx
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map_or("paper", String::as_str);
    let plans: u64 = args.get(1).map_or(Ok(3), |s| s.parse())?;
    let (a, n, h, elites) = (2, 300, 5, 30);
    for kind in [ModelKind::FastLewm, ModelKind::Lewm] {
        let config = ModelConfig::preset(preset, kind, a)?;
        let device = Device::flex();
        device.seed(0);
        let model = randomise(WorldModel::new(&config, &device)?, 0.05);
        let mut fp32 = Engine::from_model(&model)?;
        let mut bf16 = Engine::from_model(&model)?.with_precision(Precision::Bf16)?;
        let s = config.encoder.image_size;
        let mut env = fastlewm_env::make_env("two-room")?;
        env.reset(1);
        let frame = env.render(s, s).data;
        env.reset(2);
        let goal = fp32.encode(&env.render(s, s).data, 1)?;
        let z = fp32.encode(&frame, 1)?;
        let pb = fp32.planner_block_dim();
        // Candidates like CEM's first iteration: N(0, 1) blocks.
        let mut st = 0x2545_f491_4f6c_dd1du64;
        let mut normal = || {
            let mut u = || {
                st ^= st << 13;
                st ^= st >> 7;
                st ^= st << 17;
                ((st >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            ((-2.0 * u().ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos()) as f32
        };
        let blocks: Vec<f32> = (0..n * h * pb).map(|_| normal()).collect();
        let (c32, c16) = (
            costs(&fp32, &z, &goal, &blocks, n, h),
            costs(&bf16, &z, &goal, &blocks, n, h),
        );
        let rel: Vec<f64> = c32.iter().zip(&c16).map(|(a, b)| (b - a).abs() / a.abs()).collect();
        let max = rel.iter().copied().fold(0.0, f64::max);
        let mean = rel.iter().sum::<f64>() / n as f64;
        let (o32, o16) = (order(&c32), order(&c16));
        let shared = o32[..elites].iter().filter(|i| o16[..elites].contains(i)).count();
        println!(
            "{kind:?} {preset}: {n} candidates, cost rel diff bf16 vs fp32 mean {mean:.2e} max {max:.2e}; best candidate \
             fp32 #{} bf16 #{} (fp32's best ranks {} under bf16); elites shared {shared}/{elites}",
            o32[0],
            o16[0],
            o16.iter().position(|i| *i == o32[0]).unwrap_or(n) + 1
        );
        let planner = Planner::cem(
            CemConfig::default(),
            0.0,
            config.frameskip,
            ActionStats {
                mean: vec![0.0; a],
                std: vec![1.0; a],
            },
        );
        for seed in 1..=plans {
            let (p32, _) = planner.plan(&mut fp32, &frame, &goal, seed)?;
            let (p16, _) = planner.plan(&mut bf16, &frame, &goal, seed)?;
            let diff = p32[0].iter().zip(&p16[0]).fold(0f32, |m, (x, y)| m.max((x - y).abs()));
            let scale = p32[0].iter().fold(0f32, |m, x| m.max(x.abs()));
            // Both plans scored by the fp32 model (stats are mean 0, std 1: env units = z-scores).
            let flat = |p: &[Vec<f32>]| -> Vec<f32> { p.iter().flatten().copied().collect() };
            let (s32, s16) = (
                costs(&fp32, &z, &goal, &flat(&p32), 1, h)[0],
                costs(&fp32, &z, &goal, &flat(&p16), 1, h)[0],
            );
            println!(
                "  plan seed {seed}: first action fp32 {:?} bf16 {:?}, max |diff| {diff:.3e} (scale {scale:.3}); \
                 fp32 cost of the fp32 plan {s32:.5}, of the bf16 plan {s16:.5} ({:+.2}%)",
                p32[0],
                p16[0],
                100.0 * (s16 - s32) / s32
            );
        }
    }
    Ok(())
}
