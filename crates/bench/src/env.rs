//! `bench env`: env step + render throughput on one core.

use std::time::Instant;

use fastlewm_env::{RgbImage, make_env, make_policy};

use crate::stats::spread;

pub fn bench_env(name: &str, sizes: &[usize], steps: usize, repeats: usize) -> anyhow::Result<()> {
    let mut env = make_env(name)?;
    let default_policy = fastlewm_env::policy_names(name)?[0];
    let mut policy = make_policy(name, default_policy, 0)?;
    println!("| env | image | steps+renders/s (median of {repeats}) | min | max |");
    println!("|---|---|---|---|---|");
    for &s in sizes {
        let mut img = RgbImage::new(s, s);
        let mut rates = Vec::new();
        for r in 0..repeats.max(1) {
            env.reset(r as u64);
            policy.begin_episode(env.as_ref(), r as u64);
            let t0 = Instant::now();
            for i in 0..steps {
                let a = policy.act(env.as_ref());
                let info = env.step(&a)?;
                env.render_into(&mut img);
                if info.success || i % env.max_episode_steps() == 0 {
                    env.reset((r * steps + i) as u64);
                }
            }
            rates.push(steps as f64 / t0.elapsed().as_secs_f64());
        }
        let r = spread(rates.into_iter());
        println!("| {name} | {s} | {:.0} | {:.0} | {:.0} |", r.median, r.min, r.max);
    }
    Ok(())
}
