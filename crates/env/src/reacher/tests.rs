use super::dynamics::*;
use super::render::{DECORATION, EFFECTOR, GRID_1, GRID_2, SELF};
use super::*;

#[test]
fn link_masses_follow_from_the_geometry() {
    let l = Links::reacher();
    // Arm capsule: pi r^2 0.12 rho + 4/3 pi r^3 rho.
    assert!((l.m1 - (PI * 1e-4 * 0.12 * 1000.0 + 4.0 / 3.0 * PI * 1e-6 * 1000.0)).abs() < 1e-12);
    assert!((l.m1 - 0.041_888).abs() < 1e-5, "{}", l.m1);
    // Hand capsule + finger sphere, centre of mass between 0.05 and 0.12.
    assert!((l.m2 - 0.039_794).abs() < 1e-5, "{}", l.m2);
    assert!(l.c2 > 0.05 && l.c2 < 0.12);
}

/// Largest relative kinetic-energy error over `secs` of free motion at timestep `dt`.
fn energy_drift(dt: f64, secs: f64) -> (f64, [f64; 2]) {
    let links = Links::reacher();
    let (mut q, mut qd) = ([0.3, 0.5], [1.0, -1.5]);
    let e0 = links.kinetic_energy(q[1], qd);
    let mut worst: f64 = 0.0;
    for _ in 0..(secs / dt).round() as usize {
        integrate(&links, &mut q, &mut qd, [0.0, 0.0], 0.0, dt);
        worst = worst.max((links.kinetic_energy(q[1], qd) - e0).abs() / e0);
    }
    (worst, q)
}

#[test]
fn zero_torque_without_damping_conserves_energy() {
    let (drift, q) = energy_drift(TIMESTEP, 2.0);
    assert!(drift < 0.05, "energy drift {drift}");
    // Not a trivial motion: the wrist swung (without reaching its limit).
    assert!((q[1] - 0.5).abs() > 0.5 && q[1].abs() < WRIST_LIMIT, "{q:?}");
    // First-order integrator: a 4x smaller step gives a >= 3x smaller error.
    let (fine, _) = energy_drift(TIMESTEP / 4.0, 2.0);
    assert!(fine < drift / 3.0, "{fine} vs {drift}");
    // The env's physics step is this integrator at dt = 0.02.
    let mut env = Reacher::new().with_damping(0.0);
    env.set_state_f64([0.3, 0.5, 1.0, -1.5]);
    env.physics_step([0.0, 0.0]);
    let (mut q, mut qd) = ([0.3, 0.5], [1.0, -1.5]);
    integrate(env.links(), &mut q, &mut qd, [0.0, 0.0], 0.0, TIMESTEP);
    assert_eq!(env.state_f64(), [q[0], q[1], qd[0], qd[1]]);
}

#[test]
fn damping_makes_the_energy_decay() {
    let mut env = Reacher::new();
    env.set_state_f64([0.3, 0.5, 2.0, -3.0]);
    let energy = |env: &Reacher| {
        let s = env.state_f64();
        env.links().kinetic_energy(s[1], [s[2], s[3]])
    };
    let mut last = energy(&env);
    let e0 = last;
    for _ in 0..25 {
        env.physics_step([0.0, 0.0]);
        let e = energy(&env);
        assert!(e < last, "{e} >= {last}");
        last = e;
    }
    assert!(last < 0.1 * e0, "{last} vs {e0}");
}

