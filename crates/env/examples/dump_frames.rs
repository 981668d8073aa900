//! Writes one frame per env and size as binary PPM files into a folder, for a visual check.
//!
//! `cargo run --release -p fastlewm-env --example dump_frames -- OUT_DIR`

use std::io::Write;

use fastlewm_env::{make_env, make_policy, policy_names};

fn main() -> std::io::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| ".".into());
    for name in ["pusht", "reacher", "cube"] {
        let mut env = make_env(name).expect("env");
        let mut policy = make_policy(name, policy_names(name).expect("policies")[0], 1).expect("policy");
        env.reset(1);
        policy.begin_episode(env.as_ref(), 1);
        for _ in 0..15 {
            let a = policy.act(env.as_ref());
            env.step(&a).expect("step");
        }
        for size in [64usize, 96, 224] {
            let img = env.render(size, size);
            let mut f = std::fs::File::create(format!("{out}/{name}-{size}.ppm"))?;
            write!(f, "P6\n{size} {size}\n255\n")?;
            f.write_all(&img.data)?;
        }
    }
    Ok(())
}
