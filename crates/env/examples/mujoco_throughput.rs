//! Env steps per second of the two Reachers (closed form, MuJoCo) with and without a render at
//! 64 and 224 px, and of the cube-single scene's physics (one env step = 25 MuJoCo steps), on
//! one core; median of 5 runs. stable-worldmodel's own envs on the same machine:
//! `python crates/env/scripts/env_throughput.py` (docs/mujoco.md).
//!
//! `cargo run --release -p fastlewm-env --features mujoco --example mujoco_throughput [steps]`

use std::time::Instant;

use fastlewm_env::mujoco::reacher::ReacherMj;
use fastlewm_env::reacher::Reacher;
use fastlewm_env::{Env, RgbImage, make_policy};
use mujoco_rs::prelude::MjData;

fn median(mut rates: Vec<f64>) -> f64 {
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// Steps per second of `env` over `steps` pre-drawn random actions, rendering at `size` when given.
fn rate(env: &mut dyn Env, steps: usize, size: Option<usize>) -> f64 {
    let mut policy = make_policy("reacher", "random", 0).expect("policy");
    env.reset(0);
    policy.begin_episode(env, 0);
    let actions: Vec<Vec<f32>> = (0..steps).map(|_| policy.act(env)).collect();
    let mut img = RgbImage::new(size.unwrap_or(1), size.unwrap_or(1));
    median(
        (0..5)
            .map(|_| {
                env.reset(0);
                let t = Instant::now();
                for a in &actions {
                    env.step(a).expect("step");
                    if size.is_some() {
                        env.render_into(&mut img);
                    }
                }
                std::hint::black_box(&img);
                steps as f64 / t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn main() {
    let steps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(2000);
    println!("env                     render  steps/s (median of 5 x {steps} steps)");
    let mut mj = ReacherMj::new().unwrap_or_else(|e| panic!("{e}"));
    let mut closed = Reacher::new();
    for size in [None, Some(64), Some(224)] {
        let label = size.map_or("none".to_string(), |s| format!("{s} px"));
        println!(
            "reacher (closed form)   {label:>6}  {:>9.0}",
            rate(&mut closed, steps, size)
        );
        println!(
            "reacher (MuJoCo)        {label:>6}  {:>9.0}",
            rate(&mut mj, steps, size)
        );
    }
    // The cube scene's physics alone: the original's 25 physics steps per env step, controls held.
    let dir = fastlewm_env::mujoco::scenes_dir();
    let model = fastlewm_env::mujoco::load_scene(&dir, "cube-single").unwrap_or_else(|e| panic!("{e}"));
    let cube_steps = steps / 10;
    let r = median(
        (0..5)
            .map(|_| {
                let mut data = MjData::new(&model);
                data.forward();
                let t = Instant::now();
                for _ in 0..cube_steps * 25 {
                    data.step();
                }
                cube_steps as f64 / t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    println!("cube-single physics       none  {r:>9.0}");
}
