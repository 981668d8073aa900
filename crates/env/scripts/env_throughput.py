"""Env steps per second of stable-worldmodel's own Reacher (`swm/ReacherDMControl-v0`) and
cube-single (`swm/OGBCube-v0`) under uniform random actions, without a render and with
`env.render()` after every step at 64 and 224 px (MuJoCo's OpenGL renderer on EGL), on one core,
median of 5 runs: the Python side of
`cargo run --release -p fastlewm-env --features mujoco --example mujoco_throughput`
(docs/mujoco.md). Prints markdown rows in the example's layout.

    python env_throughput.py [steps]
"""

import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import stable_worldmodel  # noqa: E402,F401


def rate(env_id, steps, size, **kwargs):
    # The Cube's render size is the env's (constructor); dm_control's Reacher takes it per call.
    render_kwargs = {}
    if size is not None and "Cube" in env_id:
        kwargs.update(width=size, height=size)
    elif size is not None:
        render_kwargs = {"width": size, "height": size}
    env = gym.make(env_id, **kwargs).unwrapped
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps,) + env.action_space.shape).astype(env.action_space.dtype)
    rates = []
    for _ in range(5):
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
            if size is not None:
                env.render(**render_kwargs)
        rates.append(steps / (time.perf_counter() - t))
    env.close()
    return float(np.median(rates))


def main():
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    for name, env_id, n, kwargs in (
        ("reacher", "swm/ReacherDMControl-v0", steps, {}),
        ("cube", "swm/OGBCube-v0", steps // 10, {"env_type": "single"}),
    ):
        for size in (None, 64, 224):
            label = "none" if size is None else f"{size} px"
            try:
                r = f"{rate(env_id, n, size, **kwargs):.0f}"
            except Exception as e:  # no OpenGL context: the row says so
                r = f"n/a ({type(e).__name__})"
            print(f"| {name} | stable-worldmodel ({env_id}) | {label} | {r} |", flush=True)


if __name__ == "__main__":
    main()
