//! The floating gripper's controller: OGBench's action semantics turned into a commanded
//! pose, and a PD law that tracks it.
//!
//! OGBench adds the scaled action to the *measured* pinch-point pose (not to the last
//! command), clips the position to the workspace, and lets the arm's position actuators
//! chase the result for 25 physics steps, so a step moves the hand most of the way but not
//! all of it. Here a critically damped PD acceleration on the hand's position, yaw and
//! opening plays the arm's part: the hand lags its command, it never jumps to it.

/// Scale of the position part of an action (m per unit action).
pub const POSITION_SCALE: f64 = 0.05;
/// Scale of the yaw part (rad per unit action).
pub const YAW_SCALE: f64 = 0.3;
/// Scale of the gripper part (opening per unit action).
pub const GRIPPER_SCALE: f64 = 1.0;
/// The box the commanded pinch point is clipped to (m): `[min xyz, max xyz]`.
pub const WORKSPACE: [[f64; 3]; 2] = [[0.25, -0.35, 0.02], [0.6, 0.35, 0.35]];
/// Natural frequency of the hand's position and yaw tracking (rad/s); at 60 the hand covers
/// ~80% of a commanded step within one 0.05 s control period.
pub const ARM_OMEGA: f64 = 60.0;
/// Natural frequency of the fingers' tracking of the commanded opening (rad/s).
pub const FINGER_OMEGA: f64 = 40.0;

/// The hand's kinematic state: pinch point, yaw, opening (0 = open, 1 = closed, as
/// OGBench's `gripper_opening`) and their rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hand {
    pub pos: [f64; 3],
    pub yaw: f64,
    pub opening: f64,
    pub vel: [f64; 3],
    pub yaw_rate: f64,
    pub opening_rate: f64,
}

/// What the hand is asked to reach during one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub pos: [f64; 3],
    pub yaw: f64,
    pub opening: f64,
}

impl Command {
    /// OGBench's `set_control`: measured pose + scaled action, position clipped to the
    /// workspace, opening kept in [0, 1]. `action` is already clipped to [-1, 1].
    pub fn from_action(hand: &Hand, action: [f64; 5]) -> Self {
        let pos =
            std::array::from_fn(|i| (hand.pos[i] + POSITION_SCALE * action[i]).clamp(WORKSPACE[0][i], WORKSPACE[1][i]));
        Command {
            pos,
            yaw: hand.yaw + YAW_SCALE * action[3],
            opening: (hand.opening + GRIPPER_SCALE * action[4]).clamp(0.0, 1.0),
        }
    }
}

/// Critically damped PD acceleration toward `target`.
fn pd(x: f64, v: f64, target: f64, omega: f64) -> f64 {
    omega * omega * (target - x) - 2.0 * omega * v
}

impl Hand {
    /// One semi-implicit Euler step of `dt` toward `cmd`. The opening stays in
    /// [0, `max_opening`] (a cube between the pads stops them), its closing rate zeroed there.
    pub fn track(&mut self, cmd: &Command, dt: f64, max_opening: f64) {
        for i in 0..3 {
            self.vel[i] += pd(self.pos[i], self.vel[i], cmd.pos[i], ARM_OMEGA) * dt;
            self.pos[i] += self.vel[i] * dt;
        }
        self.yaw_rate += pd(self.yaw, self.yaw_rate, cmd.yaw, ARM_OMEGA) * dt;
        self.yaw += self.yaw_rate * dt;
        self.opening_rate += pd(self.opening, self.opening_rate, cmd.opening, FINGER_OMEGA) * dt;
        self.opening += self.opening_rate * dt;
        let hi = max_opening.min(1.0);
        if self.opening > hi {
            self.opening = hi;
            self.opening_rate = self.opening_rate.min(0.0);
        }
        if self.opening < 0.0 {
            self.opening = 0.0;
            self.opening_rate = self.opening_rate.max(0.0);
        }
    }
}
