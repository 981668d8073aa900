use super::*;

fn step(p: [f32; 2], a: [f32; 2]) -> [f32; 2] {
    TwoRoom::next_position(p, a)
}

#[test]
fn free_motion_moves_five_px_per_unit_and_clips_actions() {
    assert_eq!(step([50.0, 150.0], [1.0, -0.5]), [55.0, 147.5]);
    assert_eq!(step([50.0, 150.0], [3.0, -7.0]), [55.0, 145.0]);
}

#[test]
fn border_clamps_centre_to_21_203() {
    assert_eq!(step([22.0, 202.0], [-1.0, 1.0]), [21.0, 203.0]);
    assert_eq!(step([190.0, 25.0], [1.0, -1.0]), [195.0, 21.0]);
    assert_eq!(step([200.0, 150.0], [1.0, 0.0]), [203.0, 150.0]);
}

#[test]
fn wall_stops_left_agent_at_99_5_outside_the_door() {
    assert_eq!(step([97.0, 150.0], [1.0, 0.0]), [99.5, 150.0]);
    // x' = 100 exactly is not "> 100": no stop.
    assert_eq!(step([95.0, 150.0], [1.0, 0.0]), [100.0, 150.0]);
    // A jump that lands beyond the band is still stopped (position test, not swept).
    assert_eq!(step([99.0, 150.0], [1.0, 0.0]), [99.5, 150.0]);
}

#[test]
fn wall_stops_right_agent_at_124_5_outside_the_door() {
    assert_eq!(step([127.0, 150.0], [-1.0, 0.0]), [124.5, 150.0]);
    assert_eq!(step([129.0, 150.0], [-1.0, 0.0]), [124.0, 150.0]);
    // x_old = 112 exactly counts as "not started left".
    assert_eq!(step([112.0, 150.0], [0.0, 0.0]), [124.5, 150.0]);
}

#[test]
fn door_band_edges_are_inclusive_and_use_the_new_y() {
    let lo = DOOR_CENTER - DOOR_HALF - DOOR_MARGIN; // 33.25
    let hi = DOOR_CENTER + DOOR_HALF + DOOR_MARGIN; // 64.75
    assert_eq!((lo, hi), (33.25, 64.75));
    assert!(TwoRoom::in_door(lo) && TwoRoom::in_door(hi));
    assert!(!TwoRoom::in_door(33.24) && !TwoRoom::in_door(64.76));
    // Inside the door the agent passes through the band.
    assert_eq!(step([98.0, 49.0], [1.0, 0.0]), [103.0, 49.0]);
    assert_eq!(step([126.0, 49.0], [-1.0, 0.0]), [121.0, 49.0]);
    // The door test uses y': moving out of the door opening while in the band is stopped.
    assert_eq!(step([103.0, 64.0], [0.0, 1.0]), [99.5, 69.0]);
    assert_eq!(step([103.0, 58.0], [0.0, 1.0]), [103.0, 63.0]);
    assert!(!TwoRoom::in_door(65.0));
}

#[test]
fn success_is_strictly_below_16_px() {
    let env = TwoRoom::new();
    assert!(env.is_success(&[100.0, 100.0], &[115.99, 100.0]));
    assert!(!env.is_success(&[100.0, 100.0], &[116.0, 100.0]));
    assert!(env.is_success(&[0.0, 0.0], &[9.0, 13.0])); // 15.8
    assert!(!env.is_success(&[0.0, 0.0], &[9.6, 12.8])); // 16.0
}

#[test]
fn reset_rejects_the_wall_band_for_the_agent_only() {
    let mut env = TwoRoom::new();
    let mut target_in_band = 0;
    for seed in 0..3000 {
        env.reset(seed);
        let (a, t) = (env.agent(), env.target());
        assert!(!TwoRoom::in_wall_band(a[0]), "seed {seed}: agent {a:?} in band");
        for v in a.iter().chain(t.iter()) {
            assert!((RESET_MIN..=RESET_MAX).contains(v));
        }
        target_in_band += TwoRoom::in_wall_band(t[0]) as usize;
    }
    // Band [100,124] is 25/195 of the range: about 385 of 3000 targets.
    assert!((250..550).contains(&target_in_band), "{target_in_band}");
}

#[test]
fn reset_is_deterministic_per_seed() {
    let (mut a, mut b) = (TwoRoom::new(), TwoRoom::new());
    a.reset(7);
    b.reset(7);
    assert_eq!((a.agent(), a.target()), (b.agent(), b.target()));
    b.reset(8);
    assert_ne!(a.agent(), b.agent());
}

fn reddest(img: &RgbImage) -> (usize, usize) {
    let mut best = (0, 0, i32::MIN);
    for y in 0..img.height {
        for x in 0..img.width {
            let p = img.pixel(x, y);
            let redness = p[0] as i32 - p[1] as i32;
            if redness > best.2 {
                best = (x, y, redness);
            }
        }
    }
    (best.0, best.1)
}

