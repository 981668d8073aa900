//! OGBench's `cube-single` stepped by MuJoCo itself: the UR5e arm with its Robotiq 2F-85
//! gripper, one 4 cm cube and its target marker, as stable-worldmodel's `swm/OGBCube-v0`
//! composes them (exported by `scripts/mujoco-scenes`, never hand-copied), driven by OGBench's
//! own end-effector control.
//!
//! One env step is OGBench's: the 5-D action in [-1, 1] (position delta up to 5 cm per axis,
//! yaw delta up to 0.3 rad, gripper opening delta) becomes a target pinch pose clipped to the
//! workspace, differential IK turns it into joint targets for the arm's PD actuators, the
//! gripper target is 255 x the opening, and MuJoCo runs 25 steps of 2 ms
//! (`mj_step`, then `mj_rnePostConstraint` for the contact forces the gripper-contact reading
//! uses). Success is the cube's centre within 4 cm of the target's.
//!
//! State (54 floats, one dataset column per block): `qpos` (21: arm 6, gripper 8, cube 7),
//! `qvel` (20), `target` (the marker's position and quaternion, 7) and `proprio` (effector
//! position 3, effector yaw, gripper opening, gripper contact). `set_state` restores the first
//! three as stable-worldmodel's `reset(options={"state": ...})` does (a reset, then qpos and
//! qvel, then `mj_forward`); `proprio` is derived and ignored there.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::diff_ik::{ARM_DOF, DiffIk};
use super::lie::{Se3, So3};
use super::render::SceneRenderer;
use crate::{Env, EnvError, RgbImage, StateColumn, StepInfo, check_action, check_state};

const NAME: &str = "cube";
/// The scene's file name under [`super::scenes_dir`].
pub const SCENE: &str = "cube-single";
/// Physics steps of 2 ms per env step (OGBench's 0.05 s control period).
pub const PHYSICS_STEPS: usize = 25;
/// Steps per collected episode.
pub const EPISODE_STEPS: usize = 200;
/// Success radius (m) between the cube's centre and the target's (the same test as the
/// native Cube's).
pub const SUCCESS_RADIUS: f64 = crate::cube::SUCCESS_RADIUS;
/// The action's scale: metres per unit of position, radians per unit of yaw, opening per unit.
pub const ACTION_RANGE: [f64; 5] = [0.05, 0.05, 0.05, 0.3, 1.0];
/// Where the pinch point may be commanded (m): `[min, max]`.
pub const WORKSPACE: [[f64; 3]; 2] = [[0.25, -0.35, 0.02], [0.6, 0.35, 0.35]];
/// The box OGBench's oracle draws its final effector positions from (m).
pub const ARM_BOX: [[f64; 3]; 2] = [[0.25, -0.35, 0.20], [0.6, 0.35, 0.35]];
/// Where cubes start and targets are drawn (m, xy).
pub const OBJECT_BOX: [[f64; 2]; 2] = [[0.3, -0.3], [0.55, 0.3]];
/// stable-worldmodel's effector start (the arm box's centre: its `ee_start_position` is not
/// among the variations sampled by default).
pub const EFFECTOR_START: [f64; 3] = [0.425, 0.0, 0.275];
/// The arm's home joint angles, the IK's starting point at reset.
pub const HOME_QPOS: [f64; ARM_DOF] = [-PI / 2.0, -PI / 2.0, PI / 2.0, -PI / 2.0, -PI / 2.0, 0.0];
/// Height of a resting cube's centre (m).
pub const CUBE_Z: f64 = 0.02;

const NQ: usize = 21;
const NV: usize = 20;
/// Offsets of the state's blocks.
pub const QVEL: usize = NQ;
pub const TARGET: usize = NQ + NV;
pub const PROPRIO: usize = TARGET + 7;
pub const STATE_DIM: usize = PROPRIO + 6;
/// Where the cube's position starts in the state (its free joint's qpos).
pub const CUBE_POS: usize = 14;
const STATE_COLUMNS: &[StateColumn] = &[
    StateColumn {
        name: "qpos",
        width: NQ,
    },
    StateColumn {
        name: "qvel",
        width: NV,
    },
    StateColumn {
        name: "target",
        width: 7,
    },
    StateColumn {
        name: "proprio",
        width: 6,
    },
];

