//! Block motion and do-nothing shares of Push-T data, per data policy, measured on the
//! episodes `collect` would write (same per-episode seeds are not needed: any seeds do).
//!
//! For every 25-step window (t, t + 25) of every episode: does the block move more than
//! 20 px or turn more than pi/9, and does the start already pass the success test against
//! the end (the do-nothing policy would succeed)? Also the policy's own success rate
//! against the episode goal. For Reacher (random data) the do-nothing share as well.
//!
//! `cargo run --release -p fastlewm-env --example pusht_windows [episodes]`

use std::f64::consts::PI;

use fastlewm_env::pusht::{angle_distance, pusht_success};
use fastlewm_env::{make_env, make_policy};

fn main() {
    let episodes: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    for policy in ["expert", "weak"] {
        let (mut moved, mut noop, mut windows, mut successes, mut frames) = (0usize, 0usize, 0usize, 0usize, 0usize);
        for ep in 0..episodes {
            let mut env = make_env("pusht").expect("pusht");
            let mut pol = make_policy("pusht", policy, ep).expect("policy");
            env.reset(10_000 + ep);
            pol.begin_episode(env.as_ref(), ep);
            let mut states: Vec<Vec<f64>> = vec![to64(&env.state())];
            for _ in 0..env.max_episode_steps() {
                let a = pol.act(env.as_ref());
                let done = env.step(&a).expect("step").success;
                states.push(to64(&env.state()));
                if done {
                    successes += 1;
                    break;
                }
            }
            frames += states.len();
            for t in 0..states.len().saturating_sub(25) {
                let (a, b) = (&states[t], &states[t + 25]);
                let d = ((a[2] - b[2]).powi(2) + (a[3] - b[3]).powi(2)).sqrt();
                moved += (d > 20.0 || angle_distance(a[4], b[4]) > PI / 9.0) as usize;
                noop += pusht_success(a, b) as usize;
                windows += 1;
            }
        }
        println!(
            "pusht/{policy}: {episodes} episodes, {frames} frames (mean length {:.1}), own success {:.3}, \
             {windows} windows: block moved {:.3}, do-nothing {:.3}",
            frames as f64 / episodes as f64,
            successes as f64 / episodes as f64,
            moved as f64 / windows as f64,
            noop as f64 / windows as f64
        );
    }
    let (mut noop, mut windows, mut ended_early) = (0usize, 0usize, 0usize);
    for ep in 0..episodes {
        let mut env = make_env("reacher").expect("reacher");
        let mut pol = make_policy("reacher", "random", ep).expect("policy");
        env.reset(10_000 + ep);
        pol.begin_episode(env.as_ref(), ep);
        let mut states = vec![env.state()];
        for _ in 0..env.max_episode_steps() {
            let a = pol.act(env.as_ref());
            let done = env.step(&a).expect("step").success;
            states.push(env.state());
            if done {
                ended_early += 1;
                break;
            }
        }
        for t in 0..states.len().saturating_sub(25) {
            noop += env.is_success(&states[t], &states[t + 25]) as usize;
            windows += 1;
        }
    }
    println!(
        "reacher/random: {episodes} episodes ({ended_early} ended early at success), {windows} windows: do-nothing {:.3}",
        noop as f64 / windows as f64
    );
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}
