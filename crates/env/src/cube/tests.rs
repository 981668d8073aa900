use super::camera::Camera;
use super::controller::ARM_OMEGA;
use super::*;
use crate::Policy;

fn hand_at(pos: [f64; 3], yaw: f64, opening: f64) -> Hand {
    Hand {
        pos,
        yaw,
        opening,
        vel: [0.0; 3],
        yaw_rate: 0.0,
        opening_rate: 0.0,
    }
}

fn env_with(hand: Hand, cube: CubeBody) -> Cube {
    let mut env = Cube::new();
    env.set_scene(&Scene {
        hand,
        cube,
        grasp: Grasp::Free,
    });
    env
}

fn run(env: &mut Cube, a: [f32; 5], steps: usize) {
    for _ in 0..steps {
        env.step(&a).unwrap();
    }
}

#[test]
fn the_cube_rests_on_the_floor_without_drifting() {
    let mut env = env_with(hand_at([0.3, 0.3, 0.3], 0.0, 0.0), resting_cube([0.45, -0.1], 0.3));
    run(&mut env, [0.0; 5], 40);
    let c = env.scene().cube;
    let d = ((c.pos[0] - 0.45).powi(2) + (c.pos[1] + 0.1).powi(2)).sqrt();
    assert!(d < 1e-3, "drifted {d} m: {:?}", c.pos);
    assert!((c.pos[2] - CUBE_HALF).abs() < 1e-3, "height {}", c.pos[2]);
    assert!(c.vel.iter().all(|v| v.abs() < 1e-2), "{:?}", c.vel);
    assert!((physics::cube_yaw(c.quat) - 0.3).abs() < 1e-2);
}