/// The camera stable-worldmodel's Cube renders its frames from.
pub const CAMERA: &str = "front_pixels";

/// The effector pointing down: OGBench's rest orientation of the pinch frame.
const DOWN: So3 = So3([0.0, 1.0, 0.0, 0.0]);

/// Model indices resolved once by name.
struct Ids {
    arm_qpos: [usize; ARM_DOF],
    arm_actuators: [usize; ARM_DOF],
    gripper_actuator: usize,
    /// The right driver joint, whose angle / 0.8 is the gripper's opening.
    driver_qpos: usize,
    pinch_site: usize,
    right_pad: usize,
    cube_qpos: usize,
    target_mocap: usize,
}

impl Ids {
    fn resolve(model: &MjModel, path: &Path) -> Result<Self, EnvError> {
        let find = |kind: MjtObjBase, name: &str| {
            model.name_to_id(kind, name).ok_or_else(|| EnvError::Scene {
                path: path.display().to_string(),
                reason: format!("not OGBench's cube-single (no '{name}')"),
            })
        };
        let qpos_of = |name: &str| -> Result<usize, EnvError> {
            Ok(model.jnt_qposadr()[find(MjtObjBase::mjOBJ_JOINT, name)?] as usize)
        };
        let arm = [
            "shoulder_pan",
            "shoulder_lift",
            "elbow",
            "wrist_1",
            "wrist_2",
            "wrist_3",
        ];
        let mut arm_qpos = [0; ARM_DOF];
        let mut arm_actuators = [0; ARM_DOF];
        for (i, joint) in arm.iter().enumerate() {
            arm_qpos[i] = qpos_of(&format!("ur5e/{joint}_joint"))?;
            arm_actuators[i] = find(MjtObjBase::mjOBJ_ACTUATOR, &format!("ur5e/{joint}"))?;
        }
        let target_body = find(MjtObjBase::mjOBJ_BODY, "object_target_0")?;
        let target_mocap = usize::try_from(model.body_mocapid()[target_body]).map_err(|_| EnvError::Scene {
            path: path.display().to_string(),
            reason: "the target 'object_target_0' is not a mocap body".into(),
        })?;
        Ok(Ids {
            arm_qpos,
            arm_actuators,
            gripper_actuator: find(MjtObjBase::mjOBJ_ACTUATOR, "ur5e/robotiq/fingers_actuator")?,
            driver_qpos: qpos_of("ur5e/robotiq/right_driver_joint")?,
            pinch_site: find(MjtObjBase::mjOBJ_SITE, "ur5e/robotiq/pinch")?,
            right_pad: find(MjtObjBase::mjOBJ_BODY, "ur5e/robotiq/right_pad")?,
            cube_qpos: qpos_of("object_joint_0")?,
            target_mocap,
        })
    }
}

/// The robot's reading of itself, OGBench's `proprio/*` observations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proprio {
    pub effector_pos: [f64; 3],
    pub effector_yaw: f64,
    /// 0 open .. 1 closed.
    pub gripper_opening: f64,
    /// The right pad's external force / 50 N, clipped to [0, 1].
    pub gripper_contact: f64,
}

/// The MuJoCo Cube.
pub struct CubeMj {
    data: MjData<Box<MjModel>>,
    ik: DiffIk,
    ids: Ids,
    /// The attachment site in the pinch frame (fixed by the gripper's mounting).
    pinch_to_attach: Se3,
    goal: Vec<f32>,
    dir: PathBuf,
    renderer: Arc<SceneRenderer>,
}

/// One renderer per scenes directory for the whole process: building one simplifies the arm's
/// meshes (~150 ms), and `collect` builds an env per episode.
fn shared_renderer(dir: &Path, model: &MjModel) -> Result<Arc<SceneRenderer>, EnvError> {
    static RENDERERS: OnceLock<Mutex<HashMap<PathBuf, Arc<SceneRenderer>>>> = OnceLock::new();
    let mut cache = RENDERERS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(r) = cache.get(dir) {
        return Ok(r.clone());
    }
    let r = Arc::new(SceneRenderer::new(model, CAMERA)?);
    cache.insert(dir.to_path_buf(), r.clone());
    Ok(r)
}

