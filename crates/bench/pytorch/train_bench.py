"""The training step of `fastlewm train`, in PyTorch (eager and torch.compile), for
`fastlewm bench train --compare-torch`.

One step = encode every frame of a clip batch (ViT + projector, BatchNorm on batch statistics),
the prediction loss (LeWM: teacher-forced over the history window; Fast-LeWM: the dense prefix
loss from the first latent; targets not detached), SIGReg on fresh unit projections, total =
prediction + lambda * SIGReg, backward, global grad-norm clipping to 1.0 and AdamW (lr 5e-5,
weight decay 1e-3, betas 0.9/0.999, eps 1e-8), in fp32 with torch.set_num_threads(threads), on
`--device` (cpu, or cuda: each step's time then waits for the GPU).
This is docs/model.md §2.5-2.6 as the Rust trainer implements it (crates/train/src/trainer.rs).

Driven by the Rust command: started with one `--job` JSON per model ({"config": ModelConfig,
"batch", "steps", "image_size", "block_dim", "frames": path of uint8 [B, T, S, S, 3],
"actions": path of f32 [B, T, block_dim]}), so both sides train on the same clip batch. It
prints one JSON line when ready (parameter counts, FLOPs of one step), then answers each
request line {"model": ..., "engine": "torch-eager"|"torch-compile", "steps": n, "seed": s}
with {"step_s": [...], "loss": [...]}, or {"error": "..."}.
"""

import argparse
import json
import math
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from models import LewmDynamics, WorldModel

ENGINES = ("torch-eager", "torch-compile")
KNOTS = 17
T_MAX = 3.0


def knots_and_weights():
    """Knots linspace(0, 3, 17) and trapezoid weights times the Gaussian window exp(-t^2/2)."""
    dt = T_MAX / (KNOTS - 1)
    t = torch.tensor([dt * k for k in range(KNOTS)])
    trapezoid = torch.full((KNOTS,), 2 * dt)
    trapezoid[0] = trapezoid[-1] = dt
    return t, trapezoid * torch.exp(-t * t / 2)


KNOTS_T, KNOTS_W = knots_and_weights()


def sigreg(z, projections):
    """SIGReg (docs/model.md §2.5) of z [T, B, D] along unit projections [D, K]: the mean over T and K of
    B * sum_k w_k ((mean_b cos(t_k x) - exp(-t_k^2 / 2))^2 + (mean_b sin(t_k x))^2)."""
    t, w = KNOTS_T.to(z.dtype), KNOTS_W.to(z.dtype)
    tx = (z @ projections).unsqueeze(-1) * t
    err = (tx.cos().mean(1) - torch.exp(-t * t / 2)) ** 2 + tx.sin().mean(1) ** 2
    return ((err * w).sum(-1) * z.shape[1]).mean()


