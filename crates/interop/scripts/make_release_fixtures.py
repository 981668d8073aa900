"""Fixtures in the file formats of the Fast-LeWM authors' release, with that release's semantics.

A released checkpoint is a pickle of the release's classes and state dicts under its attribute
names; to test an importer without the release's code, this builds its JEPA from `release/`
(those classes rebuilt under their names; a HuggingFace ViTModel encoder, as `train.py` builds
it), draws random non-trivial weights and saves:

    Fast-lewm_object.ckpt   torch.save(model) of the whole JEPA in train mode (the release's *_object.ckpt)
    Fast-lewm_weights.ckpt  a Lightning checkpoint: state_dict "model." + JEPA keys (+ "sigreg.*")
    weights.pt              the JEPA's plain state_dict
    config.json             the release's constructor arguments, our ModelConfig, counts, inputs
    frames.npy              [4, S, S, 3] uint8
    latents.npy             [4, D] encode() (ImageNet-normalised frames, BatchNorm in eval mode)
    blocks.npy              [8, 5, 5A] action blocks, candidate c = blocks[c] (packed in order)
    prefixes.npy            [8, 5, D] action_encoder(blocks, latent=latents[0])
    predictions.npy         [8, 5, D] predict(latents[0], prefixes): every prefix's latent
    costs.npy               [8] get_cost: ||pred_5 - latents[3]||^2 (consistency weight 0)
    costs_consistency.npy   [8] get_cost with consistency weight 1 and blocks per step [2, 3]

Outputs come from a float64 copy of the float32 weights (exact for the stored weights); the
costs go through the release's own get_cost / rollout / criterion path and are cross-checked
against the direct formulas. Asserts the release's paper-size parameter counts.

Usage: python make_release_fixtures.py --out DIR --size small|paper [--seed 0] [--variant full|no-state-token]
       python make_release_fixtures.py --check-export EXPORT --out DIR
The second form builds the release's JEPA from the constructor arguments in EXPORT/config.json
(as `fastlewm export-lewm` writes them), loads EXPORT/weights.pt with strict=True and checks
that it reproduces the outputs saved in fixture directory DIR (float64, within 1e-4).

Needs torch, numpy and `transformers==5.3.0` (the version the release pins; newer ones rename
the ViT's state-dict keys, e.g. `encoder.layers.N.attention.q_proj`), e.g.
`.cache/torch-venv/bin/pip install transformers==5.3.0`.
"""

import argparse
import copy
import json
import pathlib
import sys

import numpy as np
import torch
from torch import nn
from transformers import ViTConfig, ViTModel

# The release's module names: importing them top-level makes the pickles say `module.X`, `jepa.JEPA`.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent / "release"))
import jepa  # noqa: E402
import module  # noqa: E402

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
ACTION_DIM, FRAMESKIP, HORIZON = 2, 5, 5
FRAMES, CANDIDATES = 4, 8
HOPS = [2, 3]

# Sizes as train.py passes them. Paper: config/train/Fast-lewm.yaml (ViT "tiny" at 224 px, patch
# 14; smoothed_dim 32 and mlp_scale 4 are ActionPrefixEmbedder's defaults, latent token width
# 4 * emb_dim is fixed by the release). Small: the same structure, ~100x fewer parameters;
# encoder width = latent dim as in the paper (else the release adds input/cond projections).
SIZES = {
    "paper": {
        "vit": {"hidden_size": 192, "num_hidden_layers": 12, "num_attention_heads": 3, "intermediate_size": 768,
                "image_size": 224, "patch_size": 14},
        "embed_dim": 192,
        "projector_hidden": 2048,
        "action_prefix": {"smoothed_dim": 32, "mlp_scale": 4, "transformer_depth": 3, "transformer_heads": 6,
                          "transformer_dim_head": 32, "transformer_mlp_dim": 768},
        "predictor": {"depth": 6, "value_heads": 16, "mlp_dim": 2048, "value_dim_head": 64, "dropout": 0.1,
                      "emb_dropout": 0.0, "action_fusion_hidden_dim": 768, "action_fusion_zero_init": True,
                      "token_processing": "batch"},
    },
    "small": {
        "vit": {"hidden_size": 48, "num_hidden_layers": 2, "num_attention_heads": 3, "intermediate_size": 96,
                "image_size": 32, "patch_size": 8},
        "embed_dim": 48,
        "projector_hidden": 64,
        "action_prefix": {"smoothed_dim": 8, "mlp_scale": 2, "transformer_depth": 2, "transformer_heads": 2,
                          "transformer_dim_head": 16, "transformer_mlp_dim": 64},
        "predictor": {"depth": 2, "value_heads": 2, "mlp_dim": 64, "value_dim_head": 24, "dropout": 0.1,
                      "emb_dropout": 0.0, "action_fusion_hidden_dim": 40, "action_fusion_zero_init": True,
                      "token_processing": "batch"},
    },
}

