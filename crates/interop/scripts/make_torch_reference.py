"""PyTorch's outputs for one of our run directories, for `crates/interop/tests/torch_reference.rs`.

The speed comparison of `fastlewm bench plan --compare-torch` times the PyTorch module set of
`crates/bench/pytorch/models.py`; this script runs that same module set on the weights of one of
our runs (`models.load_run`: the run's `config.json` + burn's `model.safetensors`), so that the
Rust test can show that it computes what our burn model and fused engine compute (max abs
diff <= 1e-4), i.e. that the two sides of the comparison run the same network. Every verb the
benchmark times is covered: `encode`, the plain `predict` / `predict_terminal` and the planner's
`plan_anchor` + `predict_terminal_shared` (the shared anchor's savings).

Usage: python make_torch_reference.py --run RUN [--out DIR] [--seed 0]

With random inputs from `--seed` it writes into DIR (default RUN):

    frames.npy            [4, S, S, 3] uint8 frames
    latents.npy           [4, D] encoder + projector latents (BatchNorm in eval mode)
    blocks.npy            [6, H, 5A] action blocks (z-scored units)
    predictions.npy       [6, H, D] every predicted latent from the anchor latents[0] (LeWM: the
                          autoregressive rollout the planner runs; Fast-LeWM: all H prefixes)
    predictions_rows.npy  [6, H, D] the same from one anchor per candidate, latents[i % 4]
    terminal.npy          [6, 1, D] `predict_terminal` from latents[0] (the latent after all H)
    terminal_shared.npy   [6, 1, D] `predict_terminal_shared` of `plan_anchor(latents[0])`
    costs.npy             [6] the planner's costs ||terminal_shared - latents[3]||^2

Outputs are computed in float64 from the float32 weights, so they are the exact answer for the
stored weights (our float32 outputs then differ by rounding alone); the script also runs every
verb in float32, as the benchmark does, and fails if that strays from float64 by more than 1e-5
(relative to the output's scale). It prints one JSON line of those float32 differences.
"""

import argparse
import json
import pathlib
import sys

import numpy as np
import torch

# The one PyTorch module set (crates/bench/pytorch/models.py).
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench" / "pytorch"))
from models import load_run  # noqa: E402

FRAMES = 4
CANDIDATES = 6
# float32 against float64, relative to the output's scale.
F32_TOL = 1e-5


@torch.no_grad()
def outputs(model, frames, blocks):
    """Every fixture output of `model` (in its own dtype) for these inputs."""
    latents = model.encode(frames)
    anchor = latents[:1]
    rows = latents[torch.arange(blocks.shape[0]) % latents.shape[0]]
    blocks = blocks.to(latents.dtype)
    terminal_shared = model.predict_terminal_shared(model.plan_anchor(anchor), blocks)
    return {
        "latents": latents,
        "predictions": model.predict(anchor, blocks),
        "predictions_rows": model.predict(rows, blocks),
        "terminal": model.predict_terminal(anchor, blocks),
        "terminal_shared": terminal_shared,
        "costs": (terminal_shared[:, -1] - latents[3]).pow(2).sum(-1),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, type=pathlib.Path, help="a fastlewm run directory")
    parser.add_argument("--out", type=pathlib.Path, help="where the .npy files go (default: the run)")
    parser.add_argument("--seed", type=int, default=0, help="of the random frames and action blocks")
    args = parser.parse_args()
    out = args.out or args.run
    out.mkdir(parents=True, exist_ok=True)

    exact = load_run(args.run, torch.float64)
    c = exact.config
    g = torch.Generator().manual_seed(args.seed)
    s, block = c["encoder"]["image_size"], c["frameskip"] * c["action_dim"]
    frames = torch.randint(0, 256, (FRAMES, s, s, 3), generator=g, dtype=torch.uint8)
    blocks = torch.randn(CANDIDATES, c["horizon"], block, generator=g)

    want = outputs(exact, frames, blocks)
    got = outputs(load_run(args.run, torch.float32), frames, blocks)
    diffs = {}
    for name, t in want.items():
        diffs[name] = (got[name].double() - t).abs().max().item() / max(t.abs().max().item(), 1.0)
    print(json.dumps({"run": str(args.run), "model": c["kind"], "variant": c["variant"], "float32_rel_diff": diffs}))
    bad = {k: v for k, v in diffs.items() if v > F32_TOL}
    if bad:
        sys.exit(f"float32 strays from float64 by more than {F32_TOL}: {bad}")

    np.save(out / "frames.npy", frames.numpy())
    np.save(out / "blocks.npy", blocks.numpy())
    for name, t in want.items():
        np.save(out / f"{name}.npy", t.numpy().astype(np.float32))


if __name__ == "__main__":
    main()
