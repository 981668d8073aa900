"""The CEM planning workload of `fastlewm bench plan`, in PyTorch (eager and torch.compile).

One plan = encode the current frame, then `iterations` CEM iterations of `samples` candidates
over H action blocks of 5*A values (candidate 0 = the current mean, the `elites` lowest costs
set the next mean and unbiased std, cost = ||zhat_H - z_goal||^2), in fp32 under
torch.inference_mode with torch.set_num_threads(threads). Dynamics time = the
`predict_terminal` calls, as in the Rust planner: the cost reads the terminal latent only, so
Fast-LeWM's parallel predictor runs on the last prefix (the Rust engine does the same).

`fastlewm bench plan --compare-torch` starts this script with THP_MEM_ALLOC_ENABLE=1 (PyTorch's
CPU allocator then advises transparent huge pages for buffers of 2 MiB and more, as the Rust
engine does for its weights); set it yourself for standalone runs.

Two modes:
  standalone  python cem_bench.py --config lewm.json --config fast.json --repeats 3
              times every (model, engine) pair, interleaved, and prints one JSON summary.
  --serve     the same models, driven by `fastlewm bench plan --compare-torch`: prints one JSON
              line when ready (parameter counts, FLOPs), then answers each request line
              {"model": ..., "engine": "torch-eager"|"torch-compile", "seed": n} with one JSON line,
              so the Rust command can interleave torch plans with its own.
"""

import argparse
import json
import statistics
import sys
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from models import WorldModel, randomise

ENGINES = ("torch-eager", "torch-compile")


def model_name(config):
    return "lewm" if config["kind"] == "lewm" else "fast-lewm"


class Bench:
    """One model with its eager and (lazily) compiled verbs, a fixed goal, and the CEM budget."""

    def __init__(self, config, args):
        self.config, self.args = config, args
        self.model = randomise(WorldModel(config), seed=args.seed)
        s = config["encoder"]["image_size"]
        g = torch.Generator().manual_seed(args.seed)
        # Frame content does not change the work; two fixed random frames stand in for the env's.
        self.frame = torch.randint(0, 256, (1, s, s, 3), dtype=torch.uint8, generator=g)
        goal_frame = torch.randint(0, 256, (1, s, s, 3), dtype=torch.uint8, generator=g)
        self.block_dim = config["frameskip"] * config["action_dim"]
        self.verbs = {"torch-eager": (self.model.encode, self.model.predict_terminal)}
        self.compile_note = None
        with torch.inference_mode():
            self.goal = self.model.encode(goal_frame)
            self.check_terminal()

    def check_terminal(self):
        """The timed verb's shortcuts (Fast-LeWM: the last prefix layer and the predictor on the
        last token alone) must give the full prediction's last latent."""
        g = torch.Generator().manual_seed(1)
        cands = torch.randn(4, self.config["horizon"], self.block_dim, generator=g)
        full = self.model.predict(self.goal, cands)[:, -1:]
        last = self.model.predict_terminal(self.goal, cands)
        err, scale = (full - last).abs().max().item(), full.abs().max().item()
        if err > 1e-4 * max(scale, 1.0):
            raise RuntimeError(f"predict_terminal differs from predict by {err:.3g} (scale {scale:.3g})")

    def compiled(self):
        """torch.compile of both verbs (inductor, default mode). Freezing (weights folded as
        constants, oneDNN weight prepacking) is what PyTorch recommends for CPU inference; it
        is tried first, and plain inductor is the fallback."""
        if "torch-compile" not in self.verbs:
            import torch._inductor.config as inductor

            inductor.freezing = True
            self.compile_note = "inductor, freezing"
            enc, pred = torch.compile(self.model.encode), torch.compile(self.model.predict_terminal)
            try:
                self.plan(enc, pred, seed=0)  # compile now, outside any timing
            except Exception as e:  # a failed freeze: retry without it
                torch._dynamo.reset()
                inductor.freezing = False
                self.compile_note = f"inductor (freezing failed: {type(e).__name__})"
                enc, pred = torch.compile(self.model.encode), torch.compile(self.model.predict_terminal)
                self.plan(enc, pred, seed=0)
            self.verbs["torch-compile"] = (enc, pred)
        return self.verbs["torch-compile"]

    @torch.inference_mode()
    def plan(self, encode, predict, seed):
        a = self.args
        h, bd = self.config["horizon"], self.block_dim
        g = torch.Generator().manual_seed(seed)
        t0 = time.perf_counter()
        z0 = encode(self.frame)
        mean, std = torch.zeros(h, bd), torch.ones(h, bd)
        dynamics, iteration_s = 0.0, []
        for _ in range(a.iterations):
            ti = time.perf_counter()
            cands = mean + std * torch.randn(a.samples, h, bd, generator=g)
            cands[0] = mean
            td = time.perf_counter()
            zhat = predict(z0, cands)
            dynamics += time.perf_counter() - td
            costs = (zhat[:, -1] - self.goal).pow(2).sum(-1)
            elites = cands[torch.topk(costs, a.elites, largest=False).indices]
            mean, std = elites.mean(0), elites.std(0)  # std is unbiased
            iteration_s.append(time.perf_counter() - ti)
        return {"plan_s": time.perf_counter() - t0, "dynamics_s": dynamics, "iteration_s": iteration_s}

    def run(self, engine, seed):
        encode, predict = self.compiled() if engine == "torch-compile" else self.verbs["torch-eager"]
        return self.plan(encode, predict, seed)

    @torch.inference_mode()
    def flops_per_iteration(self):
        """Matmul/attention FLOPs of one terminal-latent prediction of all candidates (what a CEM
        iteration runs), counted by PyTorch from the shapes of the ops it runs."""
        cands = torch.zeros(self.args.samples, self.config["horizon"], self.block_dim)
        z0 = torch.zeros(1, self.config["latent_dim"])
        with FlopCounterMode(display=False) as counter:
            self.model.predict_terminal(z0, cands)
        return counter.get_total_flops()

    def describe(self):
        return {
            "model": model_name(self.config),
            "parameters": self.model.parameter_counts(),
            "total": sum(self.model.parameter_counts().values()),
            "flop_per_iteration": self.flops_per_iteration(),
        }