# The release's count at paper size, A = 2 (full model); without the latent token 295,872 fewer.
PAPER_COUNTS = {"encoder": 5_501_376, "projector": 792_768, "action_encoder": 1_802_848,
                "predictor": 9_023_424, "pred_proj": 792_768}
LATENT_TOKEN_PARAMS = 295_872
PARTS = ("encoder", "projector", "action_encoder", "predictor", "pred_proj")


def release_kwargs(size, variant):
    """The constructor arguments of each part, as train.py derives them from its config."""
    s = SIZES[size]
    d, width = s["embed_dim"], s["vit"]["hidden_size"]
    return {
        "encoder": {**s["vit"], "layer_norm_eps": 1e-12},
        "action_encoder": {"input_dim": ACTION_DIM * FRAMESKIP, "emb_dim": d, "use_positional_encoding": True,
                           "temporal_mixer_type": "transformer", **s["action_prefix"],
                           "use_latent_condition": variant == "full", "latent_dim": d},
        "predictor": {"input_dim": d, "hidden_dim": width, "output_dim": width, **s["predictor"]},
        "projector": {"input_dim": width, "output_dim": d, "hidden_dim": s["projector_hidden"]},
        "pred_proj": {"input_dim": width, "output_dim": d, "hidden_dim": s["projector_hidden"]},
    }


def build(size, variant):
    """The release's JEPA for these sizes (float32, PyTorch's default initialisation)."""
    return build_from_kwargs(release_kwargs(size, variant), ACTION_DIM, FRAMESKIP)


def build_from_kwargs(k, action_dim, frameskip):
    """The release's JEPA from its parts' constructor arguments."""
    # spt.backbone.utils.vit_hf: a ViTModel without pooler or mask token, pos-encoding interpolation on.
    encoder = ViTModel(ViTConfig(**k["encoder"]), add_pooling_layer=False, use_mask_token=False)
    encoder.config.interpolate_pos_encoding = True
    action_encoder = module.Embedder(**k["action_encoder"])
    action_encoder.impl.action_base_dim = action_dim
    action_encoder.impl.action_frame_skip = frameskip
    return jepa.JEPA(
        encoder=encoder,
        predictor=module.ARPredictor(**k["predictor"]),
        action_encoder=action_encoder,
        projector=module.MLP(**k["projector"], norm_fn=nn.BatchNorm1d),
        pred_proj=module.MLP(**k["pred_proj"], norm_fn=nn.BatchNorm1d),
    )


def counts(model):
    out = {p: sum(t.numel() for t in getattr(model, p).parameters()) for p in PARTS}
    out["total"] = sum(out.values())
    return out


@torch.no_grad()
def randomise(model, g, std=0.05):
    """Every parameter redrawn (the zero-initialised AdaLN and fusion heads too): norm gammas
    1 + N(0, 0.1^2), norm betas and everything else N(0, std^2), BatchNorm running means
    N(0, std^2) and variances U(0.5, 2)."""
    norms = (nn.LayerNorm, nn.BatchNorm1d)
    for m in model.modules():
        for name, p in m.named_parameters(recurse=False):
            noise = torch.randn(p.shape, generator=g)
            if isinstance(m, norms) and name == "weight":
                p.copy_(1 + 0.1 * noise)
            else:
                p.copy_(std * noise)
        if isinstance(m, nn.BatchNorm1d):
            m.running_mean.copy_(std * torch.randn(m.running_mean.shape, generator=g))
            m.running_var.copy_(0.5 + 1.5 * torch.rand(m.running_var.shape, generator=g))
            m.num_batches_tracked.fill_(1000)
    return model.eval()


def normalise(frames, dtype):
    """uint8 [N, S, S, 3] -> [N, 3, S, S] ImageNet-normalised, as models.py's VitEncoder does it."""
    # The constants as float32 first, as VitEncoder's buffers are before a .double().
    mean = torch.tensor(IMAGENET_MEAN).to(dtype).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).to(dtype).view(1, 3, 1, 1)
    return (frames.permute(0, 3, 1, 2).to(dtype) / 255.0 - mean) / std


