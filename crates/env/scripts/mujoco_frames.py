"""Frames of OGBench's cube-single scene from MuJoCo's own renderer, for
crates/env/tests/mujoco_frames.rs (fastlewm's CPU rasteriser, crates/env/src/mujoco/render/).

Usage: python mujoco_frames.py OUT_DIR [SEED ...]
       python mujoco_frames.py --probe    (exits 0 when an OpenGL backend works)

Builds stable-worldmodel's `swm/OGBCube-v0` (env_type="single", its defaults otherwise: state
observations, so the arm is opaque) at 224x224 (its default size); for each seed it resets it
and records two states: right after the reset, and after 30 uniform random actions. For each
state it writes the env's qpos, qvel, mocap_pos, mocap_quat (every float as its IEEE-754 bit
pattern) and geom_rgba (SWM changes the target marker's alpha at run time) to
OUT_DIR/frames.json, and `env.render()` (camera `front_pixels`) as raw RGB rows
OUT_DIR/<k>_224.rgb. Then the same env built at 64x64 (the datasets' size) is put in each
state and renders OUT_DIR/<k>_64.rgb.

MuJoCo's renderer needs an OpenGL context: MUJOCO_GL is taken from the environment, else the
first of EGL (Debian: libegl1 libgl1 libegl-mesa0, Mesa's software rasteriser) and OSMesa
(libosmesa6) that makes a context.
"""

import json
import os
import sys
from importlib.metadata import version


def bits(x):
    """float64 values as their bit patterns, for an exact JSON round trip."""
    import numpy as np

    return np.ascontiguousarray(x, dtype=np.float64).ravel().view(np.uint64).tolist()


def make_env(size):
    import gymnasium as gym
    import stable_worldmodel  # noqa: F401

    # Data-collection mode: its reset places the cube and target from the variations (task mode
    # draws a task and takes unseeded random steps).
    return gym.make(
        "swm/OGBCube-v0", env_type="single", mode="data_collection", width=size, height=size
    ).unwrapped


def set_state(env, frame):
    """Puts `frame`'s state (as recorded below) into `env` and runs mj_forward."""
    import mujoco
    import numpy as np

    d, m = env._data, env._model
    for name in ("qpos", "qvel", "mocap_pos", "mocap_quat"):
        value = np.array(frame[name], dtype=np.uint64).view(np.float64)
        getattr(d, name)[:] = value.reshape(getattr(d, name).shape)
    m.geom_rgba[:] = np.array(frame["geom_rgba"]).reshape(m.geom_rgba.shape)
    mujoco.mj_forward(m, d)


def save(env, out_dir, k, size):
    import numpy as np

    img = np.ascontiguousarray(env.render(), dtype=np.uint8)
    assert img.shape == (size, size, 3), img.shape
    with open(os.path.join(out_dir, f"{k}_{size}.rgb"), "wb") as f:
        f.write(img.tobytes())


def variations(rng):
    """The cube's start and goal, drawn here from the seed: stable-worldmodel's reset draws its
    default variations from a freshly entropy-seeded generator (`reset_variation_space` seeds
    with None), so a seed alone does not fix the scene."""
    import numpy as np

    lo, hi = np.array([0.3, -0.3]), np.array([0.55, 0.3])
    return {
        "cube.start_position": rng.uniform(lo, hi, size=(1, 2)),
        "cube.start_yaw": rng.uniform(0.0, 2 * np.pi, size=(1,)),
        "cube.goal_position": rng.uniform(lo, hi, size=(1, 2)),
        "cube.goal_yaw": rng.uniform(0.0, 2 * np.pi, size=(1,)),
    }


def main():
    import numpy as np

    out_dir = sys.argv[1]
    seeds = [int(s) for s in sys.argv[2:]] or [0, 1, 2, 3, 4, 5]
    os.makedirs(out_dir, exist_ok=True)
    # One renderer at a time: a second env's GL context, made while the first one's lives,
    # garbles the first one's later frames (seen with EGL).
    env = make_env(224)
    frames = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        # Its reset does not pass the seed on to gymnasium, which would seed the arm's yaw draw.
        env.np_random = np.random.default_rng(seed + 1)
        env.reset(options={"variation_values": variations(rng)})
        for steps in (0, 30):
            for _ in range(steps):
                env.step(rng.uniform(-1.0, 1.0, size=5))
            d, m = env._data, env._model
            frame = {
                "seed": seed,
                "steps": steps,
                "qpos": bits(d.qpos),
                "qvel": bits(d.qvel),
                "mocap_pos": bits(d.mocap_pos),
                "mocap_quat": bits(d.mocap_quat),
                "geom_rgba": np.asarray(m.geom_rgba, dtype=np.float64).ravel().tolist(),
            }
            save(env, out_dir, len(frames), 224)
            frames.append(frame)
    env.close()
    del env
    env = make_env(64)
    env.reset(seed=seeds[0])
    for k, frame in enumerate(frames):
        set_state(env, frame)
        save(env, out_dir, k, 64)
    env.close()
    versions = {p: version(p) for p in ("stable-worldmodel", "ogbench", "mujoco")}
    meta = {"versions": versions, "gl": os.environ.get("MUJOCO_GL", ""), "sizes": [224, 64], "frames": frames}
    with open(os.path.join(out_dir, "frames.json"), "w") as f:
        json.dump(meta, f)


def gl_backend():
    """MUJOCO_GL if set, else the first headless backend that makes a context (each tried in a
    child process: MuJoCo binds its backend once, at import)."""
    import subprocess

    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    probe = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True)
        if done.returncode == 0:
            return backend
    return None


if __name__ == "__main__":
    backend = gl_backend()
    if sys.argv[1:] == ["--probe"]:
        print(backend or "none")
        sys.exit(0 if backend else 1)
    if backend is None:
        sys.exit("no OpenGL backend: install libegl1 libgl1 libegl-mesa0 (EGL) or libosmesa6 (OSMesa)")
    os.environ["MUJOCO_GL"] = backend
    os.environ["PYOPENGL_PLATFORM"] = backend
    main()
