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


def replay_reacher_swm(episodes):
    """stable-worldmodel's own `swm/ReacherDMControl-v0` (its env step repeats the action twice),
    started from each episode's state through its `reset(options={"state": ...})`."""
    import gymnasium as gym
    import stable_worldmodel  # noqa: F401

    env = gym.make("swm/ReacherDMControl-v0").unwrapped
    out = []
    for ep in episodes:
        _, info = env.reset(seed=0, options={"state": np.array(ep["start"], dtype=np.float64)})
        states = [info["qpos"].tolist() + info["qvel"].tolist()]
        for a in ep["actions"]:
            *_, info = env.step(np.array(a, dtype=np.float32))
            states.append(info["qpos"].tolist() + info["qvel"].tolist())
        out.append(states)
    return out, {p: version(p) for p in ("stable-worldmodel", "dm_control", "mujoco")}


def main():
    job = json.load(sys.stdin)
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