class Objective(nn.Module):
    """The training loss of a clip batch (what `WorldModel::loss_with_projections` computes)."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        c = model.config
        self.lam, self.horizon, self.variant = c["sigreg_lambda"], c["horizon"], c["variant"]

    def forward(self, frames, actions, projections):
        b, t = frames.shape[:2]
        dyn = self.model.dynamics
        terminal = not isinstance(dyn, LewmDynamics) and self.variant == "terminal-only"
        if terminal and t > 2:
            # Terminal-only encodes the clip's two ends alone, as the release does.
            frames = torch.stack([frames[:, 0], frames[:, t - 1]], 1)
        tf = frames.shape[1]
        latents = self.model.encode(frames.flatten(0, 1)).view(b, tf, -1)
        if isinstance(dyn, LewmDynamics):
            n = t - 1
            pred = dyn.predict_window(latents[:, :n], dyn.action_encoder(actions[:, :n]))
            prediction = F.mse_loss(pred, latents[:, 1:])
        else:
            h = min(self.horizon, t - 1)
            # Terminal-only predicts the last prefix alone (pred_proj's BatchNorm sees those rows).
            pred = dyn(latents[:, 0], actions[:, :h], last_only=terminal)
            if terminal:
                prediction = F.mse_loss(pred[:, -1], latents[:, -1])
            else:
                prediction = F.mse_loss(pred, latents[:, 1 : h + 1])
        reg = sigreg(latents.transpose(0, 1), projections)
        return prediction + self.lam * reg, prediction, reg


class Trainer:
    """One model, its optimizer, the clip batch, and the eager / compiled objective."""

    def __init__(self, job, seed, device):
        self.config = c = job["config"]
        self.name = "lewm" if c["kind"] == "lewm" else "fast-lewm"
        self.device = torch.device(device)
        torch.manual_seed(seed)
        self.model = WorldModel(c).train().to(self.device)
        self.objective = Objective(self.model)
        b, t, s, bd = job["batch"], job["steps"], job["image_size"], job["block_dim"]
        frames = np.fromfile(job["frames"], dtype=np.uint8)
        actions = np.fromfile(job["actions"], dtype=np.float32)
        if frames.size != b * t * s * s * 3 or actions.size != b * t * bd:
            raise ValueError(f"{job['frames']}: batch files do not hold [{b}, {t}, {s}, {s}, 3] + [{b}, {t}, {bd}]")
        self.frames = torch.from_numpy(frames).view(b, t, s, s, 3).to(self.device)
        self.actions = torch.from_numpy(actions).view(b, t, bd).to(self.device)
        self.batch = b
        # foreach=True: the multi-tensor AdamW, faster on CPU than the per-tensor default.
        self.optim = torch.optim.AdamW(
            self.model.parameters(), lr=5e-5, betas=(0.9, 0.999), eps=1e-8, weight_decay=1e-3, foreach=True
        )
        self.forwards = {"torch-eager": self.objective}
        self.compile_note = None

    def projections(self, generator):
        a = torch.randn(self.config["latent_dim"], self.config["sigreg_projections"], generator=generator)
        return (a / a.norm(dim=0, keepdim=True)).to(self.device)

    def forward_for(self, engine):
        if engine not in ENGINES:
            raise ValueError(f"unknown engine {engine} (known: {', '.join(ENGINES)})")
        if engine not in self.forwards:
            self.forwards[engine] = torch.compile(self.objective)
            self.compile_note = "torch.compile (inductor, default mode) of the loss; backward by AOTAutograd"
        return self.forwards[engine]

    def step(self, forward, projections):
        self.optim.zero_grad(set_to_none=True)
        total, _, _ = forward(self.frames, self.actions, projections)
        loss = total.item()
        if not math.isfinite(loss):
            raise FloatingPointError(f"non-finite loss {loss}")
        total.backward()
        nn.utils.clip_grad_norm_(self.model.parameters(), 1.0, foreach=True)
        self.optim.step()
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        return loss

    def run(self, engine, steps, seed):
        forward = self.forward_for(engine)
        g = torch.Generator().manual_seed(seed)
        times, losses = [], []
        for _ in range(steps):
            projections = self.projections(g)
            t0 = time.perf_counter()
            losses.append(self.step(forward, projections))
            times.append(time.perf_counter() - t0)
        return {"step_s": times, "loss": losses, "note": self.compile_note if engine == "torch-compile" else None}

    def flops_per_step(self):
        """Matmul/conv/attention FLOPs of one forward + backward, counted by torch (no update)."""
        counter = FlopCounterMode(display=False)
        with counter:
            total, _, _ = self.objective(self.frames, self.actions, self.projections(torch.Generator().manual_seed(0)))
            total.backward()
        self.optim.zero_grad(set_to_none=True)
        return counter.get_total_flops()

    def describe(self):
        counts = self.model.parameter_counts()
        return {
            "model": self.name,
            "parameters": counts,
            "total": sum(counts.values()),
            "flop_per_step": self.flops_per_step(),
        }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--job", action="append", required=True, help="a job JSON file (see above; repeatable)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:N")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    trainers = {}
    for path in args.job:
        with open(path) as f:
            t = Trainer(json.load(f), args.seed, args.device)
        trainers[t.name] = t
    d = torch.device(args.device)
    name = torch.cuda.get_device_name(d) if d.type == "cuda" else "cpu"
    ready = {"ready": True, "torch": torch.__version__, "threads": torch.get_num_threads(), "device": name}
    ready["models"] = [t.describe() for t in trainers.values()]
    print(json.dumps(ready), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            out = trainers[req["model"]].run(req["engine"], req["steps"], req["seed"])
        except Exception as ex:
            out = {"error": f"{type(ex).__name__}: {ex}".splitlines()[0]}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
