//! Our simulators against the originals: episodes played here (states and actions) are replayed
//! from the same start states in stable-worldmodel's PushT (pymunk) and Two-Room and in
//! dm_control's Reacher (MuJoCo) by `scripts/replay_reference.py`, and the state trajectories
//! must agree within the bounds below (docs/envs-pusht-reacher.md, docs/envs-two-room.md).
//!
//! Needs the project's Python (`bash scripts/python-env`); skipped with a notice without it,
//! a failure under CI.

use std::path::Path;

use fastlewm_env::pusht::PushT;
use fastlewm_env::reacher::Reacher;
use fastlewm_env::reacher::dynamics::WRIST_LIMIT;
use fastlewm_env::two_room::TwoRoom;
use fastlewm_env::{Env, make_policy};
use serde_json::{Value, json};

/// One episode as played here: start, goal, actions and every state after reset and each step.
struct Played {
    start: Vec<f32>,
    goal: Vec<f32>,
    actions: Vec<Vec<f32>>,
    states: Vec<Vec<f64>>,
}

/// Plays `episodes` episodes of `steps` steps with `policy`, from reset seeds 1000, 1001, ...
/// `state` reads the env's state in f64 (the f32 `Env::state` would round the comparison).
fn play<E: Env>(mut env: E, policy: &str, episodes: u64, steps: usize, state: fn(&E) -> Vec<f64>) -> Vec<Played> {
    let mut pol = make_policy(env.name(), policy, 7).unwrap();
    (0..episodes)
        .map(|e| {
            env.reset(1000 + e);
            // Started again from the f32 form that the original receives, as it starts.
            let (start, goal) = (env.state(), env.goal_state());
            env.reset_to(&start, &goal).unwrap();
            pol.begin_episode(&env, 1000 + e);
            let mut states = vec![state(&env)];
            let mut actions = Vec::new();
            for _ in 0..steps {
                let a = pol.act(&env);
                env.step(&a).unwrap();
                states.push(state(&env));
                actions.push(a);
            }
            Played {
                start,
                goal,
                actions,
                states,
            }
        })
        .collect()
}

/// The original's states for the same episodes, or None where the reference Python is missing.
fn replay(env_name: &str, played: &[Played], check: &str, what: &str) -> Option<Vec<Vec<Vec<f64>>>> {
    let py = fastlewm_testkit::reference_python(check, what)?;
    let job = json!({
        "env": env_name,
        "episodes": played.iter().map(|p| json!({"start": p.start, "goal": p.goal, "actions": p.actions})).collect::<Vec<_>>(),
    });
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/replay_reference.py");
    let out = fastlewm_testkit::run_python(&py, &script, &[], job.to_string().as_bytes());
    let v: Value = serde_json::from_str(&out).unwrap();
    eprintln!("{env_name}: replayed in {}", v["versions"]);
    Some(serde_json::from_value(v["states"].clone()).unwrap())
}

/// Per state component, the largest |ours - original| over all episodes and steps up to `steps`.
fn worst(played: &[Played], theirs: &[Vec<Vec<f64>>], steps: usize, diff: fn(usize, f64, f64) -> f64) -> Vec<f64> {
    let dim = played[0].states[0].len();
    let mut w = vec![0.0f64; dim];
    for (p, t) in played.iter().zip(theirs) {
        for (a, b) in p.states.iter().zip(t).take(steps + 1) {
            for i in 0..dim {
                w[i] = w[i].max(diff(i, a[i], b[i]));
            }
        }
    }
    w
}

/// Prints the worst differences at a few horizons, so the closing numbers come from the test.
fn report(name: &str, played: &[Played], theirs: &[Vec<Vec<f64>>], diff: fn(usize, f64, f64) -> f64) {
    for steps in [1, 5, 10, 25, 50, 100, 200] {
        if steps < played[0].states.len() {
            eprintln!(
                "{name}: worst |ours - original| over {steps} steps: {:?}",
                worst(played, theirs, steps, diff)
            );
        }
    }
}

fn plain(_: usize, a: f64, b: f64) -> f64 {
    (a - b).abs()
}

#[test]
fn pusht_replays_in_stable_worldmodel() {
    let played = play(PushT::new(), "expert", 10, 50, |e| e.state_f64().to_vec());
    let Some(theirs) = replay(
        "pusht",
        &played,
        "import stable_worldmodel.envs.pusht.env",
        "stable-worldmodel + pymunk",
    ) else {
        return;
    };
    // Component 4 is the block angle mod 2pi: compare on the circle.
    let diff = |i: usize, a: f64, b: f64| {
        let d = (a - b).abs();
        if i == 4 { d.min(std::f64::consts::TAU - d) } else { d }
    };
    report("pusht", &played, &theirs, diff);
    // Measured (stable-worldmodel 0.1.1, pymunk 7.4.0): the agent to 1e-13 px; the block to
    // 2.3e-6 px and 7e-9 rad over 25 steps; over 50 steps one of the ten episodes meets a
    // moment with several simultaneous contacts, whose solve order Chipmunk's spatial index
    // sets, and then differs by 0.13 px and 1.1e-3 rad.
    let w = worst(&played, &theirs, 25, diff);
    assert!(w[0].max(w[1]).max(w[5]).max(w[6]) < 1e-9, "agent: {w:?}");
    assert!(w[2].max(w[3]) < 1e-4 && w[4] < 1e-6, "block over 25 steps: {w:?}");
    let w = worst(&played, &theirs, 50, diff);
    assert!(w[2].max(w[3]) < 1.0 && w[4] < 0.01, "block over 50 steps: {w:?}");
}

#[test]
fn two_room_replays_in_stable_worldmodel() {
    let played = play(TwoRoom::new(), "expert", 10, 100, |e| {
        e.state().iter().map(|&v| v as f64).collect()
    });
    let Some(theirs) = replay(
        "two-room",
        &played,
        "import stable_worldmodel.envs.two_room.env",
        "stable-worldmodel",
    ) else {
        return;
    };
    report("two-room", &played, &theirs, plain);
    // Measured: 2.8e-14 px, the rounding of the original's float32 arithmetic read as f64.
    let w = worst(&played, &theirs, 100, plain);
    assert!(w.iter().all(|&d| d < 1e-4), "{w:?}");
}

#[test]
fn reacher_replays_in_dm_control() {
    let played = play(Reacher::new(), "random", 10, 200, |e| e.state_f64().to_vec());
    let Some(theirs) = replay("reacher", &played, "import dm_control.suite", "dm_control + MuJoCo") else {
        return;
    };
    report("reacher", &played, &theirs, plain);
    // The soft wrist limit must have been exercised: some episode passes +-160 degrees.
    let past = played
        .iter()
        .filter(|p| p.states.iter().any(|s| s[1].abs() > WRIST_LIMIT))
        .count();
    assert!(past > 0, "no episode reached the wrist limit");
    eprintln!("reacher: {past} of {} episodes pass the wrist limit", played.len());
    // Measured (dm_control 1.0.53, MuJoCo 4.1.0): 3.3e-13 over 200 steps, limit included.
    let w = worst(&played, &theirs, 200, plain);
    assert!(w.iter().all(|&d| d < 1e-9), "{w:?}");
}
