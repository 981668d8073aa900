"""Parity fixtures for `fastlewm import-lewm`, written from docs/model.md §2 (not from LeWM's code).

Builds the LeWM world model from the project's one PyTorch module set
(`crates/bench/pytorch/models.py`, the network `bench plan --compare-torch` times), draws random
weights for a small config, and saves them under the keys of LeWM's released checkpoints
(`models.lewm_state_dict`: `encoder.embeddings.*`, `encoder.encoder.layer.N.*`,
`encoder.layernorm.*`, `projector.net.*`, `action_encoder.*`, `predictor.*`, `pred_proj.net.*`,
BatchNorm running stats and `num_batches_tracked` included), with:

    weights.pt            the state_dict (torch.save, zip format)
    config.json           LeWM's model config (the layout of the released config.json)
    frames.npy            [4, S, S, 3] uint8 input frames
    latents.npy           [4, D] encoder + projector latents (BatchNorm in eval mode)
    context_blocks.npy    [1, 3, 5A] action blocks for the teacher-forced step
    one_step.npy          [1, 3, D] teacher-forced predictions from latents[0:3] and those blocks
    candidates.npy        [8, 5, 5A] action-block sequences
    rollout.npy           [8, 5, D] 5-step autoregressive rollouts from latents[0] (history 3)
    costs.npy             [8] CEM costs ||zhat_5 - latents[3]||^2

Outputs are computed in float64 from the float32 weights, so they are the exact answer for
the stored weights. Usage: python make_fixtures.py --out DIR [--seed 0]

`--check-export EXPORT --out DIR` goes the other way: it loads `fastlewm export-lewm`'s
`EXPORT/weights.pt` and `EXPORT/config.json` into this model (`models.load_lewm_state_dict`,
strict) and checks its latents, teacher-forced step, rollouts and costs against the fixtures in
DIR (max abs diff <= 1e-4). `--check-export DIR --out DIR` checks a fixture directory against
itself: that the module set reproduces fixtures made earlier (the committed ones were made by
a network this script once defined itself).
"""

import argparse
import json
import pathlib
import sys

import numpy as np
import torch
from torch import nn

# The one PyTorch module set (crates/bench/pytorch/models.py).
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "bench" / "pytorch"))
from models import ConditionalBlock, WorldModel, config_from_lewm, lewm_state_dict, load_lewm_state_dict  # noqa: E402

# The small config of the fixtures: 32 px frames, 8 px patches, a 2-layer 48-wide ViT, a 2-layer
# predictor with 2 heads of 16, A = 2 and frameskip 5.
SMALL = {
    "encoder": {"size": "tiny", "patch_size": 8, "image_size": 32, "hidden_size": 48,
                "num_hidden_layers": 2, "num_attention_heads": 3, "intermediate_size": 192},
    "predictor": {"num_frames": 3, "depth": 2, "heads": 2, "mlp_dim": 128, "input_dim": 48,
                  "hidden_dim": 48, "output_dim": 48, "dim_head": 16, "dropout": 0.1, "emb_dropout": 0.0},
    "action_encoder": {"input_dim": 10, "emb_dim": 48},
    "projector": {"input_dim": 48, "output_dim": 48, "hidden_dim": 64},
    "pred_proj": {"input_dim": 48, "output_dim": 48, "hidden_dim": 64},
}

# LeWM at paper size (docs/model.md §2.3), only to check the key and parameter counts.
PAPER = {
    "encoder": {"size": "tiny", "patch_size": 14, "image_size": 224},
    "predictor": {"num_frames": 3, "depth": 6, "heads": 16, "mlp_dim": 2048, "input_dim": 192,
                  "hidden_dim": 192, "output_dim": 192, "dim_head": 64, "dropout": 0.1, "emb_dropout": 0.0},
    "action_encoder": {"input_dim": 10, "emb_dim": 192},
    "projector": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048},
    "pred_proj": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048},
}


def lewm_model(cfg):
    """The LeWM world model of a LeWM model config (frameskip 5), from models.py."""
    return WorldModel(config_from_lewm(cfg, frameskip=5))


