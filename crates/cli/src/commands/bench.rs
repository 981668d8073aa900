use std::time::Instant;

use fastlewm_env::{RgbImage, make_env, make_policy};

#[derive(clap::Subcommand)]
pub enum Command {
    /// Env step + render throughput (one core), median over repeats.
    Env {
        #[arg(long, default_value = "two-room")]
        env: String,
        /// Image sizes to render at.
        #[arg(long, value_delimiter = ',', default_value = "64,224")]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 20000)]
        steps: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Env {
            env,
            image_size,
            steps,
            repeats,
        } => bench_env(&env, &image_size, steps, repeats),
    }
}

fn bench_env(name: &str, sizes: &[usize], steps: usize, repeats: usize) -> anyhow::Result<()> {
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
        rates.sort_by(|a, b| a.total_cmp(b));
        println!(
            "| {name} | {s} | {:.0} | {:.0} | {:.0} |",
            rates[rates.len() / 2],
            rates[0],
            rates[rates.len() - 1]
        );
    }
    Ok(())
}
