"""Exports the MuJoCo scenes of the originals, compiled by the originals' own code, for the
`mujoco` feature (crates/env/src/mujoco.rs, docs/mujoco.md).

    python mujoco_scenes.py OUT_DIR

Writes OUT_DIR/<scene>.mjb (MuJoCo's binary model: exactly what the original steps, meshes
included), OUT_DIR/<scene>.xml (the same model as MJCF, for reading; not for the IK arm) and OUT_DIR/scenes.json
(the packages and versions that produced them). Nothing here is hand-written: each scene is the
model the original environment holds after its own reset.
"""

import json
import pathlib
import sys
from importlib.metadata import version

import gymnasium as gym
import mujoco
import stable_worldmodel  # noqa: F401  (registers the swm/ environments)


def reacher_model():
    """stable-worldmodel's `swm/ReacherDMControl-v0`: dm_control's reacher.xml composed by
    dm_control's mjcf with SWM's default variations, as its physics holds it."""
    env = gym.make("swm/ReacherDMControl-v0")
    env.reset(seed=0)
    return env.unwrapped.env.physics.model.ptr


def cube_single_model():
    """stable-worldmodel's `swm/OGBCube-v0` (env_type 'single'): OGBench's manipspace arena with
    the UR5e arm, the Robotiq 2F-85 gripper and one cube, composed by OGBench's own code."""
    env = gym.make("swm/OGBCube-v0", env_type="single")
    env.reset(seed=0)
    return env.unwrapped._model


def ur5e_ik_model():
    """The arm alone that OGBench's differential-IK controller solves on (manipspace's
    `ur5e.xml`, compiled by OGBench's own code inside the same `swm/OGBCube-v0`)."""
    env = gym.make("swm/OGBCube-v0", env_type="single")
    env.reset(seed=0)
    return env.unwrapped._ik._model


# The scenes whose MJCF MuJoCo can write back: `mj_saveLastXML` needs the model to be the last
# one parsed from XML, which the IK arm (compiled before the scene) is not.
READABLE = {"reacher", "cube-single"}
SCENES = {"reacher": reacher_model, "cube-single": cube_single_model, "ur5e-ik": ur5e_ik_model}


def main():
    out = pathlib.Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, make in SCENES.items():
        model = make()
        mujoco.mj_saveModel(model, str(out / f"{name}.mjb"), None)
        if name in READABLE:
            mujoco.mj_saveLastXML(str(out / f"{name}.xml"), model)
    packages = ["mujoco", "dm_control", "stable-worldmodel", "ogbench"]
    (out / "scenes.json").write_text(
        json.dumps(
            {"scenes": sorted(SCENES), "versions": {p: version(p) for p in packages}},
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
