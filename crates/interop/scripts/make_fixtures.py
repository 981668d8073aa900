"""Parity fixtures for `fastlewm import-lewm`, written from SPEC §2 (not from LeWM's code).

Builds the LeWM world model in PyTorch with the module layout of LeWM's released checkpoints,
so its state_dict has LeWM's keys (`encoder.embeddings.*`, `encoder.encoder.layer.N.*`,
`encoder.layernorm.*`, `projector.net.*`, `action_encoder.*`, `predictor.*`, `pred_proj.net.*`,
BatchNorm running stats and `num_batches_tracked` included), draws random weights for a small
config, and saves:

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
`EXPORT/weights.pt` and `EXPORT/config.json` into this model with `load_state_dict(strict=True)`
and checks its latents and rollouts against the fixtures in DIR (max abs diff <= 1e-4).
"""

import argparse
import json
import pathlib

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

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

# LeWM at paper size (SPEC §2.3), only to check the key and parameter counts.
PAPER = {
    "encoder": {"size": "tiny", "patch_size": 14, "image_size": 224},
    "predictor": {"num_frames": 3, "depth": 6, "heads": 16, "mlp_dim": 2048, "input_dim": 192,
                  "hidden_dim": 192, "output_dim": 192, "dim_head": 64, "dropout": 0.1, "emb_dropout": 0.0},
    "action_encoder": {"input_dim": 10, "emb_dim": 192},
    "projector": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048},
    "pred_proj": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048},
}


class Holder(nn.Module):
    """A named container (gives the state_dict HF's nesting)."""

    def __init__(self, **children):
        super().__init__()
        for name, child in children.items():
            setattr(self, name, child)


# ------------------------------------------------------------------ HF-style ViT (SPEC §2.1)


class VitLayer(nn.Module):
    def __init__(self, w, heads, mlp):
        super().__init__()
        self.heads = heads
        self.attention = Holder(
            attention=Holder(query=nn.Linear(w, w), key=nn.Linear(w, w), value=nn.Linear(w, w)),
            output=Holder(dense=nn.Linear(w, w)),
        )
        self.intermediate = Holder(dense=nn.Linear(w, mlp))
        self.output = Holder(dense=nn.Linear(mlp, w))
        self.layernorm_before = nn.LayerNorm(w, eps=1e-12)
        self.layernorm_after = nn.LayerNorm(w, eps=1e-12)

    def forward(self, x):
        b, t, w = x.shape
        h = self.layernorm_before(x)
        a = self.attention.attention
        q, k, v = (lin(h).view(b, t, self.heads, w // self.heads).transpose(1, 2) for lin in (a.query, a.key, a.value))
        y = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, t, w)
        x = x + self.attention.output.dense(y)
        return x + self.output.dense(F.gelu(self.intermediate.dense(self.layernorm_after(x))))


class Vit(nn.Module):
    def __init__(self, e):
        super().__init__()
        w, p = e.get("hidden_size", 192), e["patch_size"]
        depth, heads = e.get("num_hidden_layers", 12), e.get("num_attention_heads", 3)
        patches = (e["image_size"] // p) ** 2
        self.embeddings = Holder(
            cls_token=nn.Parameter(torch.zeros(1, 1, w)),
            position_embeddings=nn.Parameter(torch.zeros(1, patches + 1, w)),
            patch_embeddings=Holder(projection=nn.Conv2d(3, w, kernel_size=p, stride=p)),
        )
        self.encoder = Holder(layer=nn.ModuleList(VitLayer(w, heads, e.get("intermediate_size", 4 * w))
                                                  for _ in range(depth)))
        self.layernorm = nn.LayerNorm(w, eps=1e-12)

    def forward(self, frames):
        mean = torch.tensor(IMAGENET_MEAN, dtype=frames.dtype).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD, dtype=frames.dtype).view(1, 3, 1, 1)
        x = (frames.permute(0, 3, 1, 2) / 255.0 - mean) / std
        emb = self.embeddings
        x = emb.patch_embeddings.projection(x).flatten(2).transpose(1, 2)
        x = torch.cat([emb.cls_token.expand(x.shape[0], -1, -1), x], 1) + emb.position_embeddings
        for layer in self.encoder.layer:
            x = layer(x)
        return self.layernorm(x)[:, 0]


# ------------------------------------------------------------------ LeWM dynamics (SPEC §2.2-2.3)


def modulate(x, shift, scale):
    return x * (1 + scale) + shift


class Attention(nn.Module):
    """Own affine LayerNorm, bias-free qkv, causal heads, output linear."""

    def __init__(self, d, heads, dim_head):
        super().__init__()
        self.heads = heads
        self.norm = nn.LayerNorm(d)
        self.to_qkv = nn.Linear(d, 3 * heads * dim_head, bias=False)
        self.to_out = nn.Sequential(nn.Linear(heads * dim_head, d), nn.Dropout(0.0))

    def forward(self, x):
        b, t, _ = x.shape
        q, k, v = (c.view(b, t, self.heads, -1).transpose(1, 2) for c in self.to_qkv(self.norm(x)).chunk(3, -1))
        y = F.scaled_dot_product_attention(q, k, v, is_causal=True)
        return self.to_out(y.transpose(1, 2).reshape(b, t, -1))


class ConditionalBlock(nn.Module):
    def __init__(self, d, heads, dim_head, mlp):
        super().__init__()
        self.attn = Attention(d, heads, dim_head)
        self.mlp = Holder(net=nn.Sequential(nn.LayerNorm(d), nn.Linear(d, mlp), nn.GELU(), nn.Dropout(0.0),
                                            nn.Linear(mlp, d), nn.Dropout(0.0)))
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 6 * d))

    def forward(self, x, c):
        sa, ca, ga, sm, cm, gm = self.adaLN_modulation(c).chunk(6, -1)
        x = x + ga * self.attn(modulate(self.norm1(x), sa, ca))
        return x + gm * self.mlp.net(modulate(self.norm2(x), sm, cm))