#[test]
fn the_hand_lags_its_command_and_then_settles() {
    let mut env = env_with(hand_at([0.4, 0.0, 0.25], 0.0, 0.0), resting_cube([0.45, 0.2], 0.0));
    env.step(&[1.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let x = env.scene().hand.pos[0];
    // It moves toward the 5 cm command but does not reach it within one period.
    assert!(x > 0.43 && x < 0.449, "{x} (omega {ARM_OMEGA})");
    run(&mut env, [0.0; 5], 10);
    let x2 = env.scene().hand.pos[0];
    assert!((x2 - x).abs() < 0.02, "{x2}");
}

#[test]
fn a_closed_grasp_lifts_the_cube_and_an_open_one_drops_it() {
    let start = resting_cube([0.42, 0.05], 0.2);
    let hand = hand_at(start.pos, 0.2, 0.0);
    // Open hand lifting: the cube stays on the floor.
    let mut env = env_with(hand, start);
    run(&mut env, [0.0, 0.0, 1.0, 0.0, -1.0], 6);
    assert!(env.scene().cube.pos[2] < CUBE_HALF + 2e-3, "{:?}", env.scene().cube.pos);
    assert!(env.scene().hand.pos[2] > 0.2);
    // The fallback engages only once both pads touch while closing.
    let mut env = env_with(hand, start);
    assert!(!pads_touch(&env.scene().hand, &env.scene().cube));
    env.step(&[0.0, 0.0, 0.0, 0.0, 0.2]).unwrap();
    assert_eq!(env.scene().grasp, Grasp::Free, "not yet closed to the cube's width");
    run(&mut env, [0.0, 0.0, 0.0, 0.0, 1.0], 4);
    let s = env.scene();
    assert_eq!(s.grasp, Grasp::Held);
    assert!(pads_touch(&s.hand, &s.cube));
    assert!(
        s.hand.opening > 0.4 && s.hand.opening < 0.6,
        "stopped by the cube: {}",
        s.hand.opening
    );
    run(&mut env, [0.0, 0.0, 1.0, 0.0, 1.0], 6);
    let s = env.scene();
    assert!(s.cube.pos[2] > 0.2, "lifted: {:?}", s.cube.pos);
    assert!((s.cube.pos[2] - s.hand.pos[2]).abs() < 5e-3);
    // Opening releases it and it falls back to the floor.
    run(&mut env, [0.0, 0.0, 0.0, 0.0, -1.0], 1);
    assert_eq!(env.scene().grasp, Grasp::Free);
    run(&mut env, [0.0; 5], 10);
    let c = env.scene().cube;
    assert!(c.pos[2] < CUBE_HALF + 5e-3, "dropped: {:?}", c.pos);
}

#[test]
fn the_command_is_clipped_to_the_workspace() {
    let h = hand_at([0.58, -0.34, 0.34], 0.0, 0.9);
    let c = Command::from_action(&h, [1.0, -1.0, 1.0, 1.0, 1.0]);
    assert_eq!(c.pos, [0.6, -0.35, 0.35]);
    assert_eq!(c.opening, 1.0);
    assert!((c.yaw - 0.3).abs() < 1e-12);
    let c = Command::from_action(&hand_at([0.26, 0.0, 0.03], 0.0, 0.1), [-1.0, 0.5, -1.0, 0.0, -1.0]);
    assert_eq!(c.pos, [0.25, 0.025, 0.02]);
    assert_eq!(c.opening, 0.0);
    // In the env, pushing past the box stops at its faces; actions beyond [-1, 1] are clipped.
    let mut env = env_with(hand_at([0.4, 0.0, 0.25], 0.0, 0.0), resting_cube([0.45, 0.2], 0.0));
    run(&mut env, [5.0, -5.0, 5.0, 0.0, 0.0], 20);
    let p = env.scene().hand.pos;
    for (v, lim) in p.iter().zip([0.6, -0.35, 0.35]) {
        assert!((v - lim).abs() < 2e-3, "{p:?}");
    }
}

#[test]
fn success_is_within_four_centimetres_of_the_goal_cube() {
    let env = Cube::new();
    let goal = env.goal_state();
    let at = |dx: f32, dz: f32, quat: bool| {
        let mut s = goal.clone();
        s[CUBE_POS] += dx;
        s[CUBE_POS + 2] += dz;
        if quat {
            s[CUBE_POS + 3..CUBE_POS + 7].copy_from_slice(&[0.0, 1.0, 0.0, 0.0]);
        }
        // The gripper does not matter.
        s[0] += 0.1;
        s
    };
    assert!(env.is_success(&at(0.0, 0.0, true), &goal));
    assert!(env.is_success(&at(0.0399, 0.0, false), &goal));
    assert!(env.is_success(&at(0.0, -0.0399, false), &goal));
    assert!(!env.is_success(&at(0.0401, 0.0, false), &goal));
    assert!(!env.is_success(&at(0.03, 0.03, false), &goal));
    assert!(!env.is_success(&goal[..28], &goal));
}

#[test]
fn reset_samples_inside_ogbench_boxes() {
    let mut env = Cube::new();
    for seed in 0..50 {
        env.reset(seed);
        for (s, what) in [(env.state(), "start"), (env.goal_state(), "goal")] {
            let c = &s[CUBE_POS..CUBE_POS + 3];
            assert!(c[0] >= 0.3 && c[0] <= 0.55 && c[1].abs() <= 0.3, "{what} {c:?}");
            assert!((c[2] as f64 - CUBE_HALF).abs() < 1e-6);
            assert!(s[0] >= 0.25 && s[0] <= 0.6 && s[1].abs() <= 0.35 && s[2] >= 0.2 && s[2] <= 0.35);
        }
    }
}

#[test]
fn steps_are_deterministic_and_the_state_round_trips() {
    let mut a = Cube::new();
    let mut b = Cube::new();
    a.reset(7);
    b.reset(7);
    let mut pa = CubeOracle::new(1);
    pa.begin_episode(&a, 7);
    for _ in 0..30 {
        let act = pa.act(&a);
        a.step(&act).unwrap();
        b.step(&act).unwrap();
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.render(64, 64), b.render(64, 64));
    // A restored env continues exactly like the original.
    let mut c = Cube::new();
    c.set_state(&a.state()).unwrap();
    assert_eq!(c.state(), a.state());
    let act = [0.3, -0.2, -0.5, 0.4, 1.0];
    a.step(&act).unwrap();
    c.step(&act).unwrap();
    assert_eq!(c.state(), a.state());
    // Bad input is an error.
    assert!(c.set_state(&[0.0; 28]).is_err());
    let mut nan = a.state();
    nan[3] = f32::NAN;
    assert!(c.set_state(&nan).is_err());
    assert!(c.step(&[0.0; 4]).is_err());
    assert!(c.step(&[0.0, 0.0, f32::INFINITY, 0.0, 0.0]).is_err());
    assert!(c.set_goal_state(&[1.0; 3]).is_err());
}

/// Fraction of `episodes` in which the oracle finished at least one pick-and-place.
fn oracle_rate(episodes: u64, steps: usize) -> f64 {
    let mut done = 0;
    for ep in 0..episodes {
        let mut env = Cube::new();
        env.reset(100 + ep);
        let mut oracle = CubeOracle::new(ep);
        oracle.begin_episode(&env, 100 + ep);
        for _ in 0..steps {
            let a = oracle.act(&env);
            env.step(&a).unwrap();
            if oracle.placements > 0 {
                break;
            }
        }
        done += (oracle.placements > 0) as usize;
    }
    done as f64 / episodes as f64
}

#[test]
fn the_oracle_completes_a_pick_and_place_in_most_episodes() {
    let rate = oracle_rate(8, EPISODE_STEPS);
    eprintln!("oracle pick-and-place rate {rate}");
    assert!(rate >= 0.75, "{rate}");
}

fn red(p: [u8; 3]) -> bool {
    p[0] > 60 && (p[0] as u32) > 2 * p[1] as u32 && (p[0] as u32) > 2 * p[2] as u32
}

fn pixel_of(img: &RgbImage, p: [f64; 3]) -> [u8; 3] {
    let s = Camera::front(img.width, img.height).project(p);
    img.pixel(s[0] as usize, s[1] as usize)
}

#[test]
fn the_cube_is_red_and_the_gripper_in_front_hides_it() {
    let cube = resting_cube([0.3, 0.0], 0.4);
    let far = hand_at([0.3, 0.33, 0.34], 0.0, 0.0);
    for size in [64, 224] {
        let img = env_with(far, cube).render(size, size);
        assert!(red(pixel_of(&img, cube.pos)), "{size}: {:?}", pixel_of(&img, cube.pos));
        let n = img.data.chunks_exact(3).filter(|p| red([p[0], p[1], p[2]])).count();
        assert!(n > size * size / 400, "{n} red pixels at {size}");
        // The gripper on the line of sight between the camera and the cube occludes it.
        let cam = super::camera::POSITION;
        let mid: [f64; 3] = std::array::from_fn(|i| cube.pos[i] + 0.3 * (cam[i] - cube.pos[i]));
        let img = env_with(hand_at([mid[0], mid[1], mid[2] - 0.03], 0.0, 0.0), cube).render(size, size);
        let p = pixel_of(&img, cube.pos);
        assert!(!red(p), "{size}: cube visible through the gripper {p:?}");
    }
}

/// Centroid (x, y) and count of the pixels showing shadowed floor.
fn shadow_centroid(img: &RgbImage) -> ([f64; 2], usize) {
    let bg = render::background(&Camera::front(img.width, img.height));
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for y in 0..img.height {
        for x in 0..img.width {
            let b = bg[y * img.width + x];
            let want = b.map(|v| (v * render::SHADOW * 255.0 + 0.5) as u8);
            if img.pixel(x, y) == want {
                sx += x as f64;
                sy += y as f64;
                n += 1;
            }
        }
    }
    ([sx / n.max(1) as f64, sy / n.max(1) as f64], n)
}

#[test]
fn the_gripper_shadow_moves_with_its_height() {
    let cube = resting_cube([0.5, -0.25], 0.0);
    let shot = |z: f64| {
        let img = env_with(hand_at([0.45, 0.1, z], 0.0, 0.0), cube).render(224, 224);
        shadow_centroid(&img)
    };
    let (low, n_low) = shot(0.08);
    let (high, n_high) = shot(0.3);
    assert!(n_low > 50 && n_high > 50, "{n_low} {n_high}");
    // The light travels toward -x (away from the camera: up the image) and +y (right).
    assert!(high[1] < low[1] - 3.0 && high[0] > low[0] + 3.0, "{low:?} -> {high:?}");
}

/// Why the attach fallback exists: with it switched off, kinematic pads that squeeze the
/// cube (by 1 to 8 mm) squirt it sideways and lifting leaves it on the floor.
#[test]
fn without_the_fallback_kinematic_pads_do_not_hold_the_cube() {
    for squeeze in [0.001, 0.004, 0.008] {
        let start = resting_cube([0.42, 0.05], 0.2);
        let (mut hand, mut cube, mut grasp) = (hand_at(start.pos, 0.2, 0.0), start, Grasp::Free);
        let close = [[0.0, 0.0, 0.0, 0.0, 1.0]; 4];
        let lift = [[0.0, 0.0, 1.0, 0.0, 1.0]; 6];
        for a in close.into_iter().chain(lift) {
            let cmd = Command::from_action(&hand, a);
            (hand, cube, grasp) = physics::simulate_with(hand, cube, grasp, &cmd, false, squeeze);
        }
        assert_eq!(grasp, Grasp::Free);
        assert!(
            hand.pos[2] > 0.2 && cube.pos[2] < CUBE_HALF + 2e-3,
            "{squeeze}: {:?}",
            cube.pos
        );
    }
}
