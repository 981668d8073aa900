//! Env steps per second of Reacher and Cube on each simulator (closed form / rapier3d stand-in,
//! MuJoCo), without a render and with one at 64 and 224 px after every step, under uniform
//! random actions, on one core; median of 5 runs. stable-worldmodel's own envs on the same
//! machine: `python crates/env/scripts/env_throughput.py` (docs/mujoco.md).
//!
//! `cargo run --release -p fastlewm-env --features mujoco --example mujoco_throughput [steps]`

use std::time::Instant;

use fastlewm_env::{Env, Policy, RandomPolicy, RgbImage, Simulator, make_env_on};

fn median(mut rates: Vec<f64>) -> f64 {
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// Steps per second of `env` over `steps` pre-drawn random actions, rendering at `size` when given.
fn rate(env: &mut dyn Env, steps: usize, size: Option<usize>) -> f64 {
    let mut policy = RandomPolicy::new(0);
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
    println!("| env | simulator | render | env steps/s |\n|---|---|---|---|");
    for (name, n) in [("reacher", steps), ("cube", steps / 10)] {
        for sim in [Simulator::Native, Simulator::Mujoco] {
            let mut env = make_env_on(name, sim).unwrap_or_else(|e| panic!("{e}"));
            for size in [None, Some(64), Some(224)] {
                let label = size.map_or("none".to_string(), |s| format!("{s} px"));
                let r = rate(env.as_mut(), n, size);
                println!("| {name} | {} | {label} | {r:.0} |", env.simulator());
            }
        }
    }
}