class Predictor(nn.Module):
    def __init__(self, p):
        super().__init__()
        d = p["input_dim"]
        self.pos_embedding = nn.Parameter(torch.zeros(1, p["num_frames"], d))
        self.transformer = Holder(
            norm=nn.LayerNorm(d),
            layers=nn.ModuleList(ConditionalBlock(d, p["heads"], p["dim_head"], p["mlp_dim"])
                                 for _ in range(p["depth"])),
        )

    def forward(self, x, c):
        x = x + self.pos_embedding[:, : x.shape[1]]
        for block in self.transformer.layers:
            x = block(x, c)
        return self.transformer.norm(x)


class Embedder(nn.Module):
    """Conv1d(5A -> 10, k=1) -> Linear(10 -> 4D) -> SiLU -> Linear(4D -> D)."""

    def __init__(self, a):
        super().__init__()
        d, smoothed = a["emb_dim"], a.get("smoothed_dim", 10)
        self.patch_embed = nn.Conv1d(a["input_dim"], smoothed, kernel_size=1)
        self.embed = nn.Sequential(nn.Linear(smoothed, 4 * d), nn.SiLU(), nn.Linear(4 * d, d))

    def forward(self, blocks):
        return self.embed(self.patch_embed(blocks.transpose(1, 2)).transpose(1, 2))


class Mlp(nn.Module):
    def __init__(self, m):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(m["input_dim"], m["hidden_dim"]), nn.BatchNorm1d(m["hidden_dim"]),
                                 nn.GELU(), nn.Linear(m["hidden_dim"], m["output_dim"]))

    def forward(self, x):
        return self.net(x)


