//! The MuJoCo backend (feature `mujoco`) against the originals, on the same MuJoCo 3.17.0:
//! episodes played by our MuJoCo Reacher are replayed from the same start states in
//! stable-worldmodel's own `swm/ReacherDMControl-v0` (`scripts/replay_reference.py`), and the
//! states must agree within 1e-6 over 50 steps, and stay within it over the whole 200-step
//! episode, the wrist's joint limit included (docs/mujoco.md).
//!
//! Needs the exported scenes (`bash scripts/mujoco-scenes`) and the project's Python; skipped
//! with a notice without them, a failure under CI.
#![cfg(feature = "mujoco")]

use std::path::Path;

use fastlewm_env::mujoco::cube::CubeMj;
use fastlewm_env::mujoco::cube_oracle::CubeMjOracle;
use fastlewm_env::mujoco::reacher::ReacherMj;
use fastlewm_env::{Env, EnvError, Policy, RandomPolicy, make_policy};
use mujoco_rs::prelude::MjData;
use serde_json::{Value, json};

/// What was built from a scene, or None (with a notice; a failure under CI) where the scenes
/// are not exported.
fn from_scene<T>(made: Result<T, EnvError>) -> Option<T> {
    match made {
        Ok(env) => Some(env),
        Err(e) if fastlewm_testkit::in_ci() => panic!("{e}"),
        Err(e) => {
            eprintln!("skipped: {e}");
            None
        }
    }
}

struct Played {
    start: Vec<f32>,
    actions: Vec<Vec<f32>>,
    states: Vec<[f64; 4]>,
}

fn play(env: &mut ReacherMj, episodes: u64, steps: usize) -> Vec<Played> {
    let mut policy = make_policy("reacher", "random", 7).unwrap();
    (0..episodes)
        .map(|e| {
            env.reset(1000 + e);
            // Started again from the f32 form that the original receives.
            let start = env.state();
            env.set_state(&start).unwrap();
            policy.begin_episode(env, 1000 + e);
            let mut states = vec![env.state_f64()];
            let mut actions = Vec::new();
            for _ in 0..steps {
                let a = policy.act(env);
                env.step(&a).unwrap();
                states.push(env.state_f64());
                actions.push(a);
            }
            Played { start, actions, states }
        })
        .collect()
}

