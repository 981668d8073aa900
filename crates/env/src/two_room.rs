//! Two-Room navigation (stable-worldmodel `TwoRoom-v1`, LeWM-era constants; docs/model.md §4).
//!
//! A point agent in a 224-px world split by a vertical wall with one door. Everything is
//! defined in 224-px world coordinates (x = column, y = row); other image sizes render the
//! same picture at their own scale.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::RandomPolicy;
use crate::spec::{EnvSpec, Episodes, PolicySpec, Probe};
use crate::{Env, EnvError, Policy, RgbImage, StateColumn, StepInfo, check_action, check_state};

/// Side of the square world and of the reference image, in px.
pub const WORLD: f32 = 224.0;
/// Border offset: positions live inside [BORDER, WORLD - BORDER].
pub const BORDER: f32 = 14.0;
/// Agent radius = standard deviation of its Gaussian dot.
pub const AGENT_RADIUS: f32 = 7.0;
/// Displacement per unit action per step.
pub const SPEED: f32 = 5.0;
/// x of the wall's centre line; "left" means x < WALL_CENTER.
pub const WALL_CENTER: f32 = 112.0;
/// The wall band covers x in [WALL_CENTER - WALL_HALF, WALL_CENTER + WALL_HALF].
pub const WALL_HALF: f32 = 5.0;
/// y of the door's centre.
pub const DOOR_CENTER: f32 = 49.0;
/// Half-extent of the door opening along y.
pub const DOOR_HALF: f32 = 14.0;
/// Extra tolerance around the door used by the collision rule.
pub const DOOR_MARGIN: f32 = 1.75;
/// Success when the agent is strictly closer than this to the goal.
pub const SUCCESS_RADIUS: f32 = 16.0;
/// Reset samples positions uniformly in [RESET_MIN, RESET_MAX]^2.
pub const RESET_MIN: f32 = 14.0;
pub const RESET_MAX: f32 = 209.0;
/// The expert switches from the door to the target once within this distance of the door.
pub const DOOR_REACH_TOL: f32 = 10.5;
/// Standard deviation of the expert's per-component action noise.
pub const EXPERT_NOISE_STD: f32 = 2.0;

/// Expert episodes end at success or after this many steps.
pub const EPISODE_STEPS: usize = 100;

const STATE_COLUMNS: &[StateColumn] = &[StateColumn {
    name: "proprio",
    width: 2,
}];

/// Two-Room's registry entry.
pub const SPEC: EnvSpec = EnvSpec {
    name: "two-room",
    make: || Box::new(TwoRoom::new()),
    action_dim: 2,
    policies: &[
        PolicySpec {
            name: "expert",
            make: |seed| Box::new(TwoRoomExpert::new(seed)),
        },
        PolicySpec {
            name: "random",
            make: |seed| Box::new(RandomPolicy::new(seed)),
        },
    ],
    episodes: Episodes { suite: 1000, quick: 40 },
    file_aliases: &["tworoom", "two_room", "two-room"],
    probes: &[Probe {
        name: "agent location",
        column: "proprio",
        offsets: &[0, 1],
        angle: false,
    }],
};

/// Clamp range of the agent centre: the border plus one radius.
const POS_MIN: f32 = BORDER + AGENT_RADIUS;
const POS_MAX: f32 = WORLD - BORDER - AGENT_RADIUS;
/// Where the wall rule puts an agent that tried to enter the band outside the door.
const STOP_LEFT: f32 = WALL_CENTER - WALL_HALF - AGENT_RADIUS - 0.5;
const STOP_RIGHT: f32 = WALL_CENTER + WALL_HALF + AGENT_RADIUS + 0.5;

/// The Two-Room environment. State = agent position (x, y); goal = target position.
#[derive(Debug, Clone)]
pub struct TwoRoom {
    agent: [f32; 2],
    target: [f32; 2],
}

impl Default for TwoRoom {
    fn default() -> Self {
        Self::new()
    }
}

impl TwoRoom {
    pub fn new() -> Self {
        TwoRoom {
            agent: [56.0, 112.0],
            target: [168.0, 112.0],
        }
    }

    pub fn agent(&self) -> [f32; 2] {
        self.agent
    }

    pub fn target(&self) -> [f32; 2] {
        self.target
    }

    /// The y-test of the collision rule: is `y` inside the door opening (with margin)?
    pub fn in_door(y: f32) -> bool {
        (DOOR_CENTER - DOOR_HALF - DOOR_MARGIN..=DOOR_CENTER + DOOR_HALF + DOOR_MARGIN).contains(&y)
    }

    /// Whether a reset position lies in the band the agent may not start in.
    pub fn in_wall_band(x: f32) -> bool {
        (WALL_CENTER - WALL_HALF - AGENT_RADIUS..=WALL_CENTER + WALL_HALF + AGENT_RADIUS).contains(&x)
    }