#[test]
fn brightest_red_pixel_is_at_the_agent_at_every_size() {
    let mut env = TwoRoom::new();
    for &(x, y) in &[(50.0f32, 150.0f32), (160.3, 30.7), (112.0, 49.0), (23.0, 200.0)] {
        env.set_state(&[x, y]).unwrap();
        for &size in &[224usize, 96, 64, 32] {
            let img = env.render(size, size);
            let s = 224.0 / size as f32;
            let (px, py) = reddest(&img);
            let (wx, wy) = ((px as f32 + 0.5) * s - 0.5, (py as f32 + 0.5) * s - 0.5);
            assert!(
                (wx - x).abs() <= s / 2.0 + 1e-3 && (wy - y).abs() <= s / 2.0 + 1e-3,
                "size {size}: reddest at {px},{py} for agent {x},{y}"
            );
            assert!(
                img.pixel(px, py)[0] == 255 && img.pixel(px, py)[1] < 40,
                "{:?}",
                img.pixel(px, py)
            );
        }
    }
}

#[test]
fn walls_black_door_and_floor_white_at_224() {
    let mut env = TwoRoom::new();
    env.set_state(&[180.0, 180.0]).unwrap();
    let img = env.render(224, 224);
    assert_eq!(img.pixel(112, 150), [0, 0, 0]); // wall
    assert_eq!(img.pixel(107, 100), [0, 0, 0]);
    assert_eq!(img.pixel(117, 100), [0, 0, 0]);
    assert_eq!(img.pixel(106, 100), [255, 255, 255]);
    assert_eq!(img.pixel(118, 100), [255, 255, 255]);
    assert_eq!(img.pixel(112, 49), [255, 255, 255]); // door
    assert_eq!(img.pixel(112, 35), [255, 255, 255]);
    assert_eq!(img.pixel(112, 34), [0, 0, 0]);
    assert_eq!(img.pixel(112, 64), [0, 0, 0]);
    for i in [10, 13, 210, 213] {
        assert_eq!(img.pixel(i, 120), [0, 0, 0]);
        assert_eq!(img.pixel(60, i), [0, 0, 0]);
    }
    assert_eq!(img.pixel(9, 120), [255, 255, 255]);
    assert_eq!(img.pixel(214, 120), [255, 255, 255]);
    assert_eq!(img.pixel(50, 50), [255, 255, 255]);
}

#[test]
fn smaller_sizes_are_the_same_picture_scaled() {
    let mut env = TwoRoom::new();
    env.set_state(&[180.0, 180.0]).unwrap();
    let img = env.render(64, 64);
    // 64-px column 31 covers world x in [108.5, 112): all wall.
    assert_eq!(img.pixel(31, 40), [0, 0, 0]);
    assert_eq!(img.pixel(14, 14), [255, 255, 255]);
    // Door rows stay open at 64 px (world y in [42, 45.5)).
    assert_eq!(img.pixel(31, 12), [255, 255, 255]);
    // Border line: world [10,14) = 64-px [2.86, 4): column 3 is fully covered.
    assert_eq!(img.pixel(3, 40), [0, 0, 0]);
    // A non-square request draws the same world.
    let wide = env.render(64, 32);
    assert_eq!((wide.width, wide.height, wide.data.len()), (64, 32, 64 * 32 * 3));
    assert_eq!(wide.pixel(31, 20), [0, 0, 0]);
}

#[test]
fn expert_heads_for_the_door_then_the_target() {
    // Different rooms, far from the door: go to (112, 49).
    let d = TwoRoomExpert::direction([52.0, 49.0], [180.0, 150.0]);
    assert!((d[0] - 1.0).abs() < 1e-6 && d[1].abs() < 1e-6);
    // Within 10.5 px of the door: go to the target.
    let d = TwoRoomExpert::direction([104.0, 49.0], [180.0, 49.0]);
    assert!((d[0] - 1.0).abs() < 1e-6);
    let d = TwoRoomExpert::direction([104.0, 49.0], [104.0, 149.0]);
    assert!((d[1] - 1.0).abs() < 1e-6);
    // Same room: straight to the target.
    let d = TwoRoomExpert::direction([150.0, 150.0], [150.0, 100.0]);
    assert!((d[1] + 1.0).abs() < 1e-6);
}

#[test]
fn expert_reaches_the_target_in_most_episodes() {
    let mut env = TwoRoom::new();
    let mut expert = TwoRoomExpert::new(0);
    let episodes = 300;
    let mut successes = 0;
    for ep in 0..episodes {
        env.reset(1000 + ep);
        expert.begin_episode(&env, ep);
        for _ in 0..100 {
            let a = expert.act(&env);
            if env.step(&a).unwrap().success {
                successes += 1;
                break;
            }
        }
    }
    let rate = successes as f64 / episodes as f64;
    eprintln!("expert success rate over {episodes} episodes: {rate:.3}");
    assert!(rate > 0.5, "expert success rate {rate}");
}

#[test]
fn set_state_rejects_bad_input() {
    let mut env = TwoRoom::new();
    assert!(env.set_state(&[1.0]).is_err());
    assert!(env.set_state(&[f32::NAN, 1.0]).is_err());
    assert!(env.step(&[0.0, 0.0, 0.0]).is_err());
    assert!(env.step(&[f32::INFINITY, 0.0]).is_err());
}