@torch.no_grad()
def outputs(model, frames, blocks):
    """The fixtures' outputs of `model` in its own dtype, through the release's verbs."""
    dtype = next(model.parameters()).dtype
    pixels = normalise(frames, dtype)
    latents = model.encode({"pixels": pixels[None]})["emb"][0]
    n = blocks.shape[0]
    z0 = latents[:1].expand(n, -1)
    prefixes = model.action_encoder(blocks.to(dtype), latent=z0[:, None])
    predictions = model.predict(z0, prefixes)
    # The planner's layout: [B = 1, S = candidates, T = 1 step, 5 blocks * 5A].
    cands = blocks.to(dtype).reshape(1, n, 1, -1)

    def plan_info(**extra):
        return {"pixels": pixels[None, None, :1], "goal": pixels[None, None, 3:4], "action": cands[:, :1], **extra}

    costs = model.get_cost(plan_info(consistency_loss_weight=0.0), cands)[0]
    costs_consistency = model.get_cost(
        plan_info(consistency_loss_weight=1.0, action_num_blocks_per_step=list(HOPS)), cands)[0]
    dense = model.rollout({"pixels": pixels[None, None, :1], "return_intermediate_latents": True}, cands)
    return {
        "latents": latents, "prefixes": prefixes, "predictions": predictions, "costs": costs,
        "costs_consistency": costs_consistency,
        "_trajectory": dense["predicted_emb_trajectory"][0, :, 1:],
        "_hops": model.rollout_action_num_blocks_per_step(latents[:1].expand(n, -1)[None, :, None], cands, HOPS)[0, :, -1],
    }


def our_model_config(size, variant):
    """models.py's / the Rust ModelConfig for the same network (crates/model/src/config.rs)."""
    k = release_kwargs(size, variant)
    e, a, p = k["encoder"], k["action_encoder"], k["predictor"]
    d = a["emb_dim"]
    fast = {
        "token_dim": a["smoothed_dim"], "token_hidden": a["mlp_scale"] * d, "latent_hidden": 4 * d,
        "prefix_depth": a["transformer_depth"], "prefix_heads": a["transformer_heads"],
        "prefix_head_dim": a["transformer_dim_head"], "prefix_mlp_dim": a["transformer_mlp_dim"],
        "fusion_hidden": p["action_fusion_hidden_dim"], "predictor_depth": p["depth"],
        "value_heads": p["value_heads"], "value_head_dim": p["value_dim_head"], "predictor_mlp_dim": p["mlp_dim"],
    }
    return {
        "preset": f"release-fixture-{size}", "kind": "fast-lewm", "variant": variant,
        "action_dim": ACTION_DIM, "frameskip": FRAMESKIP, "horizon": HORIZON, "history": 1,
        "latent_dim": d, "projector_hidden": k["projector"]["hidden_dim"], "dropout": p["dropout"],
        "sigreg_lambda": 0.09, "sigreg_projections": 1024,
        "encoder": {"image_size": e["image_size"], "patch_size": e["patch_size"], "width": e["hidden_size"],
                    "depth": e["num_hidden_layers"], "heads": e["num_attention_heads"],
                    "mlp_dim": e["intermediate_size"], "layer_norm_eps": e["layer_norm_eps"]},
        # Unused by Fast-LeWM; present because the ModelConfig has them.
        "action_embedder": {"bottleneck": 10, "hidden": 4 * d},
        "lewm": {"depth": 6, "heads": 16, "head_dim": 64, "mlp_dim": 2048},
        "fast": fast,
    }


def check_paper_counts():
    for variant, drop in (("full", 0), ("no-state-token", LATENT_TOKEN_PARAMS)):
        got = counts(build("paper", variant))
        want = dict(PAPER_COUNTS, action_encoder=PAPER_COUNTS["action_encoder"] - drop)
        want["total"] = sum(want.values())
        assert got == want, (variant, got, want)
    assert sum(PAPER_COUNTS.values()) == 17_913_184