@torch.no_grad()
def randomise(model, g):
    """Non-trivial weights everywhere: AdaLN no longer zero, norms and BatchNorm stats off 1/0
    (the rest keeps PyTorch's default initialisation)."""
    for module in model.modules():
        if isinstance(module, (nn.LayerNorm, nn.BatchNorm1d)) and module.weight is not None:
            module.weight.copy_(1 + 0.1 * torch.randn(module.weight.shape, generator=g))
            module.bias.copy_(0.1 * torch.randn(module.bias.shape, generator=g))
        if isinstance(module, nn.BatchNorm1d):
            module.running_mean.copy_(0.1 * torch.randn(module.running_mean.shape, generator=g))
            module.running_var.copy_(0.5 + 1.5 * torch.rand(module.running_var.shape, generator=g))
            module.num_batches_tracked.fill_(1234)
        if isinstance(module, ConditionalBlock):
            module.adaln.weight.copy_(0.3 * torch.randn(module.adaln.weight.shape, generator=g))
            module.adaln.bias.copy_(0.3 * torch.randn(module.adaln.bias.shape, generator=g))
    enc = model.encoder
    enc.cls_token.copy_(0.5 * torch.randn(enc.cls_token.shape, generator=g))
    enc.pos_embed.copy_(0.5 * torch.randn(enc.pos_embed.shape, generator=g))
    pos = model.dynamics.predictor.pos_embed
    pos.copy_(torch.randn(pos.shape, generator=g))


@torch.no_grad()
def outputs(model, frames, context_blocks, candidates):
    """What the fixtures hold, from a float64 model: latents, the teacher-forced step of
    latents[0:3] with the context blocks, the rollouts from latents[0] and their CEM costs
    against latents[3]."""
    dyn = model.dynamics
    latents = model.encode(frames)
    one_step = dyn.predict_window(latents[None, :3], dyn.action_encoder(context_blocks.double()))
    rollout = model.predict(latents[:1], candidates.double())
    costs = ((rollout[:, -1] - latents[3]) ** 2).sum(-1)
    return {"latents": latents, "one_step": one_step, "rollout": rollout, "costs": costs}


def check_export(export, fixtures):
    """A checkpoint under LeWM's keys (our export, or the fixtures' own weights.pt), loaded
    strictly into the module set, reproduces the fixtures in `fixtures`."""
    model = lewm_model(json.loads((export / "config.json").read_text()))
    load_lewm_state_dict(model, torch.load(export / "weights.pt"))
    model = model.double().eval()
    load = lambda name: torch.from_numpy(np.load(fixtures / f"{name}.npy"))  # noqa: E731
    got = outputs(model, load("frames"), load("context_blocks"), load("candidates"))
    diffs = {name: float((t - load(name).double()).abs().max()) for name, t in got.items()}
    print(json.dumps(diffs))
    assert all(d <= 1e-4 for d in diffs.values()), diffs


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True, type=pathlib.Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check-export", type=pathlib.Path)
    parser.add_argument("--size", choices=["small", "paper"], default="small",
                        help="paper: LeWM's released sizes (72 MB of weights; not committed)")
    args = parser.parse_args()
    if args.check_export:
        check_export(args.check_export, args.out)
        return
    torch.manual_seed(args.seed)

    paper = lewm_state_dict(lewm_model(PAPER))
    keys = len(paper)
    params = sum(t.numel() for k, t in paper.items() if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    assert (keys, params) == (303, 18_034_478), (keys, params)

    cfg = SMALL if args.size == "small" else PAPER
    model = lewm_model(cfg)
    g = torch.Generator().manual_seed(args.seed)
    randomise(model, g)
    model.eval()
    args.out.mkdir(parents=True, exist_ok=True)
    state = lewm_state_dict(model)
    torch.save(state, args.out / "weights.pt")
    (args.out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")

    s, block = cfg["encoder"]["image_size"], cfg["action_encoder"]["input_dim"]
    frames = torch.randint(0, 256, (4, s, s, 3), generator=g, dtype=torch.uint8)
    context_blocks = torch.randn(1, 3, block, generator=g)
    candidates = torch.randn(8, 5, block, generator=g)
    got = outputs(model.double(), frames, context_blocks, candidates)

    def save(name, t, dtype=np.float32):
        np.save(args.out / f"{name}.npy", t.numpy().astype(dtype))

    save("frames", frames, np.uint8)
    save("context_blocks", context_blocks)
    save("candidates", candidates)
    for name, t in got.items():
        save(name, t)
    print(f"wrote {args.out}: {len(state)} keys, {sum(p.numel() for p in model.parameters())} parameters")


if __name__ == "__main__":
    main()