    /// One kinematic update, exactly as docs/model.md §4: clip, move, clamp to the border, then the
    /// wall rule (a position test on the new point, not a swept test).
    pub fn next_position(p: [f32; 2], action: [f32; 2]) -> [f32; 2] {
        let a = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        let mut x = (p[0] + a[0] * SPEED).clamp(POS_MIN, POS_MAX);
        let y = (p[1] + a[1] * SPEED).clamp(POS_MIN, POS_MAX);
        let started_left = p[0] < WALL_CENTER;
        if started_left {
            if x > WALL_CENTER - WALL_HALF - AGENT_RADIUS && !Self::in_door(y) {
                x = STOP_LEFT;
            }
        } else if x < WALL_CENTER + WALL_HALF + AGENT_RADIUS && !Self::in_door(y) {
            x = STOP_RIGHT;
        }
        [x, y]
    }

    fn distance(a: &[f32], b: &[f32]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }
}

impl Env for TwoRoom {
    fn name(&self) -> &'static str {
        "two-room"
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn state_columns(&self) -> &'static [StateColumn] {
        STATE_COLUMNS
    }

    fn max_episode_steps(&self) -> usize {
        EPISODE_STEPS
    }

    fn reset(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        loop {
            let p = [
                rng.random_range(RESET_MIN..=RESET_MAX),
                rng.random_range(RESET_MIN..=RESET_MAX),
            ];
            if !Self::in_wall_band(p[0]) {
                self.agent = p;
                break;
            }
        }
        self.target = [
            rng.random_range(RESET_MIN..=RESET_MAX),
            rng.random_range(RESET_MIN..=RESET_MAX),
        ];
    }

    fn state(&self) -> Vec<f32> {
        self.agent.to_vec()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError> {
        check_state("two-room", state, 2, "state")?;
        self.agent = [state[0], state[1]];
        Ok(())
    }

    fn goal_state(&self) -> Vec<f32> {
        self.target.to_vec()
    }

    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError> {
        check_state("two-room", goal, 2, "goal state")?;
        self.target = [goal[0], goal[1]];
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        check_action("two-room", action, 2)?;
        self.agent = Self::next_position(self.agent, [action[0], action[1]]);
        Ok(StepInfo {
            success: self.is_success(&self.agent, &self.target),
        })
    }

    fn render_into(&self, img: &mut RgbImage) {
        render(self.agent, img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        Self::distance(state, goal_state) < SUCCESS_RADIUS
    }
}

// ---------------------------------------------------------------- rendering

/// Is the 224-px reference pixel (column `c`, row `r`) black (border line or wall)?
fn wall_pixel(c: usize, r: usize) -> bool {
    let border_line = |i: usize| (10..=13).contains(&i) || (210..=213).contains(&i);
    let wall = (107..=117).contains(&c) && !(35..=63).contains(&r);
    border_line(c) || border_line(r) || wall
}

/// Rendered static backgrounds by (width, height).
type BackgroundCache = HashMap<(usize, usize), Arc<Vec<u8>>>;

/// Overlap of output pixel `i` (spanning `[i*s, (i+1)*s)` in world units) with each world
/// pixel cell `[k, k+1)`, as (first cell, weights).
fn cell_weights(i: usize, s: f64) -> (usize, Vec<f64>) {
    let (lo, hi) = (i as f64 * s, (i + 1) as f64 * s);
    let first = lo.floor() as usize;
    let last = ((hi.ceil() as usize).max(first + 1)).min(WORLD as usize);
    let w = (first..last)
        .map(|k| (hi.min(k as f64 + 1.0) - lo.max(k as f64)).max(0.0))
        .collect();
    (first, w)
}

/// The static picture (white floor, black border and wall) at `width` x `height`: each
/// pixel's grey level is the exact share of its area that the walls cover, so 224 px is the
/// reference bitmap and smaller sizes are the same picture at their scale. Cached per size.
fn background(width: usize, height: usize) -> Arc<Vec<u8>> {
    static CACHE: OnceLock<Mutex<BackgroundCache>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(bg) = cache.lock().expect("background cache").get(&(width, height)) {
        return bg.clone();
    }
    let (sx, sy) = (WORLD as f64 / width as f64, WORLD as f64 / height as f64);
    let cols: Vec<_> = (0..width).map(|j| cell_weights(j, sx)).collect();
    let mut data = vec![0u8; width * height * 3];
    for i in 0..height {
        let (r0, wy) = cell_weights(i, sy);
        for (j, (c0, wx)) in cols.iter().enumerate() {
            let mut covered = 0.0;
            for (dr, wr) in wy.iter().enumerate() {
                for (dc, wc) in wx.iter().enumerate() {
                    if wall_pixel(c0 + dc, r0 + dr) {
                        covered += wr * wc;
                    }
                }
            }
            let v = (255.0 * (1.0 - covered / (sx * sy))).round().clamp(0.0, 255.0) as u8;
            data[(i * width + j) * 3..][..3].fill(v);
        }
    }
    let bg = Arc::new(data);
    cache
        .lock()
        .expect("background cache")
        .insert((width, height), bg.clone());
    bg
}

/// Draws the agent's red Gaussian dot (peak alpha 1 at the nearest pixel) over the
/// background, blending in f32 and truncating to u8 like the reference. Beyond 6 sigma the
/// alpha no longer changes an 8-bit value, so only that window is touched.
fn render(agent: [f32; 2], img: &mut RgbImage) {
    let (w, h) = (img.width, img.height);
    if w == 0 || h == 0 {
        return;
    }
    img.data.copy_from_slice(&background(w, h));
    let (sx, sy) = (WORLD / w as f32, WORLD / h as f32);
    // Pixel centre of output index i, in world coordinates (equals i at 224 px).
    let cx = |j: usize| (j as f32 + 0.5) * sx - 0.5;
    let cy = |i: usize| (i as f32 + 0.5) * sy - 0.5;
    let inv = 1.0 / (2.0 * AGENT_RADIUS * AGENT_RADIUS);
    let nearest = |p: f32, s: f32, n: usize| (((p + 0.5) / s - 0.5).round().clamp(0.0, (n - 1) as f32)) as usize;
    let (nj, ni) = (nearest(agent[0], sx, w), nearest(agent[1], sy, h));
    let peak = (-((cx(nj) - agent[0]).powi(2) + (cy(ni) - agent[1]).powi(2)) * inv).exp();
    let reach = 6.0 * AGENT_RADIUS;
    let range = |p: f32, s: f32, n: usize| {
        let lo = (((p - reach + 0.5) / s - 0.5).floor().max(0.0)) as usize;
        let hi = ((((p + reach + 0.5) / s - 0.5).ceil()) as isize).clamp(-1, n as isize - 1);
        lo..=(hi.max(0) as usize)
    };
    for i in range(agent[1], sy, h) {
        let dy2 = (cy(i) - agent[1]).powi(2);
        for j in range(agent[0], sx, w) {
            let mut a = (-((cx(j) - agent[0]).powi(2) + dy2) * inv).exp();
            if peak > 0.0 {
                a = (a / peak).clamp(0.0, 1.0);
            }
            let px = &mut img.data[(i * w + j) * 3..][..3];
            px[0] = (px[0] as f32 * (1.0 - a) + 255.0 * a) as u8;
            px[1] = (px[1] as f32 * (1.0 - a)) as u8;
            px[2] = (px[2] as f32 * (1.0 - a)) as u8;
        }
    }
}

// ---------------------------------------------------------------- expert policy

/// The noisy expert of docs/model.md §4: head for the door centre while the target is in the other
/// room and the door is farther than [`DOOR_REACH_TOL`], otherwise for the target; unit
/// direction plus N(0, 2^2) noise per component, clipped to [-1, 1].
pub struct TwoRoomExpert {
    rng: ChaCha8Rng,
    noise: Normal<f32>,
}

impl TwoRoomExpert {
    pub fn new(seed: u64) -> Self {
        TwoRoomExpert {
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: Normal::new(0.0, EXPERT_NOISE_STD).expect("valid std"),
        }
    }

    /// The noise-free unit direction the expert heads in.
    pub fn direction(agent: [f32; 2], target: [f32; 2]) -> [f32; 2] {
        let other_room = (agent[0] > WALL_CENTER) != (target[0] > WALL_CENTER);
        let door = [WALL_CENTER, DOOR_CENTER];
        let waypoint = if other_room && TwoRoom::distance(&door, &agent) > DOOR_REACH_TOL {
            door
        } else {
            target
        };
        let d = [waypoint[0] - agent[0], waypoint[1] - agent[1]];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
        if n > 1e-8 { [d[0] / n, d[1] / n] } else { [0.0, 0.0] }
    }
}

impl Policy for TwoRoomExpert {
    fn begin_episode(&mut self, _env: &dyn Env, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe4_9e27);
    }

    fn act(&mut self, env: &dyn Env) -> Vec<f32> {
        let (s, g) = (env.state(), env.goal_state());
        let d = Self::direction([s[0], s[1]], [g[0], g[1]]);
        d.iter()
            .map(|v| (v + self.noise.sample(&mut self.rng)).clamp(-1.0, 1.0))
            .collect()
    }
}

#[cfg(test)]
mod tests;
