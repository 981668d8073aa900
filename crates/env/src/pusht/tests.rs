use super::render::{AGENT_INNER, BACKGROUND, BLOCK_FILL, LIGHT_GRAY, LIGHT_GREEN, LIGHT_SLATE_GRAY, ROYAL_BLUE};
use super::*;
use crate::Policy;

fn env_at(agent: [f64; 2], block: [f64; 2], angle: f64) -> PushT {
    let mut env = PushT::new();
    env.set_state_f64([agent[0], agent[1], block[0], block[1], angle, 0.0, 0.0]);
    env
}

fn act(env: &mut PushT, a: [f32; 2]) {
    env.step(&a).unwrap();
}

#[test]
fn block_constants_match_swm() {
    // moment_for_poly of the bar about the body origin: (120^2 + 30^2)/12 + 15^2, twice.
    assert_eq!(
        2.0 * ((120.0f64.powi(2) + 30.0f64.powi(2)) / 12.0 + 15.0f64.powi(2)),
        BLOCK_INERTIA
    );
    // Mean of the part centroids, each box's own centre.
    let centre = |[x0, y0, x1, y1]: [f64; 4]| [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
    let (bar, stem) = (centre(BLOCK_PARTS[0]), centre(BLOCK_PARTS[1]));
    assert_eq!(BLOCK_COG, [(bar[0] + stem[0]) / 2.0, (bar[1] + stem[1]) / 2.0]);
}

#[test]
fn pd_rule_from_rest_matches_the_formula() {
    let mut env = env_at([100.0, 450.0], [400.0, 100.0], 0.0);
    act(&mut env, [1.0, -0.5]);
    let (mut p, mut v) = ([100.0f64, 450.0], [0.0f64; 2]);
    let target = [200.0, 400.0];
    for _ in 0..10 {
        for i in 0..2 {
            v[i] += (100.0 * (target[i] - p[i]) - 20.0 * v[i]) * 0.01;
            p[i] += v[i] * 0.01;
        }
    }
    let s = env.state_f64();
    for i in 0..2 {
        assert!(
            (s[i] - p[i]).abs() < 1e-9 && (s[5 + i] - v[i]).abs() < 1e-9,
            "{s:?} vs {p:?} {v:?}"
        );
    }
    // Critically damped from rest: 1 - 2/e of the way in 0.1 s.
    assert!(
        (s[0] - 100.0 - 100.0 * (1.0 - 2.0 / std::f64::consts::E)).abs() < 5.0,
        "{}",
        s[0]
    );
}

#[test]
fn push_moves_the_block_along_the_push_and_it_stops_when_contact_ends() {
    // Bar's top edge at y = 200, centred on x = 256 (the line through the centre of gravity).
    let mut env = env_at([256.0, 160.0], [256.0, 200.0], 0.0);
    for _ in 0..6 {
        act(&mut env, [0.0, 0.4]);
    }
    let s = env.state_f64();
    assert!(s[3] > 230.0, "block pushed down: {s:?}");
    assert!((s[2] - 256.0).abs() < 0.5, "no sideways drift: {s:?}");
    assert!(angle_distance(s[4], 0.0) < 1e-3, "no turn: {s:?}");
    // The agent stays on the block's surface (inelastic, no bounce).
    assert!((s[3] - s[1] - AGENT_RADIUS).abs() < 3.0, "{s:?}");
    // Pull back: once contact is gone the block does not move at all.
    for _ in 0..3 {
        act(&mut env, [0.0, -1.0]);
    }
    let parked = env.state_f64();
    assert!(parked[1] < parked[3] - AGENT_RADIUS - 5.0, "agent left: {parked:?}");
    for _ in 0..5 {
        act(&mut env, [0.0, -0.2]);
    }
    let later = env.state_f64();
    assert_eq!(&parked[2..5], &later[2..5]);
}

#[test]
fn an_off_centre_push_turns_the_block() {
    // Push the bar's top edge near its right end: the block turns (positive = clockwise on screen).
    let mut env = env_at([300.0, 160.0], [256.0, 200.0], 0.0);
    for _ in 0..5 {
        act(&mut env, [0.0, 0.4]);
    }
    let a = wrap_pi(env.state_f64()[4]);
    assert!(a > 0.05, "angle {a}");
}

fn wrap_pi(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

#[test]
fn the_agent_passes_through_walls() {
    let mut env = env_at([30.0, 256.0], [300.0, 300.0], 0.0);
    for _ in 0..5 {
        act(&mut env, [-1.0, 0.0]);
    }
    assert!(env.state_f64()[0] < 0.0, "{:?}", env.state_f64());
}

#[test]
fn the_block_does_not_pass_walls() {
    // Bar's left end 20 px from the left wall; push the block left hard for a while.
    let mut env = env_at([150.0, 180.0], [87.0, 165.0], 0.0);
    for _ in 0..40 {
        act(&mut env, [-0.6, 0.0]);
    }
    let s = env.scene();
    let min_x = BLOCK_PARTS
        .iter()
        .flat_map(|&[x0, y0, x1, y1]| [[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        .map(|c| s.block_to_world(c)[0])
        .fold(f64::INFINITY, f64::min);
    assert!(min_x > WALL_LO, "block corner at x = {min_x}");
    assert!(env.state_f64()[0] < 120.0, "agent was pushing: {:?}", env.state_f64());
}

#[test]
fn success_thresholds_and_the_combined_norm() {
    let g = [200.0, 200.0, 300.0, 300.0, 1.0, 0.0, 0.0];
    let with = |f: &dyn Fn(&mut [f64; 7])| {
        let mut s = g;
        f(&mut s);
        pusht_success(&s, &g)
    };
    assert!(with(&|_| {}));
    assert!(with(&|s| s[0] += 19.99));
    assert!(!with(&|s| s[0] += 20.0));
    assert!(with(&|s| s[3] -= 19.99));
    assert!(!with(&|s| s[3] -= 20.01));
    // The 20-px test is on the 4-vector (agent xy, block xy): 15 and 15 fail together.
    assert!(with(&|s| s[0] += 15.0));
    assert!(!with(&|s| {
        s[0] += 15.0;
        s[2] += 15.0
    }));
    // Velocities are not compared.
    assert!(with(&|s| s[5] += 300.0));
    assert!(with(&|s| s[4] += PI / 9.0 - 1e-9));
    assert!(!with(&|s| s[4] += PI / 9.0 + 1e-9));
    assert!(with(&|s| s[4] -= PI / 9.0 - 1e-9));
    assert!(!with(&|s| s[4] -= PI / 9.0 + 1e-9));
}

#[test]
fn angles_wrap_in_the_state_and_in_the_success_test() {
    assert!((angle_distance(0.05, TAU - 0.05) - 0.1).abs() < 1e-12);
    assert!((angle_distance(-0.3, TAU - 0.3)).abs() < 1e-12);
    assert!((angle_distance(0.0, PI) - PI).abs() < 1e-12);
    let g = [200.0, 200.0, 300.0, 300.0, 0.1, 0.0, 0.0];
    assert!(pusht_success(&[200.0, 200.0, 300.0, 300.0, TAU - 0.2, 0.0, 0.0], &g));
    assert!(pusht_success(
        &[200.0, 200.0, 300.0, 300.0, 0.1 + 3.0 * TAU, 0.0, 0.0],
        &g
    ));
    assert!(!pusht_success(&[200.0, 200.0, 300.0, 300.0, 0.1 + PI, 0.0, 0.0], &g));
    let env = env_at([100.0, 450.0], [300.0, 300.0], -1.0);
    assert!((env.state_f64()[4] - (TAU - 1.0)).abs() < 1e-12);
    let env = env_at([100.0, 450.0], [300.0, 300.0], 7.0);
    assert!((env.state_f64()[4] - (7.0 - TAU)).abs() < 1e-12);
}

#[test]
fn set_state_round_trips_and_applies_one_physics_step() {
    let mut env = PushT::new();
    let s = [100.0f32, 450.0, 300.0, 250.0, 1.25, 0.0, 0.0];
    env.set_state(&s).unwrap();
    assert_eq!(env.state(), s.to_vec());
    // With a velocity the agent moves v * dt during SWM's "take effect" step.
    let s = [100.0f32, 450.0, 300.0, 250.0, 1.25, 50.0, -20.0];
    env.set_state(&s).unwrap();
    let got = env.state();
    assert!(
        (got[0] - 100.5).abs() < 1e-4 && (got[1] - 449.8).abs() < 1e-4,
        "{got:?}"
    );
    assert_eq!(&got[2..], &s[2..]);
    // The block position is its origin: with angle pi/2 the bar's top middle stays at (300, 250).
    env.set_state(&[100.0, 450.0, 300.0, 250.0, PI as f32 / 2.0, 0.0, 0.0])
        .unwrap();
    let o = env.scene().block_to_world([0.0, 0.0]);
    assert!((o[0] - 300.0).abs() < 1e-4 && (o[1] - 250.0).abs() < 1e-4);
}

#[test]
fn bad_input_is_an_error() {
    let mut env = PushT::new();
    assert!(env.set_state(&[1.0; 6]).is_err());
    assert!(env.set_state(&[1.0, 1.0, 1.0, f32::NAN, 0.0, 0.0, 0.0]).is_err());
    assert!(env.set_goal_state(&[1.0; 8]).is_err());
    assert!(env.step(&[0.0]).is_err());
    assert!(env.step(&[f32::INFINITY, 0.0]).is_err());
    assert!(!env.is_success(&[1.0; 3], &[1.0; 7]));
}

#[test]
fn reset_and_steps_are_deterministic() {
    let run = |seed| {
        let mut env = PushT::new();
        env.reset(seed);
        let mut expert = PushTExpert::new(seed);
        expert.begin_episode(&env, seed);
        for _ in 0..30 {
            let a = expert.act(&env);
            env.step(&a).unwrap();
        }
        (env.state(), env.goal_state(), env.render(64, 64))
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5).0, run(6).0);
    let mut env = PushT::new();
    env.reset(3);
    let (s, g) = (env.state_f64(), env.goal_f64());
    for v in [s, g] {
        assert!((50.0..450.0).contains(&v[0]) && (50.0..450.0).contains(&v[1]));
        assert!((100.0..400.0).contains(&v[2]) && (100.0..400.0).contains(&v[3]));
        assert!((0.0..TAU).contains(&s[4]));
    }
}

/// Index of the output pixel whose cell contains world coordinate `w`.
fn px(w: f64, size: usize) -> usize {
    (w * size as f64 / WORLD) as usize
}

#[test]
fn rendered_colours_at_known_pixels() {
    // Block origin (150, 100), angle 0: bar x in [90, 210], y in [100, 130]. Agent at (400, 400).
    let mut env = env_at([401.142857, 401.142857], [150.0, 100.0], 0.0);
    env.scene.agent_vel = [0.0; 2];
    for size in [64usize, 96, 224] {
        let img = env.render(size, size);
        let at = |x: f64, y: f64| img.pixel(px(x, size), px(y, size));
        assert_eq!(at(40.0, 480.0), BACKGROUND, "size {size}");
        assert_eq!(at(150.0, 116.0), BLOCK_FILL, "size {size}");
        assert_eq!(at(401.2, 401.2), AGENT_INNER, "size {size}");
        // Goal T's stem, local (0, 60) at (256, 256, pi/4).
        let g = physics::rotate([0.0, 60.0], PI / 4.0);
        assert_eq!(at(256.0 + g[0], 256.0 + g[1]), LIGHT_GREEN, "size {size}");
    }
    let img = env.render(224, 224);
    // The bar's top outline (y in [98, 102]) and the left wall (x in [3, 7]), fully covered cells.
    assert_eq!(img.pixel(65, 43), LIGHT_SLATE_GRAY);
    assert_eq!(img.pixel(2, 100), LIGHT_GRAY);
    // The agent's outer ring (radius 11..15): the cell 6 px right of the centre cell.
    assert_eq!(img.pixel(175, 175), AGENT_INNER);
    assert_eq!(img.pixel(181, 175), ROYAL_BLUE);
    assert_eq!(img.pixel(183, 175), BACKGROUND);
    assert_eq!(BLOCK_FILL, [142, 163, 183]);
    assert_eq!(AGENT_INNER, [78, 126, 255]);
    // Non-square sizes draw the same world.
    let wide = env.render(96, 48);
    assert_eq!((wide.width, wide.height, wide.data.len()), (96, 48, 96 * 48 * 3));
    assert_eq!(wide.pixel(px(150.0, 96), px(116.0, 48)), BLOCK_FILL);
}

#[test]
fn weak_policy_clips_its_target_around_the_block() {
    let a = PushTWeak::action([100.0, 100.0], [300.0, 300.0], [0.5, -1.0]);
    // Targets (150, 0) are clipped to [200, 400]^2 = (200, 200): action (1, 1).
    assert_eq!(a, [1.0, 1.0]);
    let a = PushTWeak::action([300.0, 300.0], [300.0, 300.0], [0.5, -0.25]);
    assert_eq!(a, [0.5, -0.25]);
}

/// Share of 25-step windows in which the block moves > 20 px or turns > pi/9, and the share
/// of windows whose end state already passes the success test from the start (do-nothing).
pub(crate) fn window_shares(states: &[Vec<[f64; 7]>]) -> (f64, f64, usize) {
    let (mut moved, mut noop, mut n) = (0usize, 0usize, 0usize);
    for ep in states {
        for t in 0..ep.len().saturating_sub(25) {
            let (a, b) = (&ep[t], &ep[t + 25]);
            let d = ((a[2] - b[2]).powi(2) + (a[3] - b[3]).powi(2)).sqrt();
            moved += (d > 20.0 || angle_distance(a[4], b[4]) > PI / 9.0) as usize;
            noop += pusht_success(a, b) as usize;
            n += 1;
        }
    }
    (moved as f64 / n.max(1) as f64, noop as f64 / n.max(1) as f64, n)
}

#[test]
fn the_expert_moves_the_block_in_most_windows() {
    let mut env = PushT::new();
    let mut expert = PushTExpert::new(0);
    let mut episodes = Vec::new();
    let mut successes = 0;
    for ep in 0..12u64 {
        env.reset(100 + ep);
        expert.begin_episode(&env, ep);
        let mut states = vec![env.state_f64()];
        for _ in 0..EPISODE_STEPS {
            let a = expert.act(&env);
            let done = env.step(&a).unwrap().success;
            states.push(env.state_f64());
            if done {
                successes += 1;
                break;
            }
        }
        episodes.push(states);
    }
    let (moved, noop, n) = window_shares(&episodes);
    eprintln!("expert: {successes}/12 successes, block moved in {moved:.3} of {n} windows, do-nothing {noop:.3}");
    assert!(moved > 0.6, "moved share {moved}");
    assert!(noop < 0.2, "do-nothing share {noop}");
}
