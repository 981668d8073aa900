//! The MuJoCo Cube as an `Env` (feature `mujoco`, docs/mujoco.md): its reset distribution,
//! state round trip and exact continuation, success test, frames and oracle. Needs the exported
//! scenes (`bash scripts/mujoco-scenes`); skipped with a notice without them, a failure under CI.
#![cfg(feature = "mujoco")]

use fastlewm_env::mujoco::cube::{CUBE_POS, CubeMj, OBJECT_BOX, PROPRIO, STATE_DIM, TARGET};
use fastlewm_env::mujoco::cube_oracle::CubeMjOracle;
use fastlewm_env::{Env, Policy, RgbImage};

fn env() -> Option<CubeMj> {
    match CubeMj::new() {
        Ok(env) => Some(env),
        Err(e) if fastlewm_testkit::in_ci() => panic!("{e}"),
        Err(e) => {
            eprintln!("skipped: {e}");
            None
        }
    }
}

#[test]
fn reset_places_cube_target_and_effector_as_the_original() {
    let Some(mut env) = env() else { return };
    for seed in 0..6 {
        env.reset(seed);
        let s = env.state();
        assert_eq!(s.len(), STATE_DIM);
        let inside = |v: f32, i: usize| (OBJECT_BOX[0][i] as f32..=OBJECT_BOX[1][i] as f32).contains(&v);
        for base in [CUBE_POS, TARGET] {
            assert!(
                inside(s[base], 0) && inside(s[base + 1], 1),
                "{seed}: {:?}",
                &s[base..base + 3]
            );
            assert!((s[base + 2] - 0.02).abs() < 1e-6);
        }
        // The IK put the pinch point at the effector start (0.425, 0, 0.275).
        let eff = &s[PROPRIO..PROPRIO + 3];
        for (got, want) in eff.iter().zip([0.425f32, 0.0, 0.275]) {
            assert!((got - want).abs() < 1e-3, "{seed}: effector {eff:?}");
        }
        // Open gripper, no contact, and the start is not already solved by the goal's cube
        // unless they happen to lie within 4 cm.
        assert!(s[PROPRIO + 4] < 0.05 && s[PROPRIO + 5] == 0.0, "{:?}", &s[PROPRIO..]);
        let g = env.goal_state();
        assert_eq!(&g[CUBE_POS..CUBE_POS + 3], &s[TARGET..TARGET + 3]);
    }
    // Seeds differ; the same seed repeats.
    env.reset(1);
    let a = env.state();
    env.reset(2);
    assert_ne!(a, env.state());
    env.reset(1);
    assert_eq!(a, env.state());
}

#[test]
fn a_restored_state_continues_exactly_and_bad_input_is_refused() {
    let Some(mut env) = env() else { return };
    env.reset(3);
    let mut policy = CubeMjOracle::new(1);
    policy.begin_episode(&env, 3);
    for _ in 0..10 {
        let a = policy.act(&env);
        env.step(&a).unwrap();
    }
    let (saved, goal) = (env.state(), env.goal_state());
    let actions: Vec<Vec<f32>> = (0..8).map(|i| vec![0.3, -0.2, 0.1 * i as f32, 0.5, 1.0]).collect();
    let run = |env: &mut CubeMj| -> Vec<Vec<f32>> {
        actions
            .iter()
            .map(|a| {
                env.step(a).unwrap();
                env.state()
            })
            .collect()
    };
    env.set_state(&saved).unwrap();
    let first = run(&mut env);
    let mut other = CubeMj::new().unwrap();
    other.reset_to(&saved, &goal).unwrap();
    assert_eq!(first, run(&mut other), "a restored state must continue identically");
    assert!(env.set_state(&saved[..10]).is_err());
    let mut nan = saved.clone();
    nan[3] = f32::NAN;
    assert!(env.set_state(&nan).unwrap_err().to_string().contains("non-finite"));
    assert!(env.step(&[0.0; 4]).is_err());
}

#[test]
fn success_is_the_cube_within_4_cm_of_the_goal() {
    let Some(env) = env() else { return };
    let mut s = vec![0.0f32; STATE_DIM];
    let mut g = s.clone();
    g[CUBE_POS] = 0.4;
    s[CUBE_POS] = 0.4 + 0.0399;
    assert!(env.is_success(&s, &g));
    s[CUBE_POS] = 0.4 + 0.0401;
    assert!(!env.is_success(&s, &g));
    assert!(!env.is_success(&s[..5], &g));
}

#[test]
fn frames_show_the_red_cube_and_follow_the_state() {
    let Some(mut env) = env() else { return };
    env.reset(4);
    let red = |img: &RgbImage| {
        img.data
            .chunks(3)
            .filter(|p| p[0] as i32 - p[1].max(p[2]) as i32 > 60)
            .count()
    };
    let (a, b) = (env.render(64, 64), env.render(64, 64));
    assert_eq!(a.data, b.data, "frames are deterministic");
    assert!(red(&a) >= 8, "the cube is visible at 64 px ({} red pixels)", red(&a));
    let big = env.render(224, 224);
    assert!(red(&big) > 8 * red(&a), "{} vs {}", red(&big), red(&a));
    // Moving the cube moves its pixels.
    let mut s = env.state();
    s[CUBE_POS + 1] = -s[CUBE_POS + 1];
    s[CUBE_POS] = 0.55 + 0.3 - s[CUBE_POS];
    env.set_state(&s).unwrap();
    assert_ne!(env.render(64, 64).data, a.data);
}

#[test]
fn the_oracle_places_the_cube_in_most_episodes() {
    let Some(mut env) = env() else { return };
    let mut placed = 0;
    for e in 0..6 {
        env.reset(100 + e);
        let mut policy = CubeMjOracle::new(e);
        policy.begin_episode(&env, 100 + e);
        for _ in 0..200 {
            let a = policy.act(&env);
            if env.step(&a).unwrap().success {
                placed += 1;
                break;
            }
        }
    }
    eprintln!("cube (MuJoCo): the oracle placed the cube at the goal in {placed} of 6 episodes");
    assert!(placed >= 4, "{placed} of 6");
}