#[test]
fn constant_torque_on_a_stretched_arm_gives_the_analytic_acceleration() {
    // Stretched arm at rest: M(0) from the parallel-axis theorem, computed here directly.
    let (m1, i1) = capsule(0.12);
    let (mh, ih) = capsule(0.10);
    let (mf, i_f) = sphere();
    // Inertias about the shoulder and about the wrist of the rigid parts.
    let arm_about_shoulder = i1 + m1 * 0.06f64.powi(2);
    let hand_about_wrist = ih + mh * 0.05f64.powi(2) + i_f + mf * 0.12f64.powi(2);
    let hand_about_shoulder = ih + mh * 0.17f64.powi(2) + i_f + mf * 0.24f64.powi(2);
    let coupling = ih + mh * 0.05 * 0.17 + i_f + mf * 0.12 * 0.24;
    let m = [
        [arm_about_shoulder + hand_about_shoulder, coupling],
        [coupling, hand_about_wrist],
    ];
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let tau = [0.05 * 0.7, -0.05 * 0.4];
    let qdd = [
        (m[1][1] * tau[0] - m[0][1] * tau[1]) / det,
        (m[0][0] * tau[1] - m[1][0] * tau[0]) / det,
    ];
    let mut env = Reacher::new().with_damping(0.0);
    env.set_state_f64([0.0, 0.0, 0.0, 0.0]);
    env.physics_step([0.7, -0.4]);
    let s = env.state_f64();
    for i in 0..2 {
        let got = s[2 + i] / TIMESTEP;
        assert!(
            (got - qdd[i]).abs() < 1e-9 * qdd[i].abs().max(1.0),
            "joint {i}: {got} vs {qdd:?}"
        );
    }
    // With damping, MuJoCo's implicit rule solves (M + dt D) qdd = tau at rest.
    let mut env = Reacher::new();
    env.set_state_f64([0.0, 0.0, 0.0, 0.0]);
    env.physics_step([0.7, -0.4]);
    let md = [[m[0][0] + 0.02 * 0.01, m[0][1]], [m[1][0], m[1][1] + 0.02 * 0.01]];
    let det = md[0][0] * md[1][1] - md[0][1] * md[1][0];
    let want = (md[0][0] * tau[1] - md[1][0] * tau[0]) / det;
    assert!((env.state_f64()[3] / TIMESTEP - want).abs() < 1e-9 * want.abs());
    // Controls are clipped to [-1, 1] like ctrllimited.
    let mut a = Reacher::new();
    let mut b = Reacher::new();
    a.physics_step([3.0, -5.0]);
    b.physics_step([1.0, -1.0]);
    assert_eq!(a.state_f64(), b.state_f64());
}

#[test]
fn the_wrist_limit_is_soft_as_in_mujoco() {
    // Full torque into the limit: MuJoCo's soft constraint lets the wrist pass +-160 degrees by
    // a few degrees (dm_control reaches 2.81-2.85 rad) and holds it there, pushing back.
    let mut env = Reacher::new();
    env.set_state_f64([0.0, 2.5, 0.0, 0.0]);
    let mut max: f64 = 0.0;
    for _ in 0..100 {
        env.step(&[0.0, 1.0]).unwrap();
        max = max.max(env.state_f64()[1]);
    }
    assert!(max > WRIST_LIMIT && max < WRIST_LIMIT + 10f64.to_radians(), "{max}");
    let mut min: f64 = 0.0;
    for _ in 0..100 {
        env.step(&[0.0, -1.0]).unwrap();
        min = min.min(env.state_f64()[1]);
    }
    assert!(min < -WRIST_LIMIT && min > -WRIST_LIMIT - 10f64.to_radians(), "{min}");
    // At rest past the limit with no torque, the constraint's spring brings it back.
    let mut env = Reacher::new();
    env.set_state_f64([0.0, WRIST_LIMIT + 0.05, 0.0, 0.0]);
    for _ in 0..50 {
        env.step(&[0.0, 0.0]).unwrap();
    }
    let q = env.state_f64()[1];
    assert!(q < WRIST_LIMIT + 1e-3 && q > WRIST_LIMIT - 0.05, "{q}");
    // The shoulder is unlimited: it keeps turning past pi.
    let mut env = Reacher::new();
    for _ in 0..200 {
        env.step(&[1.0, 0.0]).unwrap();
    }
    assert!(env.state_f64()[0] > 2.0 * PI, "{:?}", env.state_f64());
}