class Lewm(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.history = cfg["predictor"]["num_frames"]
        self.encoder = Vit(cfg["encoder"])
        self.predictor = Predictor(cfg["predictor"])
        self.action_encoder = Embedder(cfg["action_encoder"])
        self.projector = Mlp(cfg["projector"])
        self.pred_proj = Mlp(cfg["pred_proj"])

    def encode(self, frames):
        return self.projector(self.encoder(frames))

    def step(self, latents, act):
        """Teacher-forced: every window token through predictor and pred_proj."""
        b, t, d = latents.shape
        return self.pred_proj(self.predictor(latents, act).reshape(b * t, d)).view(b, t, d)

    def rollout(self, z, blocks):
        """From z [B, D] alone: H autoregressive steps, context cut to the last `history` pairs."""
        act = self.action_encoder(blocks)
        latents = z.unsqueeze(1)
        for step in range(blocks.shape[1]):
            start = max(0, step + 1 - self.history)
            out = self.step(latents[:, start:], act[:, start: step + 1])
            latents = torch.cat([latents, out[:, -1:]], 1)
        return latents[:, 1:]


@torch.no_grad()
def randomise(model, g):
    """Non-trivial weights everywhere: AdaLN no longer zero, norms and BatchNorm stats off 1/0."""
    for module in model.modules():
        if isinstance(module, (nn.LayerNorm, nn.BatchNorm1d)) and module.weight is not None:
            module.weight.copy_(1 + 0.1 * torch.randn(module.weight.shape, generator=g))
            module.bias.copy_(0.1 * torch.randn(module.bias.shape, generator=g))
        if isinstance(module, nn.BatchNorm1d):
            module.running_mean.copy_(0.1 * torch.randn(module.running_mean.shape, generator=g))
            module.running_var.copy_(0.5 + 1.5 * torch.rand(module.running_var.shape, generator=g))
            module.num_batches_tracked.fill_(1234)
        if isinstance(module, ConditionalBlock):
            lin = module.adaLN_modulation[1]
            lin.weight.copy_(0.3 * torch.randn(lin.weight.shape, generator=g))
            lin.bias.copy_(0.3 * torch.randn(lin.bias.shape, generator=g))
    emb = model.encoder.embeddings
    emb.cls_token.copy_(0.5 * torch.randn(emb.cls_token.shape, generator=g))
    emb.position_embeddings.copy_(0.5 * torch.randn(emb.position_embeddings.shape, generator=g))
    model.predictor.pos_embedding.copy_(torch.randn(model.predictor.pos_embedding.shape, generator=g))


def check_export(export, fixtures):
    """Our exported checkpoint, loaded strictly into LeWM's layout, reproduces the fixtures."""
    cfg = json.loads((export / "config.json").read_text())
    model = Lewm(cfg)
    model.load_state_dict(torch.load(export / "weights.pt"), strict=True)
    model = model.double().eval()
    frames = torch.from_numpy(np.load(fixtures / "frames.npy")).double()
    candidates = torch.from_numpy(np.load(fixtures / "candidates.npy")).double()
    with torch.no_grad():
        latents = model.encode(frames)
        rollout = model.rollout(latents[:1].expand(candidates.shape[0], -1), candidates)
    diffs = {
        "latents": float(np.abs(latents.numpy() - np.load(fixtures / "latents.npy")).max()),
        "rollout": float(np.abs(rollout.numpy() - np.load(fixtures / "rollout.npy")).max()),
    }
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

    paper = Lewm(PAPER)
    keys, params = len(paper.state_dict()), sum(p.numel() for p in paper.parameters())
    assert (keys, params) == (303, 18_034_478), (keys, params)

    cfg = SMALL if args.size == "small" else PAPER
    model = Lewm(cfg)
    g = torch.Generator().manual_seed(args.seed)
    randomise(model, g)
    model.eval()
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), args.out / "weights.pt")
    (args.out / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")

    s, block = cfg["encoder"]["image_size"], cfg["action_encoder"]["input_dim"]
    frames = torch.randint(0, 256, (4, s, s, 3), generator=g, dtype=torch.uint8)
    context_blocks = torch.randn(1, 3, block, generator=g)
    candidates = torch.randn(8, 5, block, generator=g)

    ref = model.double()
    with torch.no_grad():
        latents = ref.encode(frames.double())
        one_step = ref.step(latents[None, :3], ref.action_encoder(context_blocks.double()))
        rollout = ref.rollout(latents[:1].expand(8, -1), candidates.double())
        costs = ((rollout[:, -1] - latents[3]) ** 2).sum(-1)

    def save(name, t, dtype=np.float32):
        np.save(args.out / f"{name}.npy", t.numpy().astype(dtype))

    save("frames", frames, np.uint8)
    save("latents", latents)
    save("context_blocks", context_blocks)
    save("one_step", one_step)
    save("candidates", candidates)
    save("rollout", rollout)
    save("costs", costs)
    print(f"wrote {args.out}: {len(model.state_dict())} keys, {sum(p.numel() for p in model.parameters())} parameters")


if __name__ == "__main__":
    main()
