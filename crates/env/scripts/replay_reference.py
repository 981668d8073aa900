"""Replays episodes in the original simulators, for crates/env/tests/replay_reference.rs.

Reads JSON on stdin: {"env": "pusht" | "two-room" | "reacher" | "reacher-swm", "episodes": [{"start": [...],
"goal": [...], "actions": [[...], ...]}, ...]} with states in fastlewm's layout (docs/envs-*.md),
restores each start in the original, applies the actions one env step at a time and prints
{"versions": {...}, "states": [[state after reset, after step 1, ...], ...]} in the same layout.

The originals: stable-worldmodel's `PushT` (pymunk) and `TwoRoomEnv`, dm_control's `reacher`
(MuJoCo), and stable-worldmodel's `swm/ReacherDMControl-v0` around it (for the MuJoCo backend). Needs `pip install -r scripts/python-requirements.txt` (scripts/python-env).
"""

import json
import os
import sys
from importlib.metadata import version

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MUJOCO_GL", "disable")


def replay_pusht(episodes):
    from stable_worldmodel.envs.pusht.env import PushT

    out = []
    for ep in episodes:
        env = PushT()
        options = {"state": np.array(ep["start"], dtype=np.float64), "goal_state": np.array(ep["goal"], dtype=np.float64)}
        env.reset(seed=0, options=options)
        states = [env._get_obs().tolist()]
        for a in ep["actions"]:
            obs, *_ = env.step(np.array(a, dtype=np.float64))
            states.append(obs["state"].tolist())
        out.append(states)
    return out, {"stable-worldmodel": version("stable-worldmodel"), "pymunk": version("pymunk")}


def replay_two_room(episodes):
    from stable_worldmodel.envs.two_room.env import TwoRoomEnv

    out = []
    for ep in episodes:
        env = TwoRoomEnv()
        options = {"state": np.array(ep["start"], dtype=np.float32), "target_state": np.array(ep["goal"], dtype=np.float32)}
        env.reset(seed=0, options=options)
        states = [env.agent_position.tolist()]
        for a in ep["actions"]:
            env.step(np.array(a, dtype=np.float32))
            states.append(env.agent_position.tolist())
        out.append(states)
    return out, {"stable-worldmodel": version("stable-worldmodel")}


def replay_reacher(episodes):
    from dm_control import suite

    env = suite.load("reacher", "easy")
    physics = env.physics
    # fastlewm's env step: 2 physics steps with the action held (docs/envs-pusht-reacher.md).
    out = []
    for ep in episodes:
        with physics.reset_context():
            physics.data.qpos[:] = ep["start"][:2]
            physics.data.qvel[:] = ep["start"][2:]
        states = [physics.data.qpos.tolist() + physics.data.qvel.tolist()]
        for a in ep["actions"]:
            for _ in range(2):
                physics.set_control(np.array(a, dtype=np.float64))
                physics.step()
            states.append(physics.data.qpos.tolist() + physics.data.qvel.tolist())
        out.append(states)
    return out, {"dm_control": version("dm_control"), "mujoco": version("mujoco")}


def bits(x):
    """float64 values as their bit patterns, for an exact JSON round trip."""
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64).tolist()


def replay_reacher_swm(episodes):
    """stable-worldmodel's own `swm/ReacherDMControl-v0` (its env step repeats the action twice),
    started from each episode's state through its `reset(options={"state": ...})`; states as
    bit patterns (`bits`)."""
    import gymnasium as gym
    import stable_worldmodel  # noqa: F401

    env = gym.make("swm/ReacherDMControl-v0").unwrapped
    out = []
    for ep in episodes:
        _, info = env.reset(seed=0, options={"state": np.array(ep["start"], dtype=np.float64)})
        states = [bits(np.concatenate([info["qpos"], info["qvel"]]))]
        for a in ep["actions"]:
            *_, info = env.step(np.array(a, dtype=np.float32))
            states.append(bits(np.concatenate([info["qpos"], info["qvel"]])))
        out.append(states)
    return out, {p: version(p) for p in ("stable-worldmodel", "dm_control", "mujoco")}


