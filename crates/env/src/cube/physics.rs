//! Rigid-body physics of the cube scene in `rapier3d`: a floor, a free cube and the
//! gripper's two finger pads and palm, kinematic bodies driven by the hand controller.
//!
//! Each control period is simulated from a freshly built world, so a step is a pure
//! function of the saved state and the action: `set_state` followed by `step` reproduces
//! the original continuation exactly (no hidden solver warm-start state survives a step).
//!
//! Grasping: the pads press on the cube and hold it by friction while closed; to make the
//! hold robust against rapier's soft contacts (kinematic pads squeezing a light box
//! jitter and let it slide) the cube is *attached* to the hand while both pads touch it
//! and the fingers are closing, and released the moment they open (`Grasp`).

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;

use super::controller::{Command, Hand};

/// Physics step (s) and steps per control period (0.05 s).
pub const PHYSICS_DT: f64 = 0.002;
pub const SUBSTEPS: usize = 25;
/// Cube half-size (m) and mass (kg), OGBench's `cube-single`.
pub const CUBE_HALF: f64 = 0.02;
pub const CUBE_MASS: f64 = 0.079;
/// Friction coefficient of every contact (MuJoCo's default sliding friction).
pub const FRICTION: f64 = 1.0;
/// Inner gap between the pads when fully open (m), Robotiq 2F-85's stroke.
pub const OPEN_GAP: f64 = 0.085;
/// Pad half-extents in the hand frame (x = closing axis, y = pad width, z = up).
pub const PAD_HALF: [f64; 3] = [0.006, 0.011, 0.02];
/// Height of the pad centres above the pinch point (m); their bottoms are 15 mm below it.
pub const PAD_CENTRE_Z: f64 = 0.005;
/// Palm half-extents and centre height above the pinch point (m).
pub const PALM_HALF: [f64; 3] = [0.06, 0.016, 0.012];
pub const PALM_CENTRE_Z: f64 = PAD_CENTRE_Z + PAD_HALF[2] + PALM_HALF[2];
/// How far the pads may press into the cube (m, total); how close counts as touching.
pub const SQUEEZE: f64 = 0.001;
pub const TOUCH_TOL: f64 = 0.002;
/// Largest off-centre distance (m, along the closing axis) at which both pads touch.
pub const CENTRE_TOL: f64 = 0.006;

const GRAVITY: f32 = -9.81;

/// The cube's rigid-body state: position, orientation (MuJoCo order w, x, y, z),
/// linear and angular velocity (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubeBody {
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub vel: [f64; 3],
    pub angvel: [f64; 3],
}

/// Whether the cube is attached to the hand (the grasp fallback, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Grasp {
    Free,
    Held,
}

fn rot_of(q: [f64; 4]) -> Rotation {
    Rotation::from_xyzw(q[1] as f32, q[2] as f32, q[3] as f32, q[0] as f32).normalize()
}

