"""The original Cube's data statistics, measured the way `fastlewm dataset` measures ours
(docs/mujoco.md): stable-worldmodel's `swm/OGBCube-v0` (cube-single, data-collection mode)
driven by OGBench's `CubeMarkovOracle` with the action noise of stable-worldmodel's
`ExpertPolicy` (xi ~ U(0, 0.1) per episode, Gaussian of standard deviations
[xi, xi, xi, 3 xi, 10 xi], clipped; a new target when a subtask is done), each episode ending at
the env's own `terminated` (success) or after 200 steps, as fastlewm's `collect` ends them;
with `full`, every episode runs all 200 steps (OGBench's own collection, `collect --full-length`).
With `ogbench`, OGBench's own `cube-single-v0` replaces stable-worldmodel's port: its
`set_new_target` draws a fresh target after each placement, where the port reuses the goal its
reset drew (fastlewm's policies `oracle` and `oracle-swm`).

    python cube_original_stats.py EPISODES SEED [full] [ogbench]

Prints one JSON object: episodes, rows (frames: steps + 1 per episode), the share of episodes
that end in success, and the do-nothing share of the evaluation protocol's pairs (start row with
step_idx <= ep_len - 26, goal 25 rows later; solved when the start's cube is within 4 cm of the
goal's), plus the env steps per second of the loop.
"""

import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "disable")
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import stable_worldmodel  # noqa: E402,F401
from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle  # noqa: E402

OFFSET = 25
STEPS = 200


def main():
    episodes, seed = int(sys.argv[1]), int(sys.argv[2])
    full = "full" in sys.argv[3:]
    if "ogbench" in sys.argv[3:]:
        import ogbench  # noqa: F401  (registers cube-single-v0)

        env = gym.make("cube-single-v0", mode="data_collection").unwrapped
    else:
        env = gym.make("swm/OGBCube-v0", env_type="single", mode="data_collection").unwrapped
    rng = np.random.default_rng(seed)
    np.random.seed(seed)  # the oracle's final poses use numpy's global generator
    oracle = CubeMarkovOracle(env=env, min_norm=0.4)
    lens, successes, pairs, solved, steps = [], 0, 0, 0, 0
    t0 = time.perf_counter()
    for e in range(episodes):
        _, info = env.reset(seed=seed * 100_000 + e)
        oracle.reset(None, info)
        xi = rng.uniform(0, 0.1)
        cubes = [info["privileged/block_0_pos"].copy()]
        success = False
        for _ in range(STEPS):
            action = np.array(oracle.select_action(None, info))
            action = action + rng.normal(0, [xi, xi, xi, xi * 3, xi * 10], action.shape)
            action = np.clip(action, -1, 1).astype(np.float32)
            _, _, terminated, _, info = env.step(action)
            steps += 1
            cubes.append(info["privileged/block_0_pos"].copy())
            if oracle.done:
                _, target_info = env.set_new_target(p_stack=0.0)
                oracle.reset(None, target_info)
                info = target_info
            if terminated:
                success = True
                if not full:
                    break
        successes += success
        n = len(cubes)
        lens.append(n)
        for s in range(0, n - OFFSET):
            pairs += 1
            solved += bool(np.linalg.norm(cubes[s] - cubes[s + OFFSET]) <= 0.04)
    elapsed = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "episodes": episodes,
                "full_length": full,
                "env": env.spec.id if env.spec else "?",
                "rows": int(sum(lens)),
                "success_share": successes / episodes,
                "pairs": pairs,
                "do_nothing_solved": solved,
                "do_nothing_share": solved / max(pairs, 1),
                "steps_per_second": steps / elapsed,
            }
        )
    )


if __name__ == "__main__":
    main()
