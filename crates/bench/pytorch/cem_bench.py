"""The CEM planning workload of `fastlewm bench plan`, in PyTorch (eager and torch.compile).

One plan = encode the current frame, then `iterations` CEM iterations of `samples` candidates
over H action blocks of 5*A values (candidate 0 = the current mean, the `elites` lowest costs
set the next mean and unbiased std, cost = ||zhat_H - z_goal||^2), in fp32 under
torch.inference_mode with torch.set_num_threads(threads), on `--device` (cpu, or cuda: then every
timing waits for the GPU with torch.cuda.synchronize()). Dynamics time = the `plan_anchor`
call (once per plan) and the `predict_terminal_shared` calls, as in the Rust planner: the cost
reads the terminal latent only, so Fast-LeWM's pointwise predictor runs on the last prefix, and
every candidate starts at the plan's one anchor, so Fast-LeWM's latent token and its
keys/values are computed once per plan, and its fusion is folded with the anchor (the Rust
engine takes the same savings; models.py says which). The engine `torch-eager-unshared`
(standalone only) times the plain `predict_terminal` instead: the latent token per candidate,
no folding, the before of that change.

`fastlewm bench plan --compare-torch` starts this script with THP_MEM_ALLOC_ENABLE=1 (PyTorch's
CPU allocator then advises transparent huge pages for buffers of 2 MiB and more, as the Rust
engine does for its weights); set it yourself for standalone runs.

Three modes:
  standalone  python cem_bench.py --config lewm.json --config fast.json --repeats 3
              times every (model, engine) pair, interleaved, and prints one JSON summary.
  --check-shared  checks that the planner's shared-anchor path plans as the plain one does:
              the costs of every CEM iteration's candidates by both (relative difference), the
              elite sets they pick, and the mean two whole plans (same seed) end on; prints
              one JSON line, exits 1 past the tolerance.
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
# Standalone only: the plain predict_terminal, without the shared anchor's savings.
UNSHARED = "torch-eager-unshared"
# --check-shared: largest relative cost difference the shared path may make.
SHARED_TOL = 1e-4


def sync(device):
    """Waits for queued GPU work, so a clock read after it counts that work."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def model_name(config):
    return "lewm" if config["kind"] == "lewm" else "fast-lewm"


