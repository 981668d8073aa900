//! Cube measurements: step + render and physics-only rates (one core, median of 5 runs), the
//! oracle's pick-and-place rate, and the do-nothing share on the protocol pairs of a
//! dataset collected through `fastlewm-data`.
//!
//! `cargo run --release -p fastlewm-bench --example cube_throughput [steps] [episodes]`

use std::time::Instant;

use fastlewm_data::{CollectConfig, Dataset, collect, noop_share};
use fastlewm_env::cube::{Cube, CubeOracle};
use fastlewm_env::{Env, Policy, RgbImage, make_env};

use fastlewm_bench::stats::median;

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(400);
    let episodes: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(200);

    // Oracle actions, pre-drawn so only the env is timed.
    let mut env = Cube::new();
    env.reset(0);
    let mut oracle = CubeOracle::new(0);
    oracle.begin_episode(&env, 0);
    let actions: Vec<Vec<f32>> = (0..steps)
        .map(|_| {
            let a = oracle.act(&env);
            env.step(&a).expect("step");
            a
        })
        .collect();
    let physics = median(
        (0..5)
            .map(|_| {
                env.reset(0);
                let t = Instant::now();
                for a in &actions {
                    env.step(a).expect("step");
                }
                steps as f64 / t.elapsed().as_secs_f64()
            })
            .collect::<Vec<f64>>(),
    );
    println!(
        "physics only: {physics:.0} env steps/s ({:.0} physics steps/s)",
        physics * 25.0
    );
    for size in [64usize, 224] {
        let mut img = RgbImage::new(size, size);
        let rate = median(
            (0..5)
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
                .collect::<Vec<f64>>(),
        );
        println!("step + render {size:>3} px: {rate:.0} /s");
    }

    // Oracle: episodes of 200 steps; a pick-and-place counts when the first target (the
    // episode's goal) is reached, the cube released and the hand risen above it.
    let (mut first, mut placements) = (0usize, 0usize);
    let mut steps_to_first = Vec::new();
    for ep in 0..episodes {
        let mut env = Cube::new();
        env.reset(1000 + ep);
        let mut oracle = CubeOracle::new(ep);
        oracle.begin_episode(&env, 1000 + ep);
        for t in 0..env.max_episode_steps() {
            let a = oracle.act(&env);
            env.step(&a).expect("step");
            if oracle.placements == 1 && steps_to_first.len() == first {
                steps_to_first.push(t + 1);
            }
        }
        first = steps_to_first.len();
        placements += oracle.placements;
    }
    println!(
        "oracle: {first}/{episodes} episodes completed a pick-and-place ({:.1}%), {:.2} placements per 200-step episode, median {} steps to the first",
        100.0 * first as f64 / episodes as f64,
        placements as f64 / episodes as f64,
        median(steps_to_first.iter().map(|&s| s as f64)),
    );

    // Do-nothing share on the protocol pairs of a collected dataset.
    let dir = std::env::temp_dir().join(format!("cube-noop-{}", std::process::id()));
    let cfg = CollectConfig {
        env: "cube".into(),
        policy: "oracle".into(),
        episodes: episodes as usize,
        image_size: 64,
        seed: 0,
        max_steps: None,
        full_length: false,
        out: dir.clone(),
        overwrite: true,
    };
    let t = Instant::now();
    collect(&cfg, |_, _| {}).expect("collect");
    let ds = Dataset::open(&dir).expect("dataset");
    println!(
        "collected: {} rows in {} episodes ({:.1} rows per episode; 201 = the full 200 steps, fewer = stopped at the reset goal)",
        ds.len(),
        ds.episodes(),
        ds.len() as f64 / ds.episodes() as f64
    );
    let probe = make_env("cube").expect("cube");
    let (solved, total) = noop_share(&ds, |s, g| probe.is_success(s, g));
    println!(
        "do-nothing share (offset 25, {episodes} oracle episodes, collected in {:.1} s): {solved}/{total} = {:.1}%",
        t.elapsed().as_secs_f64(),
        100.0 * solved as f64 / total as f64
    );
    let _ = std::fs::remove_dir_all(&dir);
}
