//! Draws one of each figure from made-up data into a folder, to look at the style:
//! `cargo run --release -p fastlewm-analysis --example figures -- DIR` writes `openloop.{png,svg}`,
//! `tradeoff.png`, `loss.png`, `learning.png` and `episode.gif` (a Two-Room expert episode).

use std::path::PathBuf;

use fastlewm_analysis::tradeoff::{Point, Series, write_tradeoff};
use fastlewm_analysis::{
    Curve, EpisodeVideo, LearningPoint, LearningSeries, Reference, fit_line, write_chart, write_learning_curve,
    write_loss_curve,
};

/// A deterministic wobble in [-1, 1].
fn wobble(k: usize) -> f64 {
    ((k as f64 * 12.9898).sin() * 43758.5453).fract() * 2.0 - 1.0
}

/// The Wilson 95% interval of `k` successes in `n`.
fn wilson(k: usize, n: usize) -> (f64, f64) {
    let (p, n, z) = (k as f64 / n as f64, n as f64, 1.96f64);
    let c = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    ((c - h).max(0.0), (c + h).min(1.0))
}

fn main() -> Result<(), String> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fig-examples".into()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;

    let curve = |label: &str, rate: f64, jump: f64| {
        let t: Vec<usize> = (1..=10).map(|k| 5 * k).collect();
        let mean: Vec<f64> = t
            .iter()
            .map(|&t| 0.02 + rate * t as f64 + if t > 25 { jump } else { 0.0 })
            .collect();
        let std = mean.iter().map(|m| 0.3 * m).collect();
        let x: Vec<f64> = t.iter().map(|t| *t as f64).collect();
        Curve {
            label: label.into(),
            fit: fit_line(&x, &mean),
            t,
            mean,
            std,
            starts: 256,
        }
    };
    let curves = [curve("lewm", 0.004, 0.0), curve("fast-lewm", 0.0025, 0.01)];
    write_chart(
        &dir.join("openloop"),
        &curves,
        "open-loop latent error, two-room (synthetic data)",
    )?;

    let planner = |label: &str, pts: &[(f64, usize)]| Series {
        label: label.into(),
        points: pts
            .iter()
            .map(|&(seconds, k)| {
                let (low, high) = wilson(k, 50);
                Point {
                    seconds,
                    success: k as f64 / 50.0,
                    low,
                    high,
                }
            })
            .collect(),
    };
    let series = [
        planner("cem", &[(0.08, 20), (0.3, 33), (1.1, 41)]),
        planner("icem", &[(0.05, 24), (0.2, 37), (0.8, 44)]),
        planner("mppi", &[(0.07, 15), (0.25, 27)]),
        planner("grad", &[(0.4, 12)]),
    ];
    write_tradeoff(
        &dir.join("tradeoff.png"),
        &series,
        "two-room fast-lewm: success vs time per plan (synthetic data)",
    )?;

    let mut csv = String::from("step,epoch,split,loss,pred_loss,sigreg,lr,grad_norm,samples_per_s\n");
    for step in (10..=3000).step_by(10) {
        let pred = 0.3 * (-(step as f64) / 600.0).exp() + 0.004 * (1.0 + 0.4 * wobble(step));
        let sig = 0.9 * (-(step as f64) / 300.0).exp() + 0.05 * (1.0 + 0.3 * wobble(step + 7));
        csv += &format!(
            "{step},{},train,{},{pred},{sig},1e-3,1.0,500.0\n",
            step / 500,
            pred + 0.09 * sig
        );
        if step % 500 == 0 {
            let (vp, vs) = (pred * 1.15, sig * 1.05);
            csv += &format!("{step},{},val,{},{vp},{vs},,,\n", step / 500, vp + 0.09 * vs);
        }
    }
    write_loss_curve(
        &dir.join("loss.png"),
        &csv,
        "two-room fast-lewm full, tiny preset (synthetic data)",
    )?;

    let model = |label: &str, ks: &[usize]| LearningSeries {
        label: label.into(),
        points: ks
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let (low, high) = wilson(k, 50);
                LearningPoint {
                    step: 500 * (1 << i),
                    success: k as f64 / 50.0,
                    low,
                    high,
                    val_loss: Some(0.2 / (1.0 + i as f64) + 0.01 * (1.0 + k as f64 / 50.0)),
                }
            })
            .collect(),
    };
    write_learning_curve(
        &dir.join("learning.png"),
        "two-room: success vs training (synthetic data)",
        &[
            model("lewm", &[8, 15, 27, 36, 41]),
            model("fast-lewm", &[10, 21, 33, 42, 46]),
        ],
        &[
            Reference {
                label: "do nothing".into(),
                success: 0.06,
            },
            Reference {
                label: "random actions".into(),
                success: 0.14,
            },
        ],
    )?;

    let size = 64;
    let mut env = fastlewm_env::make_env("two-room").map_err(|e| e.to_string())?;
    let mut policy = fastlewm_env::make_policy("two-room", "expert", 3).map_err(|e| e.to_string())?;
    env.reset(3);
    policy.begin_episode(env.as_ref(), 3);
    let start = env.state();
    env.set_state(&env.goal_state()).map_err(|e| e.to_string())?;
    let goal = env.render(size, size).data;
    env.set_state(&start).map_err(|e| e.to_string())?;
    let mut video = EpisodeVideo::new(size, &goal)?.with_title("two-room, expert policy, episode 3");
    let mut success = false;
    for step in 0..=80 {
        if step % 2 == 0 || success {
            video.push(step, &env.render(size, size).data)?;
        }
        if success {
            break;
        }
        let a = policy.act(env.as_ref());
        success = env.step(&a).map_err(|e| e.to_string())?.success;
    }
    video.write(&dir.join("episode.gif"), success)?;
    println!(
        "wrote {}/{{openloop.png,openloop.svg,tradeoff.png,loss.png,learning.png,episode.gif}}",
        dir.display()
    );
    Ok(())
}
