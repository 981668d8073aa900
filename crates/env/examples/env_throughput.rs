//! Step + render throughput of each registered env, one core, median of 5 runs.
//!
//! `cargo run --release -p fastlewm-env --example env_throughput [steps]`

use std::time::Instant;

use fastlewm_env::{RgbImage, make_env, make_policy, policy_names};

fn main() {
    let steps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(2000);
    println!("env        size  steps/s (step + render, median of 5 x {steps} steps, default policy excluded)");
    for name in ["two-room", "pusht", "reacher", "cube"] {
        for size in [64usize, 224] {
            let mut env = make_env(name).expect("registered env");
            let policy_name = policy_names(name).expect("policies")[0];
            let mut policy = make_policy(name, policy_name, 0).expect("policy");
            // Pre-draw the actions so that only the env is timed.
            env.reset(0);
            policy.begin_episode(env.as_ref(), 0);
            let mut actions = Vec::with_capacity(steps);
            for _ in 0..steps {
                let a = policy.act(env.as_ref());
                env.step(&a).expect("step");
                actions.push(a);
            }
            let mut img = RgbImage::new(size, size);
            let mut rates: Vec<f64> = (0..5)
                .map(|_| {
                    env.reset(0);
                    let t = Instant::now();
                    for a in &actions {
                        env.step(a).expect("step");
                        env.render_into(&mut img);
                    }
                    std::hint::black_box(&img);
                    steps as f64 / t.elapsed().as_secs_f64()
                })
                .collect();
            rates.sort_by(f64::total_cmp);
            println!("{name:<10} {size:>4}  {:>9.0}", rates[2]);
        }
    }
}