#[test]
fn success_is_per_joint_without_wrapping() {
    let env = Reacher::new();
    let g = [1.0f32, -0.5, 0.0, 0.0];
    assert!(env.is_success(&[1.099, -0.401, 5.0, 5.0], &g));
    assert!(!env.is_success(&[1.1001, -0.5, 0.0, 0.0], &g));
    assert!(!env.is_success(&[1.0, -0.6001, 0.0, 0.0], &g));
    // The same physical angle one turn away is not a success.
    assert!(!env.is_success(&[1.0 + 2.0 * PI as f32, -0.5, 0.0, 0.0], &g));
    let strict = Reacher::new().with_threshold(0.05);
    assert!(!strict.is_success(&[1.06, -0.5, 0.0, 0.0], &g));
    assert!(strict.is_success(&[1.04, -0.5, 0.0, 0.0], &g));
}

#[test]
fn reset_follows_dm_control_and_is_deterministic() {
    let mut env = Reacher::new();
    for seed in 0..200 {
        env.reset(seed);
        let s = env.state_f64();
        assert!((-PI..PI).contains(&s[0]) && s[1].abs() < WRIST_LIMIT && s[2] == 0.0 && s[3] == 0.0);
        let t = env.target();
        let r = (t[0] * t[0] + t[1] * t[1]).sqrt();
        assert!((0.05..0.20).contains(&r), "{r}");
        // The goal pose puts the finger on the target, inside the wrist range.
        let g = env.goal_state();
        let (_, f) = Reacher::forward_kinematics([g[0] as f64, g[1] as f64]);
        assert!((f[0] - t[0]).abs() < 1e-5 && (f[1] - t[1]).abs() < 1e-5);
        assert!((g[1] as f64).abs() < WRIST_LIMIT);
    }
    let run = |seed| {
        let mut env = Reacher::new();
        env.reset(seed);
        for k in 0..20 {
            env.step(&[(k as f32 * 0.37).sin(), (k as f32 * 0.11).cos()]).unwrap();
        }
        (env.state(), env.render(64, 64))
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4).0, run(5).0);
}

#[test]
fn set_state_round_trips_and_bad_input_is_an_error() {
    let mut env = Reacher::new();
    let s = [7.5f32, -1.2, 0.3, -4.0];
    env.set_state(&s).unwrap();
    assert_eq!(env.state(), s.to_vec());
    assert!(env.set_state(&[0.0; 3]).is_err());
    assert!(env.set_state(&[0.0, f32::NAN, 0.0, 0.0]).is_err());
    assert!(env.set_goal_state(&[0.0; 5]).is_err());
    assert!(env.step(&[0.0]).is_err());
    assert!(env.step(&[0.0, f32::NEG_INFINITY]).is_err());
    assert!(!env.is_success(&[0.0; 2], &[0.0; 4]));
}

#[test]
fn rendered_arm_floor_and_walls() {
    let mut env = Reacher::new();
    // Arm along +x, hand folded back up along +y: wrist at (0.12, 0), finger at (0.12, 0.12).
    env.set_state_f64([0.0, PI / 2.0, 0.0, 0.0]);
    for size in [64usize, 224] {
        let img = env.render(size, size);
        let half = 0.75 * (22.5f64.to_radians()).tan() * (0.74 / 0.75);
        let px = |x: f64, y: f64| {
            let c = ((x / half + 1.0) / 2.0 * size as f64) as usize;
            let r = ((1.0 - y / half) / 2.0 * size as f64) as usize;
            img.pixel(c, r)
        };
        assert_eq!(px(0.06, 0.0), SELF, "arm at {size}");
        assert_eq!(px(0.12, 0.05), SELF, "hand at {size}");
        assert_eq!(px(0.12, 0.12), EFFECTOR, "finger at {size}");
        // The floor's four checks meet under the shoulder; no target drawn anywhere.
        assert_eq!(px(-0.15, 0.15), GRID_2, "floor at {size}");
        assert_eq!(px(-0.15, -0.15), GRID_1, "floor at {size}");
        assert_eq!(px(0.15, -0.15), GRID_2, "floor at {size}");
        // The wall's inner face shows as a band at the border.
        assert_eq!(img.pixel(0, size / 3), DECORATION, "wall at {size}");
        assert_eq!(img.pixel(size / 3, size - 1), DECORATION, "wall at {size}");
    }
}
