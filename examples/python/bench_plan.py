"""The Python API's overhead on a full CEM plan, against the CLI's ``bench plan``.

    python examples/python/bench_plan.py [--preset paper] [--models fast-lewm,lewm] [--repeats 3]
        [--run RUN ...] [--work DIR] [--json FILE]

For each model it makes a run at the preset (a 224 px Two-Room dataset of 4 episodes and one
training step: the weights' values do not change the work), unless ``--run`` gives runs. It
then times the same plan, LeWM's CEM at 300 samples x 30 iterations from the same two frames
(Two-Room reset seeds 1 and 2, as ``bench plan --run`` draws them), twice in one process
each: ``fastlewm bench plan --run RUN --engine fused`` (its median total per plan: encoding
the frame and the whole solve) and ``WorldModel.encode`` + ``WorldModel.plan`` from Python
(median wall time of the two calls), alternating ``--rounds`` times so the machine's drift hits
both. Two overheads: Python / CLI per plan (noisy: two processes), and the binding's own time,
the plan call's wall time less the solve time Rust measures inside it (argument checks, the GIL,
building the result; the target is under 2% of a plan). Medians after one warm-up plan.
Beside them, where stable-worldmodel and torch are installed: SWM's own ``CEMSolver`` (its
sampling, top-k and mean/std updates in torch) on the PyTorch module set of ``bench plan
--compare-torch`` with the same weights (torch threads = the CPU count), per solve.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import fastlewm

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def fastlewm_bin() -> str:
    return os.environ.get("FASTLEWM_BIN") or os.path.join(ROOT, "target", "release", "fastlewm")


def cli(*args: str) -> str:
    return subprocess.run([fastlewm_bin(), *args], check=True, capture_output=True, text=True).stdout


def make_run(work: str, preset: str, model: str) -> str:
    data, run = os.path.join(work, f"data-{preset}"), os.path.join(work, f"run-{preset}-{model}")
    size = {"tiny": "64", "small": "64", "paper": "224"}.get(preset, "224")
    if not os.path.isdir(data):
        cli("collect", "--env", "two-room", "--episodes", "4", "--image-size", size, "--seed", "0", "--out", data)
    if not os.path.isdir(run):
        cli("train", "--data", data, "--model", model, "--preset", preset, "--steps", "1", "--batch-size", "2", "--out", run)
    return run


def python_plans(run: str, samples: int, iterations: int, repeats: int) -> tuple[list[float], list[float]]:
    """Wall times of encode + plan from Python, and of each plan call outside Rust's solve."""
    m = fastlewm.WorldModel.load(run)
    env = fastlewm._fastlewm.Env("two-room")
    env.reset(1)
    frame = env.render(m.image_size)
    env.reset(2)
    goal = m.encode(env.render(m.image_size))[0]
    cem = dict(samples=samples, iterations=iterations, elites=min(30, samples))
    times, outside = [], []
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        z0 = m.encode(frame)[0]
        t1 = time.perf_counter()
        out = m.plan(z0, goal, seed=i, **cem)
        t2 = time.perf_counter()
        if i > 0:  # the first plan warms caches and the allocator, as the CLI's warm-up
            times.append(t2 - t0)
            outside.append((t2 - t1) - out["total_s"])
    return times, outside


class TorchCost:
    """stable-worldmodel's ``Costable`` over the PyTorch module set of ``fastlewm bench plan
    --compare-torch`` (crates/bench/pytorch/models.py) loaded with the run's weights: the
    same network, the same cost (``||z_H - goal||^2``) and the same shared-anchor savings as
    the torch side of that benchmark, so SWM's own CEM loop drives the same work."""

    def __init__(self, run: str):
        import torch

        sys.path.insert(0, os.path.join(ROOT, "crates", "bench", "pytorch"))
        from models import load_run

        self.torch = torch
        self.model = load_run(run)

    def parameters(self):
        return self.model.parameters()

    def get_cost(self, info_dict: dict, action_candidates):
        if "anchor" not in info_dict:  # once per solve, as the Rust planner encodes once per plan
            frame = info_dict["pixels"][:, 0, -1]
            info_dict["anchor"] = self.model.plan_anchor(self.model.encode(frame))
            info_dict["goal_emb"] = self.model.encode(info_dict["goal"][:, 0, -1])
        zhat = self.model.predict_terminal_shared(info_dict["anchor"], action_candidates[0])
        return (zhat[:, -1] - info_dict["goal_emb"]).pow(2).sum(-1)[None]