#[test]
fn mujoco_reacher_replays_in_stable_worldmodel() {
    let Some(mut env) = from_scene(ReacherMj::new()) else {
        return;
    };
    let played = play(&mut env, 10, 200);
    let job = json!({
        "env": "reacher-swm",
        "episodes": played.iter().map(|p| json!({"start": p.start, "actions": p.actions})).collect::<Vec<_>>(),
    });
    let Some(out) = original("import stable_worldmodel, dm_control, mujoco", "dm_control", job) else {
        return;
    };
    eprintln!("reacher (MuJoCo): replayed in {}", out["versions"]);
    let theirs: Vec<Vec<Vec<f64>>> = out["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|ep| ep.as_array().unwrap().iter().map(floats).collect())
        .collect();
    let worst = |steps: usize| {
        let mut w = [0.0f64; 4];
        for (p, t) in played.iter().zip(&theirs) {
            assert_eq!(p.states.len(), t.len());
            for (a, b) in p.states.iter().zip(t).take(steps + 1) {
                for i in 0..4 {
                    w[i] = w[i].max((a[i] - b[i]).abs());
                }
            }
        }
        w
    };
    for steps in [50, 200] {
        eprintln!(
            "reacher (MuJoCo): worst |ours - original| over {steps} steps (qpos, qvel): {:?}",
            worst(steps)
        );
    }
    // The wrist's limit (+-160 deg, a soft constraint) is reached in some episodes, so the
    // constraint solver is compared too.
    let limit = 160f64.to_radians() - 0.05;
    let at_limit = played
        .iter()
        .filter(|p| p.states.iter().any(|s| s[1].abs() > limit))
        .count();
    eprintln!(
        "reacher (MuJoCo): {at_limit} of {} episodes reach the wrist limit",
        played.len()
    );
    assert!(worst(50).iter().all(|&d| d < 1e-6), "{:?}", worst(50));
    assert!(worst(200).iter().all(|&d| d < 1e-6), "{:?}", worst(200));
    assert!(at_limit > 0, "no episode reached the wrist limit");
}

/// OGBench's cube-single scene as exported, stepped by our MuJoCo with the controls the
/// original's controller chose: from the same full integration state, the same qpos and qvel.
/// (The scene and the stepping; the controller itself is the original's here.)
#[test]
fn cube_single_scene_steps_as_the_original() {
    let dir = fastlewm_env::mujoco::scenes_dir();
    let Some(model) = from_scene(fastlewm_env::mujoco::load_scene(&dir, "cube-single")) else {
        return;
    };
    let job = json!({"env": "cube-physics", "seeds": [0, 1, 2, 3], "steps": 50});
    let Some(out) = original("import stable_worldmodel, ogbench, mujoco", "OGBench", job) else {
        return;
    };
    eprintln!("cube-single (MuJoCo): original {}", out["versions"]);
    let spec = out["spec"].as_u64().unwrap() as u32;
    let n_steps = out["n_steps"].as_u64().unwrap() as usize;
    let mut worst = 0.0f64;
    for ep in out["episodes"].as_array().unwrap() {
        let state = floats(&ep["state"]);
        let mut data = MjData::new(&model);
        data.set_state(&state, spec).unwrap();
        for (ctrl, theirs) in ep["controls"]
            .as_array()
            .unwrap()
            .iter()
            .zip(ep["states"].as_array().unwrap())
        {
            data.ctrl_mut().copy_from_slice(&floats(ctrl));
            for _ in 0..n_steps {
                data.step();
            }
            let theirs = floats(theirs);
            let ours: Vec<f64> = data.qpos().iter().chain(data.qvel()).copied().collect();
            assert_eq!(ours.len(), theirs.len());
            for (a, b) in ours.iter().zip(&theirs) {
                worst = worst.max((a - b).abs());
            }
        }
    }
    eprintln!("cube-single (MuJoCo): worst |ours - original| of qpos and qvel over 50 env steps: {worst:e}");
    assert!(worst < 1e-6, "{worst:e}");
}

/// Episodes of our MuJoCo Cube (OGBench's controller ported, our reset), replayed from the
/// same qpos, qvel and target in stable-worldmodel's own `swm/OGBCube-v0` with the same
/// float32 actions: the controls its controller sets, the states and the contact readings.
/// Half the episodes are driven by the oracle (grasps: contacts between pads and cube), half by
/// uniform random actions.
#[test]
fn mujoco_cube_replays_in_stable_worldmodel() {
    let Some(mut env) = from_scene(CubeMj::new()) else {
        return;
    };
    const STEPS: usize = 50;
    let mut played = Vec::new();
    for (e, policy) in ["oracle", "oracle", "random", "random"].iter().enumerate() {
        let mut policy = make_policy_mj(policy, 11 + e as u64);
        env.reset(2000 + e as u64);
        let start = env.state();
        env.set_state(&start).unwrap();
        policy.begin_episode(&env, 2000 + e as u64);
        let mut states = vec![qpos_qvel(&env)];
        let (mut actions, mut controls, mut contacts) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..STEPS {
            let a = policy.act(&env);
            env.step(&a).unwrap();
            states.push(qpos_qvel(&env));
            controls.push(env.data().ctrl().to_vec());
            contacts.push(env.proprio().gripper_contact);
            actions.push(a);
        }
        let start_bits: Vec<u64> = env_start_bits(&start);
        played.push((start_bits, actions, states, controls, contacts));
    }
    let job = json!({
        "env": "cube-swm",
        "episodes": played.iter().map(|p| json!({"start": p.0, "actions": p.1})).collect::<Vec<_>>(),
    });
    let Some(out) = original("import stable_worldmodel, ogbench, mujoco", "OGBench", job) else {
        return;
    };
    eprintln!("cube (MuJoCo): replayed in {}", out["versions"]);
    let (mut worst_state, mut worst_ctrl, mut worst_contact, mut touched) = (0.0f64, 0.0f64, 0.0f64, 0);
    for (p, theirs) in played.iter().zip(out["episodes"].as_array().unwrap()) {
        let t_states: Vec<Vec<f64>> = theirs["states"].as_array().unwrap().iter().map(floats).collect();
        let t_ctrl: Vec<Vec<f64>> = theirs["controls"].as_array().unwrap().iter().map(floats).collect();
        let t_contact: Vec<f64> = theirs["contacts"].as_array().unwrap().iter().flat_map(floats).collect();
        assert_eq!(t_states.len(), p.2.len());
        for (a, b) in p.2.iter().zip(&t_states) {
            worst_state = a.iter().zip(b).fold(worst_state, |w, (x, y)| w.max((x - y).abs()));
        }
        for (a, b) in p.3.iter().zip(&t_ctrl) {
            worst_ctrl = a.iter().zip(b).fold(worst_ctrl, |w, (x, y)| w.max((x - y).abs()));
        }
        for (a, b) in p.4.iter().zip(&t_contact) {
            worst_contact = worst_contact.max((a - b).abs());
        }
        touched += usize::from(p.4.iter().any(|&c| c > 0.5));
    }
    eprintln!(
        "cube (MuJoCo): worst |ours - original| over {STEPS} steps: qpos+qvel {worst_state:e}, controls {worst_ctrl:e}, gripper contact {worst_contact:e}; {touched} of {} episodes close on something",
        played.len()
    );
    assert!(worst_state < 1e-6, "{worst_state:e}");
    assert!(worst_ctrl < 1e-6, "{worst_ctrl:e}");
    assert!(worst_contact < 1e-6, "{worst_contact:e}");
    assert!(touched > 0, "no episode closed the gripper on anything");
}

fn make_policy_mj(name: &str, seed: u64) -> Box<dyn Policy> {
    match name {
        "oracle" => Box::new(CubeMjOracle::new(seed)),
        _ => Box::new(RandomPolicy::new(seed)),
    }
}

fn qpos_qvel(env: &CubeMj) -> Vec<f64> {
    env.data().qpos().iter().chain(env.data().qvel()).copied().collect()
}

/// The start the original receives: qpos, qvel and target in full precision, as bit patterns.
fn env_start_bits(start: &[f32]) -> Vec<u64> {
    let mut env = CubeMj::new().unwrap();
    env.set_state(start).unwrap();
    env.state_f64().iter().map(|v| v.to_bits()).collect()
}

/// The original's answer to `job` (`scripts/replay_reference.py`), or None where the reference
/// Python lacks `imports` or another MuJoCo than 3.17.0 (a failure under CI).
fn original(imports: &str, what: &str, job: Value) -> Option<Value> {
    let check = format!("{imports}; assert mujoco.__version__ == '3.17.0'");
    let py = fastlewm_testkit::reference_python(&check, &format!("stable-worldmodel + {what} on MuJoCo 3.17.0"))?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/replay_reference.py");
    let out = fastlewm_testkit::run_python(&py, &script, &[], job.to_string().as_bytes());
    Some(serde_json::from_str(&out).unwrap())
}

/// f64 values sent as their bit patterns (`bits` in replay_reference.py).
fn floats(v: &Value) -> Vec<f64> {
    let bits: Vec<u64> = serde_json::from_value(v.clone()).unwrap();
    bits.into_iter().map(f64::from_bits).collect()
}

#[test]
fn a_missing_or_damaged_scene_is_one_line_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("fastlewm-mujoco-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let err = ReacherMj::from_dir(&dir)
        .err()
        .expect("a missing scene must be refused")
        .to_string();
    assert!(
        err.contains("reacher.mjb") && err.contains("scripts/mujoco-scenes") && !err.contains('\n'),
        "{err}"
    );
    std::fs::write(dir.join("reacher.mjb"), b"not a model").unwrap();
    let err = ReacherMj::from_dir(&dir)
        .err()
        .expect("a damaged scene must be refused")
        .to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(err.contains("reacher.mjb") && !err.contains('\n'), "{err}");
    // MuJoCo's warning about the file went to the console, not to a log file left behind.
    assert!(!Path::new("MUJOCO_LOG.TXT").exists(), "MuJoCo wrote MUJOCO_LOG.TXT");
}