def cube_physics(job):
    """stable-worldmodel's `swm/OGBCube-v0` (OGBench's cube-single) driven by uniform random
    actions through its own controller: per episode MuJoCo's full integration state after the
    reset, the physics steps per env step, and after each env step the controls the controller
    set and the resulting qpos and qvel. fastlewm's MuJoCo replays the controls from the state.
    Every float travels as its IEEE-754 bit pattern (an integer), so nothing is rounded on the way:
    contact dynamics magnify a one-ulp difference."""
    import gymnasium as gym
    import mujoco
    import stable_worldmodel  # noqa: F401

    env = gym.make("swm/OGBCube-v0", env_type="single").unwrapped
    spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    out = []
    for seed in job["seeds"]:
        env.reset(seed=seed)
        m, d = env._model, env._data
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        rng = np.random.default_rng(seed)
        controls, states = [], []
        for _ in range(job["steps"]):
            env.step(rng.uniform(-1.0, 1.0, size=5))
            controls.append(bits(d.ctrl))
            states.append(bits(np.concatenate([d.qpos, d.qvel])))
        out.append({"state": bits(state), "controls": controls, "states": states})
    versions = {p: version(p) for p in ("stable-worldmodel", "ogbench", "mujoco")}
    return {"spec": spec, "n_steps": env._n_steps, "episodes": out, "versions": versions}


def replay_cube_swm(job):
    """stable-worldmodel's own `swm/OGBCube-v0` (cube-single, data-collection mode, as its Cube
    data is collected), started from each episode's qpos and qvel through its
    `reset(options={"state": ...})` with the target marker set by its `set_target_pos`, then
    stepped with the episode's float32 actions through OGBench's own controller. After each
    step: qpos and qvel, the controls the controller set, and the gripper-contact reading, all
    as bit patterns (`bits`)."""
    import gymnasium as gym
    import mujoco
    import stable_worldmodel  # noqa: F401

    env = gym.make("swm/OGBCube-v0", env_type="single", mode="data_collection").unwrapped
    out = []
    for ep in job["episodes"]:
        start = np.array(ep["start"], dtype=np.uint64).view(np.float64)
        env.reset(seed=0)
        nq, nv = env._model.nq, env._model.nv
        env.reset(seed=0, options={"state": start[: nq + nv].copy()})
        env.set_target_pos(0, start[nq + nv : nq + nv + 3], start[nq + nv + 3 : nq + nv + 7])
        mujoco.mj_forward(env._model, env._data)
        d = env._data
        states, controls, contacts = [bits(np.concatenate([d.qpos, d.qvel]))], [], []
        for a in ep["actions"]:
            *_, info = env.step(np.array(a, dtype=np.float32))
            states.append(bits(np.concatenate([d.qpos, d.qvel])))
            controls.append(bits(d.ctrl))
            contacts.append(bits(info["proprio/gripper_contact"]))
        out.append({"states": states, "controls": controls, "contacts": contacts})
    versions = {p: version(p) for p in ("stable-worldmodel", "ogbench", "mujoco")}
    return {"episodes": out, "versions": versions}


def main():
    job = json.load(sys.stdin)
    if job["env"] == "cube-physics":
        json.dump(cube_physics(job), sys.stdout)
        return
    if job["env"] == "cube-swm":
        json.dump(replay_cube_swm(job), sys.stdout)
        return
    replay = {
        "pusht": replay_pusht,
        "two-room": replay_two_room,
        "reacher": replay_reacher,
        "reacher-swm": replay_reacher_swm,
    }[job["env"]]
    states, versions = replay(job["episodes"])
    json.dump({"versions": versions, "states": states}, sys.stdout)


if __name__ == "__main__":
    main()