fn vec3(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

fn arr(v: Vector) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

/// The hand's pose as a rapier pose (yaw about world z, origin at the pinch point).
pub fn hand_pose(hand: &Hand) -> Pose {
    Pose::from_parts(vec3(hand.pos), Rotation::from_rotation_z(hand.yaw as f32))
}

/// Inner gap between the pads at `opening`.
pub fn gap_of(opening: f64) -> f64 {
    OPEN_GAP * (1.0 - opening)
}

/// Opening at inner gap `gap`.
pub fn opening_of(gap: f64) -> f64 {
    1.0 - gap / OPEN_GAP
}

/// Yaw of the cube's body x axis about world z.
pub fn cube_yaw(quat: [f64; 4]) -> f64 {
    let x = rot_of(quat) * Vector::X;
    (x.y as f64).atan2(x.x as f64)
}

/// Where the cube sits relative to the pads: its centre in the hand frame and its extent
/// along the closing axis (half-width), or `None` when it is not between the pads.
pub fn cube_in_hand(hand: &Hand, cube: &CubeBody) -> Option<([f64; 3], f64)> {
    let (s, c) = hand.yaw.sin_cos();
    let d = [
        cube.pos[0] - hand.pos[0],
        cube.pos[1] - hand.pos[1],
        cube.pos[2] - hand.pos[2],
    ];
    let local = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
    let rel = cube_yaw(cube.quat) - hand.yaw;
    let half_x = CUBE_HALF * (rel.cos().abs() + rel.sin().abs());
    let half_y = CUBE_HALF * (rel.sin().abs() + rel.cos().abs());
    let between = local[0].abs() < gap_of(0.0) / 2.0
        && local[1].abs() < PAD_HALF[1] + half_y * 0.5
        && (local[2] - PAD_CENTRE_Z).abs() < PAD_HALF[2] + CUBE_HALF * 0.5;
    between.then_some((local, half_x))
}

/// The largest opening the fingers can reach before the cube between them stops them, when
/// they may press `squeeze` into it.
pub fn max_opening(hand: &Hand, cube: &CubeBody, squeeze: f64) -> f64 {
    match cube_in_hand(hand, cube) {
        Some((_, half_x)) => opening_of(2.0 * half_x - squeeze),
        None => 1.0,
    }
}

/// Both pads touch the cube: it is centred between them and the gap is the cube's width.
pub fn pads_touch(hand: &Hand, cube: &CubeBody) -> bool {
    match cube_in_hand(hand, cube) {
        Some((local, half_x)) => local[0].abs() < CENTRE_TOL && gap_of(hand.opening) <= 2.0 * half_x + TOUCH_TOL,
        None => false,
    }
}

/// The pads' and palm's poses in the world for a hand state.
fn finger_poses(hand: &Hand) -> [Pose; 3] {
    let base = hand_pose(hand);
    let x = (gap_of(hand.opening) / 2.0 + PAD_HALF[0]) as f32;
    [
        base * Pose::from_translation(Vector::new(-x, 0.0, PAD_CENTRE_Z as f32)),
        base * Pose::from_translation(Vector::new(x, 0.0, PAD_CENTRE_Z as f32)),
        base * Pose::from_translation(Vector::new(0.0, 0.0, PALM_CENTRE_Z as f32)),
    ]
}

/// Simulates one control period: the hand tracks `cmd` for [`SUBSTEPS`] physics steps
/// while the cube reacts. Returns the new hand, cube and grasp.
pub fn simulate(hand: Hand, cube: CubeBody, grasp: Grasp, cmd: &Command) -> (Hand, CubeBody, Grasp) {
    simulate_with(hand, cube, grasp, cmd, true, SQUEEZE)
}

/// [`simulate`] with the attach fallback switched on or off and another pad squeeze (to
/// measure a friction-only grasp).
pub fn simulate_with(
    mut hand: Hand,
    cube: CubeBody,
    grasp: Grasp,
    cmd: &Command,
    attach: bool,
    squeeze: f64,
) -> (Hand, CubeBody, Grasp) {
    let mut world = PhysicsWorld::new();
    world.gravity = Vector::new(0.0, 0.0, GRAVITY);
    world.integration_parameters.dt = PHYSICS_DT as f32;
    world.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)),
        ColliderBuilder::cuboid(2.0, 2.0, 0.05).friction(FRICTION as f32),
    );
    let held_body = if grasp == Grasp::Held {
        RigidBodyBuilder::kinematic_position_based()
    } else {
        RigidBodyBuilder::dynamic()
    };
    let (cube_h, _) = world.insert(
        held_body
            .pose(Pose::from_parts(vec3(cube.pos), rot_of(cube.quat)))
            .linvel(vec3(cube.vel))
            .angvel(vec3(cube.angvel))
            .can_sleep(false),
        ColliderBuilder::cuboid(CUBE_HALF as f32, CUBE_HALF as f32, CUBE_HALF as f32)
            .mass(CUBE_MASS as f32)
            .friction(FRICTION as f32),
    );
    let halves = [PAD_HALF, PAD_HALF, PALM_HALF];
    let fingers: Vec<RigidBodyHandle> = finger_poses(&hand)
        .iter()
        .zip(halves)
        .map(|(pose, h)| {
            world
                .insert(
                    RigidBodyBuilder::kinematic_position_based().pose(*pose),
                    ColliderBuilder::cuboid(h[0] as f32, h[1] as f32, h[2] as f32).friction(FRICTION as f32),
                )
                .0
        })
        .collect();
    let mut grasp = grasp;
    let mut cube = cube;
    // The cube's pose in the hand frame while held.
    let mut in_hand = hand_pose(&hand).inverse() * Pose::from_parts(vec3(cube.pos), rot_of(cube.quat));
    for _ in 0..SUBSTEPS {
        // The cube stops the fingers, unless they were already inside its width when it
        // came between them (a closed hand lowered onto it): then rapier pushes it away.
        let limit = max_opening(&hand, &cube, squeeze);
        hand.track(cmd, PHYSICS_DT, if hand.opening <= limit + 1e-4 { limit } else { 1.0 });
        // Release as soon as the pads no longer touch (the fingers opened).
        if grasp == Grasp::Held && !pads_touch(&hand, &cube) {
            grasp = Grasp::Free;
            let body = &mut world.bodies[cube_h];
            body.set_body_type(RigidBodyType::Dynamic, true);
            let w = Vector::new(0.0, 0.0, hand.yaw_rate as f32);
            let r = body.translation() - vec3(hand.pos);
            body.set_linvel(vec3(hand.vel) + w.cross(r), true);
            body.set_angvel(w, true);
        } else if attach && grasp == Grasp::Free && pads_touch(&hand, &cube) && cmd.opening >= hand.opening {
            grasp = Grasp::Held;
            in_hand = hand_pose(&hand).inverse() * Pose::from_parts(vec3(cube.pos), rot_of(cube.quat));
            world.bodies[cube_h].set_body_type(RigidBodyType::KinematicPositionBased, true);
        }
        for (h, pose) in fingers.iter().zip(finger_poses(&hand)) {
            world.bodies[*h].set_next_kinematic_position(pose);
        }
        if grasp == Grasp::Held {
            world.bodies[cube_h].set_next_kinematic_position(hand_pose(&hand) * in_hand);
        }
        world.step();
        let body = &world.bodies[cube_h];
        let q = body.rotation();
        cube = CubeBody {
            pos: arr(body.translation()),
            quat: [q.w as f64, q.x as f64, q.y as f64, q.z as f64],
            vel: arr(body.linvel()),
            angvel: arr(body.angvel()),
        };
    }
    if grasp == Grasp::Held {
        // A held cube moves with the hand.
        let w = [0.0, 0.0, hand.yaw_rate];
        let r = [
            cube.pos[0] - hand.pos[0],
            cube.pos[1] - hand.pos[1],
            cube.pos[2] - hand.pos[2],
        ];
        cube.vel = [
            hand.vel[0] + w[1] * r[2] - w[2] * r[1],
            hand.vel[1] + w[2] * r[0] - w[0] * r[2],
            hand.vel[2] + w[0] * r[1] - w[1] * r[0],
        ];
        cube.angvel = w;
    }
    (hand, cube, grasp)
}