@torch.no_grad()
def check_export(export, fixtures):
    """Our export in the release's classes: strict load, then the fixtures' outputs."""
    config = json.loads((export / "config.json").read_text())
    kwargs = {part: config[part] for part in PARTS}
    kwargs["encoder"] = {k: v for k, v in config["encoder"].items()}
    model = build_from_kwargs(kwargs, config["action_dim"], config["frameskip"])
    state = torch.load(export / "weights.pt", weights_only=True)
    model.load_state_dict(state, strict=True)
    model = model.double().eval()
    frames = torch.from_numpy(np.load(fixtures / "frames.npy"))
    blocks = torch.from_numpy(np.load(fixtures / "blocks.npy"))
    got = outputs(model, frames, blocks)
    diffs = {k: (v - torch.from_numpy(np.load(fixtures / f"{k}.npy")).double()).abs().max().item()
             for k, v in got.items() if not k.startswith("_")}
    worst = max(diffs.values())
    print(json.dumps({"strict_load": True, "keys": len(state), "max_abs_diff": diffs}))
    if worst > 1e-4:
        sys.exit(f"the export's outputs differ from the fixtures by {worst:.3e}")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, type=pathlib.Path)
    parser.add_argument("--size", choices=sorted(SIZES), default="small")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", choices=["full", "no-state-token"], default="full")
    parser.add_argument("--weight-std", type=float, default=0.05,
                        help="std of the random weights; at 0.05 the actions move the outputs by ~1%%")
    parser.add_argument("--check-export", type=pathlib.Path,
                        help="check a `fastlewm export-lewm` directory against the fixtures in --out")
    args = parser.parse_args()
    if args.check_export:
        return check_export(args.check_export, args.out)

    check_paper_counts()
    torch.manual_seed(args.seed)
    g = torch.Generator().manual_seed(args.seed)
    model = randomise(build(args.size, args.variant), g, args.weight_std)
    n_params = counts(model)

    s = SIZES[args.size]["vit"]["image_size"]
    frames = torch.randint(0, 256, (FRAMES, s, s, 3), generator=g, dtype=torch.uint8)
    blocks = torch.randn(CANDIDATES, HORIZON, ACTION_DIM * FRAMESKIP, generator=g)

    exact = copy.deepcopy(model).double().eval()
    got = outputs(exact, frames, blocks)
    # The release's rollout / hop rollout agree with the direct formulas.
    direct = (got["predictions"][:, -1] - got["latents"][3]).pow(2).sum(-1)
    hop = (got["predictions"][:, -1] - got["_hops"]).pow(2).sum(-1)
    checks = {
        "rollout_vs_predict": (got["_trajectory"] - got["predictions"]).abs().max().item(),
        "cost_vs_direct": (got["costs"] - direct).abs().max().item(),
        "consistency_vs_direct": (got["costs_consistency"] - direct - hop).abs().max().item(),
    }
    assert all(v < 1e-10 for v in checks.values()), checks
    # float32 (what the release runs) against float64, relative to each output's scale.
    f32 = outputs(model, frames, blocks)
    f32_rel = {k: ((f32[k].double() - v).abs().max() / v.abs().max().clamp(min=1.0)).item()
               for k, v in got.items() if not k.startswith("_")}

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    # The release pickles `pl_module.model` at on_train_epoch_end, i.e. in train mode; so do we
    # (a reader must not trust the `training` flags; the planner calls .eval()).
    torch.save(model.train(), out / "Fast-lewm_object.ckpt")
    model.eval()
    state = model.state_dict()
    torch.save(state, out / "weights.pt")
    sigreg = module.SIGReg(knots=17, num_proj=1024, merge_time_into_batch=False)
    lightning_state = {f"model.{k}": v for k, v in state.items()}
    lightning_state.update({f"sigreg.{k}": v for k, v in sigreg.state_dict().items()})
    torch.save({"epoch": 0, "global_step": 0, "pytorch-lightning_version": "2.6.1", "state_dict": lightning_state,
                "loops": {}, "callbacks": {}, "optimizer_states": [], "lr_schedulers": []},
               out / "Fast-lewm_weights.ckpt")
    np.save(out / "frames.npy", frames.numpy())
    np.save(out / "blocks.npy", blocks.numpy())
    for name, t in got.items():
        if not name.startswith("_"):
            np.save(out / f"{name}.npy", t.numpy().astype(np.float32))

    config = {
        "format": "fast-lewm release fixtures",
        "size": args.size, "variant": args.variant, "seed": args.seed, "weight_std": args.weight_std,
        "action_dim": ACTION_DIM, "frameskip": FRAMESKIP, "horizon": HORIZON,
        "image_size": s, "latent_dim": SIZES[args.size]["embed_dim"],
        "release": release_kwargs(args.size, args.variant),
        "model": our_model_config(args.size, args.variant),
        "parameters": n_params,
        "state_dict_keys": len(state),
        "planning": {"anchor_frame": 0, "goal_frame": 3, "candidates": CANDIDATES,
                     "packing": "candidate c = blocks[c].reshape(-1) (block-major), [B=1, S=8, T=1, 25A]",
                     "costs_consistency": {"consistency_loss_weight": 1.0, "action_num_blocks_per_step": HOPS}},
        "object_ckpt_training_flag": True,
        "pixels": "uint8 HWC -> CHW, /255, ImageNet mean/std (float64 for the fixtures)",
        "versions": {"torch": torch.__version__, "transformers": __import__("transformers").__version__},
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    print(json.dumps({"out": str(out), "size": args.size, "variant": args.variant, "parameters": n_params,
                      "state_dict_keys": len(state), "self_checks": checks, "float32_rel_diff": f32_rel}))


if __name__ == "__main__":
    main()
