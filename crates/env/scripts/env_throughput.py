"""Env steps per second of stable-worldmodel's own Reacher (`swm/ReacherDMControl-v0`) and
cube-single (`swm/OGBCube-v0`) under uniform random actions, on one core, median of 5 runs: the
Python side of `cargo run --release -p fastlewm-env --features mujoco --example mujoco_throughput`
(docs/mujoco.md). Steps only: rendering needs an OpenGL context (MUJOCO_GL=egl or osmesa).

    python env_throughput.py [steps]
"""

import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "disable")
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import stable_worldmodel  # noqa: E402,F401


def rate(env_id, steps, **kwargs):
    env = gym.make(env_id, **kwargs).unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps,) + env.action_space.shape).astype(env.action_space.dtype)
    rates = []
    for _ in range(5):
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        rates.append(steps / (time.perf_counter() - t))
    return float(np.median(rates))


def main():
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    print(f"env                         render  steps/s (median of 5 x {steps} steps)")
    print(f"swm/ReacherDMControl-v0       none  {rate('swm/ReacherDMControl-v0', steps):>9.0f}")
    print(f"swm/OGBCube-v0 (single)       none  {rate('swm/OGBCube-v0', steps // 10, env_type='single'):>9.0f}")


if __name__ == "__main__":
    main()