class Bench:
    """One model with its eager and (lazily) compiled verbs, a fixed goal, and the CEM budget."""

    def __init__(self, config, args):
        self.config, self.args = config, args
        self.device = torch.device(args.device)
        self.model = randomise(WorldModel(config), seed=args.seed).to(self.device)
        s = config["encoder"]["image_size"]
        g = torch.Generator().manual_seed(args.seed)
        # Frame content does not change the work; two fixed random frames stand in for the env's.
        self.frame = torch.randint(0, 256, (1, s, s, 3), dtype=torch.uint8, generator=g).to(self.device)
        goal_frame = torch.randint(0, 256, (1, s, s, 3), dtype=torch.uint8, generator=g).to(self.device)
        self.block_dim = config["frameskip"] * config["action_dim"]
        m = self.model
        self.verbs = {
            "torch-eager": (m.encode, m.plan_anchor, m.predict_terminal_shared),
            UNSHARED: (m.encode, lambda z: (z,), lambda anchor, cands: m.predict_terminal(anchor[0], cands)),
        }
        self.compile_note = None
        with torch.inference_mode():
            self.goal = self.model.encode(goal_frame)
            self.check_terminal()

    def check_terminal(self):
        """The timed verbs' shortcuts (Fast-LeWM: the last prefix layer and the predictor on the
        last token alone; the shared anchor's state token, merged action linears and folded
        head) must give the full prediction's last latent."""
        g = torch.Generator().manual_seed(1)
        cands = torch.randn(4, self.config["horizon"], self.block_dim, generator=g).to(self.device)
        full = self.model.predict(self.goal, cands)[:, -1:]
        scale = max(full.abs().max().item(), 1.0)
        for name, last in (
            ("predict_terminal", self.model.predict_terminal(self.goal, cands)),
            ("predict_terminal_shared", self.model.predict_terminal_shared(self.model.plan_anchor(self.goal), cands)),
        ):
            err = (full - last).abs().max().item()
            if err > 1e-4 * scale:
                raise RuntimeError(f"{name} differs from predict by {err:.3g} (scale {scale:.3g})")

    def compiled(self):
        """torch.compile of the three verbs (inductor, default mode). Freezing (weights folded
        as constants, oneDNN weight prepacking) is what PyTorch recommends for CPU inference; it
        is tried first, and plain inductor is the fallback."""
        if "torch-compile" not in self.verbs:
            import torch._inductor.config as inductor

            m = self.model
            inductor.freezing = True
            self.compile_note = "inductor, freezing"
            verbs = tuple(torch.compile(f) for f in (m.encode, m.plan_anchor, m.predict_terminal_shared))
            try:
                self.plan(*verbs, seed=0)  # compile now, outside any timing
            except Exception as e:  # a failed freeze: retry without it
                torch._dynamo.reset()
                inductor.freezing = False
                self.compile_note = f"inductor (freezing failed: {type(e).__name__})"
                verbs = tuple(torch.compile(f) for f in (m.encode, m.plan_anchor, m.predict_terminal_shared))
                self.plan(*verbs, seed=0)
            self.verbs["torch-compile"] = verbs
        return self.verbs["torch-compile"]

    @torch.inference_mode()
    def cem(self, encode, anchor, predict, seed, observe=None):
        """One plan: (timings, the final mean [H, 5A]). `observe(z0, cands, costs)` (outside the
        timings' interest: --check-shared only) sees every iteration's candidates and costs."""
        a = self.args
        h, bd, dev = self.config["horizon"], self.block_dim, self.device
        g = torch.Generator(device=dev).manual_seed(seed)
        sync(dev)
        t0 = time.perf_counter()
        z0 = encode(self.frame)
        sync(dev)
        td = time.perf_counter()
        shared = anchor(z0)  # once per plan: dynamics work, as in the Rust engine's first call
        sync(dev)
        dynamics = time.perf_counter() - td
        mean, std = torch.zeros(h, bd, device=dev), torch.ones(h, bd, device=dev)
        iteration_s = []
        for _ in range(a.iterations):
            ti = time.perf_counter()
            cands = mean + std * torch.randn(a.samples, h, bd, generator=g, device=dev)
            cands[0] = mean
            sync(dev)
            td = time.perf_counter()
            zhat = predict(shared, cands)
            sync(dev)
            dynamics += time.perf_counter() - td
            costs = (zhat[:, -1] - self.goal).pow(2).sum(-1)
            elites = cands[torch.topk(costs, a.elites, largest=False).indices]
            mean, std = elites.mean(0), elites.std(0)  # std is unbiased
            sync(dev)
            iteration_s.append(time.perf_counter() - ti)
            if observe is not None:
                observe(z0, cands, costs)
        return {"plan_s": time.perf_counter() - t0, "dynamics_s": dynamics, "iteration_s": iteration_s}, mean

    def plan(self, encode, anchor, predict, seed):
        return self.cem(encode, anchor, predict, seed)[0]

    def run(self, engine, seed):
        if engine not in self.verbs and engine != "torch-compile":
            raise ValueError(f"unknown engine {engine} (known: {', '.join(ENGINES + (UNSHARED,))})")
        return self.plan(*(self.compiled() if engine == "torch-compile" else self.verbs[engine]), seed)

    @torch.inference_mode()
    def check_shared(self, seed):
        """The shared-anchor path against the plain one (see the module docstring)."""
        plain = self.model.predict_terminal
        worst, same_elites, iterations = 0.0, 0, 0

        def observe(z0, cands, costs):
            nonlocal worst, same_elites, iterations
            ref = (plain(z0, cands)[:, -1] - self.goal).pow(2).sum(-1)
            worst = max(worst, ((costs - ref).abs() / ref.abs().clamp(min=1.0)).max().item())
            k = self.args.elites
            picked = set(torch.topk(costs, k, largest=False).indices.tolist())
            same_elites += picked == set(torch.topk(ref, k, largest=False).indices.tolist())
            iterations += 1

        _, mean_shared = self.cem(*self.verbs["torch-eager"], seed, observe)
        _, mean_plain = self.cem(*self.verbs[UNSHARED], seed)
        return {
            "model": model_name(self.config),
            "cost_rel_diff_max": worst,
            "iterations_with_same_elites": f"{same_elites}/{iterations}",
            "final_mean_abs_diff_max": (mean_shared - mean_plain).abs().max().item(),
            "ok": worst <= SHARED_TOL,
        }

    @torch.inference_mode()
    def flops(self, shared=True):
        """Matmul/attention FLOPs of one terminal-latent prediction of all candidates (what a CEM
        iteration runs; the anchor's once-per-plan work not included), counted by PyTorch from
        the shapes of the ops it runs. (Its attention count is 4 x queries x keys x width, the
        causal mask's hidden half included, where ours counts the keys a query sees: at paper
        size 0.05% of Fast-LeWM's total.)"""
        cands = torch.zeros(self.args.samples, self.config["horizon"], self.block_dim, device=self.device)
        z0 = torch.zeros(1, self.config["latent_dim"], device=self.device)
        _, anchor, predict = self.verbs["torch-eager" if shared else UNSHARED]
        a = anchor(z0)
        with FlopCounterMode(display=False) as counter:
            predict(a, cands)
        return counter.get_total_flops()

    def describe(self):
        return {
            "model": model_name(self.config),
            "parameters": self.model.parameter_counts(),
            "total": sum(self.model.parameter_counts().values()),
            "flop_per_iteration": self.flops(),
            "flop_per_iteration_unshared": self.flops(shared=False),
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


def device_name(device):
    """What the torch device is: `cpu`, or the GPU's name."""
    d = torch.device(device)
    return torch.cuda.get_device_name(d) if d.type == "cuda" else "cpu"


def serve(benches, args):
    """Line protocol for the Rust benchmark: a ready line, then one reply per request line."""
    by_name = {model_name(b.config): b for b in benches}
    ready = {"ready": True, "torch": torch.__version__, "threads": torch.get_num_threads(), "device": device_name(args.device)}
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
    p.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:N")
    p.add_argument(
        "--engines", default=",".join(ENGINES), help=f"standalone mode: engines to time ({UNSHARED} too)"
    )
    p.add_argument("--serve", action="store_true", help="answer plan requests on stdin (see above)")
    p.add_argument("--check-shared", action="store_true", help="check the shared-anchor path (see above)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    benches = []
    for path in args.config:
        with open(path) as f:
            benches.append(Bench(json.load(f), args))
    if args.check_shared:
        checks = [b.check_shared(args.seed + 1) for b in benches]
        print(json.dumps({"torch": torch.__version__, "checks": checks}))
        sys.exit(0 if all(c["ok"] for c in checks) else 1)
    (serve if args.serve else standalone)(benches, args)


if __name__ == "__main__":
    main()