impl CubeMj {
    /// Loads the exported scene and the IK arm from [`super::scenes_dir`].
    pub fn new() -> Result<Self, EnvError> {
        Self::from_dir(&super::scenes_dir())
    }

    /// [`CubeMj::new`] with the scenes read from `dir`.
    pub fn from_dir(dir: &Path) -> Result<Self, EnvError> {
        let path = dir.join(format!("{SCENE}.mjb"));
        let model = Box::new(super::load_scene(dir, SCENE)?);
        let (nq, nv, nu) = (
            model.ffi().nq as usize,
            model.ffi().nv as usize,
            model.ffi().nu as usize,
        );
        if (nq, nv, nu) != (NQ, NV, 7) {
            return Err(EnvError::Scene {
                path: path.display().to_string(),
                reason: format!("not OGBench's cube-single (nq {nq}, nv {nv}, nu {nu}; expected {NQ}, {NV}, 7)"),
            });
        }
        let ids = Ids::resolve(&model, &path)?;
        let renderer = shared_renderer(dir, &model)?;
        let attach = model
            .name_to_id(MjtObjBase::mjOBJ_SITE, "ur5e/attachment_site")
            .ok_or_else(|| EnvError::Scene {
                path: path.display().to_string(),
                reason: "not OGBench's cube-single (no 'ur5e/attachment_site')".into(),
            })?;
        let mut data = MjData::new(model);
        data.reset();
        data.forward();
        let pose = |site: usize| Se3 {
            rotation: So3::from_matrix(&data.site_xmat()[site]),
            translation: data.site_xpos()[site],
        };
        let pinch_to_attach = pose(ids.pinch_site).inverse().mul(&pose(attach));
        let mut env = CubeMj {
            data,
            ik: DiffIk::from_dir(dir)?,
            ids,
            pinch_to_attach,
            goal: Vec::new(),
            dir: dir.to_path_buf(),
            renderer,
        };
        env.reset(0);
        Ok(env)
    }

    /// The directory the scenes were read from.
    pub fn scenes_dir(&self) -> &Path {
        &self.dir
    }

    /// The MuJoCo data, for checks against the original and for rendering.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// qpos, qvel and the target's position and quaternion, in full precision.
    pub fn state_f64(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(PROPRIO);
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s.extend_from_slice(&self.data.mocap_pos()[self.ids.target_mocap]);
        s.extend_from_slice(&self.data.mocap_quat()[self.ids.target_mocap]);
        s
    }