def swm_plans(run: str, samples: int, iterations: int, repeats: int) -> list[float] | None:
    """Wall times of stable-worldmodel's own CEMSolver.solve with TorchCost, where SWM and
    torch are installed (else None)."""
    try:
        import torch
        from stable_worldmodel.solver import CEMSolver
    except ImportError:
        return None
    from types import SimpleNamespace

    torch.set_num_threads(os.cpu_count() or 1)
    m = fastlewm.WorldModel.load(run)
    env = fastlewm._fastlewm.Env("two-room")
    env.reset(1)
    frame = torch.from_numpy(env.render(m.image_size))
    env.reset(2)
    goal = torch.from_numpy(env.render(m.image_size))
    cost = TorchCost(run)
    solver = CEMSolver(cost, num_samples=samples, n_steps=iterations, topk=min(30, samples), seed=0)
    import gymnasium as gym
    import numpy as np

    space = gym.spaces.Box(-1.0, 1.0, (1, m.action_dim), np.float32)
    solver.configure(action_space=space, n_envs=1, config=SimpleNamespace(horizon=5, action_block=m.frameskip))
    times = []
    devnull = open(os.devnull, "w")
    for i in range(repeats + 1):
        info = {"pixels": frame[None, None], "goal": goal[None, None]}
        t0 = time.perf_counter()
        stdout, sys.stdout = sys.stdout, devnull  # SWM prints its solve time
        try:
            solver.solve(info)
        finally:
            sys.stdout = stdout
        if i > 0:
            times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper")
    p.add_argument("--models", default="fast-lewm")
    p.add_argument("--run", action="append", default=[], help="time these runs instead of making them")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--rounds", type=int, default=2, help="CLI then Python, this many times (the machine's drift hits both)")
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--work", help="where made runs are kept (default: a temporary directory)")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--no-swm", action="store_true", help="skip stable-worldmodel's CEMSolver with the PyTorch model")
    args = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or tmp
        os.makedirs(work, exist_ok=True)
        runs = args.run or [make_run(work, args.preset, m) for m in args.models.split(",")]
        print(f"engine kernels {fastlewm.kernels()}; {args.samples} samples x {args.iterations} iterations, median of {args.repeats}")
        print("| run | model | CLI plan (s) | Python plan (s) | Python / CLI | binding time per plan (s) | binding share | SWM CEMSolver + PyTorch (s) |")
        print("|---|---|---|---|---|---|---|---|")
        results = []
        for run in runs:
            out = os.path.join(work, "bench.json")
            cli_times, py_times, outside = [], [], []
            for _ in range(args.rounds):
                cli("bench", "plan", "--run", run, "--engine", "fused", "--repeats", str(args.repeats),
                    "--samples", str(args.samples), "--iterations", str(args.iterations), "--json", out)
                with open(out) as f:
                    row = json.load(f)["results"][0]
                cli_times.append(row["plan_s_median"])
                t, o = python_plans(run, args.samples, args.iterations, args.repeats)
                py_times += t
                outside += o
            swm = swm_plans(run, args.samples, args.iterations, args.repeats) if not args.no_swm else None
            swm_s = statistics.median(swm) if swm else None
            cli_s, py_s, bind_s = statistics.median(cli_times), statistics.median(py_times), statistics.median(outside)
            ratio = py_s / cli_s
            swm_cell = f"{swm_s:.3f}" if swm_s is not None else "not installed"
            print(f"| {os.path.basename(run)} | {row['model']} | {cli_s:.3f} | {py_s:.3f} | {ratio:.3f} | {bind_s:.6f} | {100 * bind_s / py_s:.3f}% | {swm_cell} |")
            results.append({"run": run, "model": row["model"], "cli_plan_s_median": cli_s, "python_plan_s_median": py_s,
                            "python_over_cli": ratio, "binding_s_median": bind_s, "binding_share": bind_s / py_s,
                            "cli_plan_s": cli_times, "python_plan_s": py_times, "swm_torch_plan_s_median": swm_s, "swm_torch_plan_s": swm,
                            "samples": args.samples, "iterations": args.iterations, "repeats": args.repeats, "rounds": args.rounds})
        if args.json:
            with open(args.json, "w") as f:
                json.dump({"isa": fastlewm.kernels(), "results": results}, f, indent=2)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
