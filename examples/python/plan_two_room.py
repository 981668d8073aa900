"""Plans one Two-Room episode with a fastlewm world model, through the gymnasium env.

    python examples/python/plan_two_room.py RUN [--seed 0] [--budget 50] [--samples 300]

RUN is a run directory trained on Two-Room (``fastlewm train`` or ``fastlewm demo``'s, e.g.
results/demo/fast-lewm) or imported from LeWM. The start and goal come from the env's own
reset; each plan is LeWM's CEM (300 samples x 30 iterations by default), all 5 planned action
blocks (25 env steps) are executed, then it replans, until success or the step budget.
Prints one line per plan and the outcome; exits 0 either way (a tiny model may fail).
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import fastlewm


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="run directory (config.json + model.safetensors)")
    p.add_argument("--seed", type=int, default=0, help="the env's reset seed (start and goal)")
    p.add_argument("--budget", type=int, default=50, help="env steps at most (LeWM's protocol: 50)")
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=30)
    args = p.parse_args()

    model = fastlewm.WorldModel.load(args.run)
    if model.env != "two-room":
        raise SystemExit(f"{args.run}: the run was trained on {model.env}, not two-room")
    print(model)
    env = gym.make("fastlewm/TwoRoom-v0", image_size=model.image_size)
    solver = fastlewm.CEMSolver(model, num_samples=args.samples, n_steps=args.iterations, seed=args.seed)
    solver.configure(action_space=env.action_space, n_envs=1, config=_plan_config(model))
    obs, info = env.reset(seed=args.seed)
    steps, success = 0, False
    while steps < args.budget and not success:
        t0 = time.perf_counter()
        plan = solver.solve({"pixels": obs["pixels"][None], "goal": obs["goal"][None]})
        actions = model.to_env_actions(plan["actions"][0])
        print(f"plan at step {steps}: cost {plan['costs'][0]:.4f}, {time.perf_counter() - t0:.2f} s")
        for a in actions:
            obs, _, terminated, truncated, info = env.step(a.clip(-1, 1))
            steps += 1
            success = bool(info["success"])
            if success or truncated or steps >= args.budget:
                break
    dist = float(np.linalg.norm(obs["state"] - obs["goal_state"]))
    print(f"success: {success} after {steps} steps (distance to the goal {dist:.3f})")


def _plan_config(model: fastlewm.WorldModel):
    """SWM's PlanConfig fields the solver reads: 5 blocks of `frameskip` actions."""

    class PlanConfig:
        horizon = 5
        action_block = model.frameskip

    return PlanConfig


if __name__ == "__main__":
    main()