    /// Restores qpos, qvel and the target (the first [`PROPRIO`] values of a state) as
    /// stable-worldmodel's reset with a state does: MuJoCo's reset (zero warm start and
    /// controls), the values, then `mj_forward`.
    pub fn set_state_f64(&mut self, s: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&s[..NQ]);
        self.data.qvel_mut().copy_from_slice(&s[QVEL..TARGET]);
        self.set_target(
            s[TARGET..TARGET + 3].try_into().unwrap(),
            So3(s[TARGET + 3..PROPRIO].try_into().unwrap()),
        );
        self.data.forward();
    }

    fn set_target(&mut self, pos: [f64; 3], quat: So3) {
        let m = self.ids.target_mocap;
        self.data.mocap_pos_mut()[m] = pos;
        self.data.mocap_quat_mut()[m] = quat.0;
    }

    /// The effector, gripper and contact readings OGBench's observations and oracle use.
    pub fn proprio(&self) -> Proprio {
        let site = self.ids.pinch_site;
        let force = self.data.cfrc_ext()[self.ids.right_pad];
        Proprio {
            effector_pos: self.data.site_xpos()[site],
            effector_yaw: So3::from_matrix(&self.data.site_xmat()[site]).yaw(),
            gripper_opening: (self.data.qpos()[self.ids.driver_qpos] / 0.8).clamp(0.0, 1.0),
            gripper_contact: (force.iter().map(|f| f * f).sum::<f64>().sqrt() / 50.0).clamp(0.0, 1.0),
        }
    }

    /// The cube's centre and the target's.
    pub fn cube_and_target(&self) -> ([f64; 3], [f64; 3]) {
        let c = self.ids.cube_qpos;
        let q = self.data.qpos();
        ([q[c], q[c + 1], q[c + 2]], self.data.mocap_pos()[self.ids.target_mocap])
    }

    /// OGBench's `set_control`: the action's pinch-pose target, through IK, into the actuators.
    ///
    /// The action is unnormalised as numpy does it for a float32 action: `0.5 * (a + 1)` in
    /// single precision, then scaled in double.
    pub fn set_control(&mut self, action: &[f32; 5]) {
        let a: [f64; 5] = std::array::from_fn(|i| {
            ((0.5f32 * (action[i] + 1.0)) as f64) * (ACTION_RANGE[i] + ACTION_RANGE[i]) - ACTION_RANGE[i]
        });
        let p = self.proprio();
        let mut target_pos: [f64; 3] = std::array::from_fn(|i| p.effector_pos[i] + a[i]);
        let turned = So3::from_z(a[3]).mul(&So3::from_z(p.effector_yaw)).mul(&DOWN.inverse());
        for (i, t) in target_pos.iter_mut().enumerate() {
            *t = t.clamp(WORKSPACE[0][i], WORKSPACE[1][i]);
        }
        let yaw = turned.yaw().clamp(-PI, PI);
        let pinch = Se3 {
            rotation: So3::from_z(yaw).mul(&DOWN),
            translation: target_pos,
        };
        let attach = pinch.mul(&self.pinch_to_attach);
        let q = self.arm_qpos();
        let joints = self.ik.solve(attach.translation, attach.rotation, &q);
        let opening = (p.gripper_opening + a[4]).clamp(0.0, 1.0);
        let ctrl = self.data.ctrl_mut();
        for (i, &act) in self.ids.arm_actuators.iter().enumerate() {
            ctrl[act] = joints[i];
        }
        ctrl[self.ids.gripper_actuator] = 255.0 * opening;
    }

    fn arm_qpos(&self) -> [f64; ARM_DOF] {
        std::array::from_fn(|i| self.data.qpos()[self.ids.arm_qpos[i]])
    }

    /// The physics of one env step after the controls are set.
    pub fn advance(&mut self) {
        for _ in 0..PHYSICS_STEPS {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    /// stable-worldmodel's data-collection reset of the arm: the home pose, then IK to the
    /// effector start with a uniform yaw, pointing down.
    fn initialize_arm(&mut self, yaw: f64) {
        for (i, &adr) in self.ids.arm_qpos.iter().enumerate() {
            self.data.qpos_mut()[adr] = HOME_QPOS[i];
        }
        self.data.kinematics();
        let pinch = Se3 {
            rotation: So3::from_z(yaw).mul(&DOWN),
            translation: EFFECTOR_START,
        };
        let attach = pinch.mul(&self.pinch_to_attach);
        let joints = self.ik.solve(attach.translation, attach.rotation, &HOME_QPOS);
        for (i, &adr) in self.ids.arm_qpos.iter().enumerate() {
            self.data.qpos_mut()[adr] = joints[i];
        }
        self.data.forward();
    }

    fn full_state(&self) -> Vec<f32> {
        let mut s: Vec<f32> = self.state_f64().iter().map(|&v| v as f32).collect();
        let p = self.proprio();
        s.extend(p.effector_pos.iter().map(|&v| v as f32));
        s.extend([
            p.effector_yaw as f32,
            p.gripper_opening as f32,
            p.gripper_contact as f32,
        ]);
        s
    }
}

/// The cube's centre within [`SUCCESS_RADIUS`] of the goal state's cube (orientation ignored).
pub fn cube_success(state: &[f32], goal: &[f32]) -> bool {
    crate::cube::cube_within_radius(state, goal, CUBE_POS)
}

impl Env for CubeMj {
    fn name(&self) -> &'static str {
        NAME
    }

    fn simulator(&self) -> &'static str {
        crate::MUJOCO
    }

    fn action_dim(&self) -> usize {
        5
    }

    fn state_columns(&self) -> &'static [StateColumn] {
        STATE_COLUMNS
    }

    fn max_episode_steps(&self) -> usize {
        EPISODE_STEPS
    }

    /// stable-worldmodel's data-collection reset with its default variations: the arm at the
    /// effector start with a uniform yaw, the cube resting upright, xy uniform in the object
    /// box, yaw uniform; the target likewise. The goal state is the start with the cube at the
    /// target.
    fn reset(&mut self, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let arm_yaw = rng.random_range(-PI..PI);
        let mut xy = || {
            [
                rng.random_range(OBJECT_BOX[0][0]..OBJECT_BOX[1][0]),
                rng.random_range(OBJECT_BOX[0][1]..OBJECT_BOX[1][1]),
            ]
        };
        let (start, goal) = (xy(), xy());
        let (start_yaw, goal_yaw) = (rng.random_range(0.0..2.0 * PI), rng.random_range(0.0..2.0 * PI));
        self.data.reset();
        self.data.forward();
        self.initialize_arm(arm_yaw);
        let c = self.ids.cube_qpos;
        let q = self.data.qpos_mut();
        q[c..c + 3].copy_from_slice(&[start[0], start[1], CUBE_Z]);
        q[c + 3..c + 7].copy_from_slice(&So3::from_z(start_yaw).0);
        let goal_quat = So3::from_z(goal_yaw);
        self.set_target([goal[0], goal[1], CUBE_Z], goal_quat);
        self.data.forward();
        let mut g = self.full_state();
        g[CUBE_POS..CUBE_POS + 3].copy_from_slice(&[goal[0] as f32, goal[1] as f32, CUBE_Z as f32]);
        g.splice(CUBE_POS + 3..CUBE_POS + 7, goal_quat.0.iter().map(|&v| v as f32));
        for v in &mut g[QVEL + CUBE_POS..QVEL + CUBE_POS + 6] {
            *v = 0.0;
        }
        self.goal = g;
    }

    fn state(&self) -> Vec<f32> {
        self.full_state()
    }

    fn set_state(&mut self, state: &[f32]) -> Result<(), EnvError> {
        check_state(NAME, state, STATE_DIM, "state")?;
        let s: Vec<f64> = state[..PROPRIO].iter().map(|&v| v as f64).collect();
        self.set_state_f64(&s);
        Ok(())
    }

    fn goal_state(&self) -> Vec<f32> {
        self.goal.clone()
    }

    /// The goal's cube becomes the target marker, as the original's task goal sets it.
    fn set_goal_state(&mut self, goal: &[f32]) -> Result<(), EnvError> {
        check_state(NAME, goal, STATE_DIM, "goal state")?;
        let f = |i: usize| goal[i] as f64;
        self.set_target(
            [f(CUBE_POS), f(CUBE_POS + 1), f(CUBE_POS + 2)],
            So3(std::array::from_fn(|i| f(CUBE_POS + 3 + i))),
        );
        self.data.forward();
        self.goal = goal.to_vec();
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> Result<StepInfo, EnvError> {
        check_action(NAME, action, 5)?;
        let a: [f32; 5] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.set_control(&a);
        self.advance();
        let (cube, target) = self.cube_and_target();
        let d2: f64 = (0..3).map(|i| (cube[i] - target[i]).powi(2)).sum();
        Ok(StepInfo {
            success: d2.sqrt() <= SUCCESS_RADIUS,
        })
    }

    /// The front camera's frame, drawn by fastlewm's rasteriser from MuJoCo's geometry
    /// ([`SceneRenderer`]; no OpenGL needed).
    fn render_into(&self, img: &mut RgbImage) {
        self.renderer.draw(self.data.model(), &self.data, img);
    }

    fn is_success(&self, state: &[f32], goal_state: &[f32]) -> bool {
        if state.len() != STATE_DIM || goal_state.len() != STATE_DIM {
            return false;
        }
        cube_success(state, goal_state)
    }
}