def summary(name, engine, runs, iterations):
    plans = [r["plan_s"] for r in runs]
    dyn = [r["dynamics_s"] for r in runs]
    its = [t for r in runs for t in r["iteration_s"]]
    return {
        "model": name,
        "engine": engine,
        "plan_s_median": statistics.median(plans),
        "plan_s_min": min(plans),
        "plan_s_max": max(plans),
        "iteration_s_median": statistics.median(its),
        "iteration_s_min": min(its),
        "iteration_s_max": max(its),
        "dynamics_s_median": statistics.median(dyn),
        "repeats": len(runs),
        "iterations": iterations,
    }


def standalone(benches, args):
    """One warm-up plan per pair, then `repeats` rounds over every (model, engine) pair."""
    engines = args.engines.split(",")
    runs = {(b, e): [] for b in range(len(benches)) for e in engines}
    errors = {}
    for r in range(args.repeats + 1):
        for b, bench in enumerate(benches):
            for e in engines:
                if (b, e) in errors:
                    continue
                try:
                    out = bench.run(e, seed=r + 1)
                except Exception as ex:  # e.g. torch.compile without a working C++ compiler
                    errors[(b, e)] = f"{type(ex).__name__}: {ex}".splitlines()[0]
                    continue
                if r > 0:
                    runs[(b, e)].append(out)
    results = []
    for (b, e), rs in runs.items():
        name = model_name(benches[b].config)
        if (b, e) in errors:
            results.append({"model": name, "engine": e, "error": errors[(b, e)]})
        else:
            results.append(summary(name, e, rs, args.iterations))
    models = [bench.describe() for bench in benches]
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "models": models, "results": results}))


def serve(benches, args):
    """Line protocol for the Rust benchmark: a ready line, then one reply per request line."""
    by_name = {model_name(b.config): b for b in benches}
    ready = {"ready": True, "torch": torch.__version__, "threads": torch.get_num_threads()}
    ready["models"] = [b.describe() for b in benches]
    print(json.dumps(ready), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        bench = by_name[req["model"]]
        try:
            out = bench.run(req["engine"], req["seed"])
            out["note"] = bench.compile_note if req["engine"] == "torch-compile" else None
        except Exception as ex:
            out = {"error": f"{type(ex).__name__}: {ex}".splitlines()[0]}
        print(json.dumps(out), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", action="append", required=True, help="a ModelConfig JSON file (repeatable)")
    p.add_argument("--samples", type=int, default=300)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--elites", type=int, default=30)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--engines", default=",".join(ENGINES), help="standalone mode: engines to time")
    p.add_argument("--serve", action="store_true", help="answer plan requests on stdin (see above)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    benches = []
    for path in args.config:
        with open(path) as f:
            benches.append(Bench(json.load(f), args))
    (serve if args.serve else standalone)(benches, args)


if __name__ == "__main__":
    main()
