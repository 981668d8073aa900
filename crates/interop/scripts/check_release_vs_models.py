"""Do our PyTorch reference (models.py, Fast-LeWM) and the release's network compute the same thing?

`make_release_fixtures.py` writes a model in the release's own classes and names; models.py is
our independent reading of the same release, under burn's names. This loads the release model
(the pickle, cross-checked with both state-dict files), derives our ModelConfig from its module
tree, maps every tensor onto our WorldModel (strictly: each release key used once, each of ours
filled, shapes equal) and compares, in float64, latents, prefixes, predictions, the terminal
cost and the self-consistency cost, against the release model run again and against the stored
fixtures. Any gap above 1e-5 (relative to the output's scale where that exceeds 1) means one
of the two readings is wrong; it names the tensor.

Usage: python check_release_vs_models.py --dir DIR
"""

import argparse
import json
import math
import pathlib
import sys

import numpy as np
import torch
from torch import nn

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "release"))  # the pickle names `module.*`, `jepa.JEPA`
sys.path.insert(0, str(HERE.parents[1] / "bench" / "pytorch"))
import make_release_fixtures as fixtures  # noqa: E402
from models import WorldModel, lewm_layout  # noqa: E402

TOL = 1e-5
# With our sinusoid table in float64 too, both sides are float64 end to end: only summation order
# differs. Epsilon-sized details (the prefix blocks' double LayerNorm moves outputs by ~1e-5 only)
# are pinned down by this bound, not by TOL.
EXACT_TOL = 1e-9
HOPS = [2, 3]


def config_from_release(m, horizon):
    """Our ModelConfig read off the release model's module tree; fails on any structure our
    model has no counterpart for."""
    impl = m.action_encoder.impl
    pred = m.predictor
    stack = pred.transition_stack
    mixer = impl.temporal_mixer
    problems = []

    def need(cond, what):
        if not cond:
            problems.append(what)

    need(impl.temporal_mixer_type == "transformer", "temporal mixer is not a transformer")
    need(impl.use_positional_encoding, "no positional encoding")
    need(impl.learnable_latent_token is None, "learnable latent token")
    need(pred.action_fusion_mlp is not None, "no action fusion")
    for name in ("input_proj", "cond_proj", "output_proj"):
        need(isinstance(getattr(mixer, name), nn.Identity), f"temporal_mixer.{name} is not Identity")
        need(isinstance(getattr(stack, name), nn.Identity), f"transition_stack.{name} is not Identity")
    need(all(isinstance(b.attn.to_out, nn.Sequential) for b in mixer.layers), "prefix attention without to_out")
    need(all(isinstance(b.value_proj.to_out, nn.Sequential) for b in stack.layers), "value projection without to_out")
    need(all(b.attn.dropout == 0 and b.mlp.net[3].p == 0 for b in mixer.layers), "dropout inside the prefix encoder")
    need(pred.dropout.p == 0, "emb_dropout is not 0")
    e = m.encoder.config
    d = m.projector.net[3].out_features
    need(e.hidden_size == d and pred.input_dim == d and impl.emb_dim == d, "encoder width, latent and embed dims differ")
    need(m.pred_proj.net[0].out_features == m.projector.net[0].out_features, "projector and pred_proj widths differ")
    if problems:
        raise ValueError("release model outside what models.py builds: " + "; ".join(problems))
    attn = mixer.layers[0].attn
    heads = attn.heads
    blk = stack.layers[0]
    return {
        "preset": "release-import", "kind": "fast-lewm",
        "variant": "full" if impl.use_latent_condition else "no-state-token",
        "action_dim": impl.action_base_dim, "frameskip": impl.action_frame_skip, "horizon": horizon, "history": 1,
        "latent_dim": d, "projector_hidden": m.projector.net[0].out_features,
        "dropout": blk.mlp.net[3].p, "sigreg_lambda": 0.09, "sigreg_projections": 1024,
        "encoder": {"image_size": e.image_size, "patch_size": e.patch_size, "width": e.hidden_size,
                    "depth": e.num_hidden_layers, "heads": e.num_attention_heads,
                    "mlp_dim": e.intermediate_size, "layer_norm_eps": e.layer_norm_eps},
        "action_embedder": {"bottleneck": 10, "hidden": 4 * d},
        "lewm": {"depth": 6, "heads": 16, "head_dim": 64, "mlp_dim": 2048},
        "fast": {
            "token_dim": impl.token_proj.out_features, "token_hidden": impl.embed[0].out_features,
            "latent_hidden": impl.latent_proj[0].out_features if impl.latent_proj is not None else 4 * d,
            "prefix_depth": len(mixer.layers), "prefix_heads": heads,
            "prefix_head_dim": attn.to_qkv.out_features // 3 // heads,
            "prefix_mlp_dim": mixer.layers[0].mlp.net[1].out_features,
            "fusion_hidden": pred.action_fusion_mlp[0].out_features, "predictor_depth": len(stack.layers),
            "value_heads": pred.value_heads, "value_head_dim": pred.value_dim_head,
            "predictor_mlp_dim": blk.mlp.net[1].out_features,
        },
    }


def key_map(c):
    """(release key, our key, part) for every tensor: part None (same tensor) or ("qkv", i)
    (the HF ViT's separate query / key / value: rows i of our fused qkv)."""
    rows = [(lewm, ours, part) for lewm, ours, part in lewm_layout(c)
            if lewm.startswith(("encoder.", "projector."))]

    def dense(rel, ours, bias=True):
        rows.append((f"{rel}.weight", f"{ours}.weight", None))
        if bias:
            rows.append((f"{rel}.bias", f"{ours}.bias", None))

    f = c["fast"]
    imp, pe = "action_encoder.impl", "dynamics.prefix_encoder"
    if c["variant"] != "no-state-token":
        dense(f"{imp}.latent_proj.0", f"{pe}.latent.fc1")
        dense(f"{imp}.latent_proj.2", f"{pe}.latent.fc2")
    dense(f"{imp}.token_proj", f"{pe}.tokens.bottleneck")
    dense(f"{imp}.embed.0", f"{pe}.tokens.fc1")
    dense(f"{imp}.embed.2", f"{pe}.tokens.fc2")
    dense(f"{imp}.temporal_mixer.norm", f"{pe}.norm")
    for i in range(f["prefix_depth"]):
        rel, ours = f"{imp}.temporal_mixer.layers.{i}", f"{pe}.blocks.{i}"
        dense(f"{rel}.attn.norm", f"{ours}.attn_norm")
        dense(f"{rel}.attn.to_qkv", f"{ours}.attn.qkv", bias=False)
        dense(f"{rel}.attn.to_out.0", f"{ours}.attn.out")
        dense(f"{rel}.mlp.net.0", f"{ours}.mlp_norm")
        dense(f"{rel}.mlp.net.1", f"{ours}.mlp.fc1")
        dense(f"{rel}.mlp.net.4", f"{ours}.mlp.fc2")
    dense(f"{imp}.out_norm", f"{pe}.out_norm")
    pr = "dynamics.predictor"
    dense("predictor.action_fusion_norm", f"{pr}.fusion_norm")
    dense("predictor.action_fusion_mlp.0", f"{pr}.fusion_fc1")
    dense("predictor.action_fusion_mlp.2", f"{pr}.fusion_fc2")
    dense("predictor.transition_stack.norm", f"{pr}.norm")
    for i in range(f["predictor_depth"]):
        rel, ours = f"predictor.transition_stack.layers.{i}", f"{pr}.blocks.{i}"
        dense(f"{rel}.value_proj.norm", f"{ours}.value_norm")
        dense(f"{rel}.value_proj.to_v", f"{ours}.to_v", bias=False)
        dense(f"{rel}.value_proj.to_out.0", f"{ours}.to_out")
        dense(f"{rel}.mlp.net.0", f"{ours}.mlp_norm")
        dense(f"{rel}.mlp.net.1", f"{ours}.mlp.fc1")
        dense(f"{rel}.mlp.net.4", f"{ours}.mlp.fc2")
        dense(f"{rel}.adaLN_modulation.1", f"{ours}.modulation")
    dense("pred_proj.net.0", "dynamics.pred_proj.fc1")
    for leaf in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked"):
        rows.append((f"pred_proj.net.1.{leaf}", f"dynamics.pred_proj.norm.{leaf}", None))
    dense("pred_proj.net.3", "dynamics.pred_proj.fc2")
    return rows


def ours_from_release(state, c):
    """Our WorldModel filled from the release state dict; strict both ways."""
    model = WorldModel(c)
    own = model.state_dict()
    rows = key_map(c)
    used = [rel for rel, _, _ in rows]
    problems = [f"release key mapped twice: {k}" for k in sorted({k for k in used if used.count(k) > 1})]
    problems += [f"release key not mapped: {k}" for k in sorted(set(state) - set(used))]
    problems += [f"mapped key not in release: {k}" for k in sorted(set(used) - set(state))]
    parts = {}
    for rel, ours, part in rows:
        if rel not in state:
            continue
        if part is None:
            parts[ours] = state[rel]
        else:
            parts.setdefault(ours, [None] * 3)[part[1]] = state[rel]
    parts = {k: torch.cat(v, 0) if isinstance(v, list) else v for k, v in parts.items()}
    problems += [f"ours not filled: {k}" for k in sorted(set(own) - set(parts))]
    problems += [f"not ours: {k}" for k in sorted(set(parts) - set(own))]
    problems += [f"{k}: release {list(v.shape)}, ours {list(own[k].shape)}"
                 for k, v in parts.items() if k in own and v.shape != own[k].shape]
    if problems:
        raise ValueError("; ".join(problems))
    model.load_state_dict(parts, strict=True)
    return model.eval(), len(rows)


@torch.no_grad()
def ours_outputs(model, frames, blocks):
    latents = model.encode(frames)
    z0, n = latents[:1], blocks.shape[0]
    dyn = model.dynamics
    shared = model.predict_terminal_shared(model.plan_anchor(z0), blocks)[:, -1]
    terminal = model.predict_terminal(z0, blocks)[:, -1]
    # The hop rollout: 2 blocks from z0, the next 3 from where they lead.
    mid = dyn(z0.expand(n, -1), blocks[:, : HOPS[0]], last_only=True)[:, -1]
    end = dyn(mid, blocks[:, HOPS[0]:], last_only=True)[:, -1]
    cost = (shared - latents[3]).pow(2).sum(-1)
    return {
        "latents": latents,
        "prefixes": dyn.prefix_encoder(z0.expand(n, -1), blocks),
        "predictions": model.predict(z0, blocks),
        "costs": cost,
        "costs_consistency": cost + (shared - end).pow(2).sum(-1),
        "_costs_plain_terminal": (terminal - latents[3]).pow(2).sum(-1),
    }


def float64_positions(n, dim):
    """The sinusoid table computed in float64 (models.py builds it in float32)."""
    t = np.zeros((n, dim))
    for pos in range(n):
        for i in range(dim // 2):
            a = pos / 10000 ** (2 * i / dim)
            t[pos, 2 * i], t[pos, 2 * i + 1] = math.sin(a), math.cos(a)
    return torch.from_numpy(t)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", required=True, type=pathlib.Path)
    args = parser.parse_args()
    d = args.dir
    meta = json.loads((d / "config.json").read_text())

    release = torch.load(d / "Fast-lewm_object.ckpt", weights_only=False).eval()
    state = release.state_dict()
    # The three files hold the same tensors under the release's keys.
    plain = torch.load(d / "weights.pt")
    light = torch.load(d / "Fast-lewm_weights.ckpt", weights_only=False)["state_dict"]
    assert list(plain) == list(state) and all(torch.equal(plain[k], state[k]) for k in state)
    model_keys = {k[len("model."):]: v for k, v in light.items() if k.startswith("model.")}
    extra = sorted(k for k in light if not k.startswith("model."))
    assert list(model_keys) == list(state) and all(torch.equal(model_keys[k], state[k]) for k in state)

    load = lambda name: torch.from_numpy(np.load(d / f"{name}.npy"))  # noqa: E731
    frames, blocks = load("frames"), load("blocks")
    c = config_from_release(release, blocks.shape[1])
    assert c == meta["model"] | {"preset": c["preset"]}, (c, meta["model"])
    ours, n_keys = ours_from_release(state, c)
    counts = ours.parameter_counts()
    assert sum(counts.values()) == meta["parameters"]["total"], (counts, meta["parameters"])

    ours = ours.double()
    rel = fixtures.outputs(release.double(), frames, blocks)
    got = ours_outputs(ours, frames, blocks.double())
    stored = {k: load(k).double() for k in ("latents", "prefixes", "predictions", "costs", "costs_consistency")}
    report = {"dir": str(d), "variant": c["variant"], "keys_mapped": n_keys, "lightning_extra_keys": extra,
              "ours_vs_release_f64": {}, "ours_vs_stored_f32": {}, "release_f64_vs_stored_f32": {},
              "scale": {}, "candidate_spread": {}}
    worst = {}
    for k, want in stored.items():
        report["ours_vs_release_f64"][k] = (got[k] - rel[k]).abs().max().item()
        report["ours_vs_stored_f32"][k] = (got[k] - want).abs().max().item()
        report["release_f64_vs_stored_f32"][k] = (rel[k] - want).abs().max().item()
        report["scale"][k] = want.abs().max().item()
        if k != "latents":
            report["candidate_spread"][k] = (want - want.mean(0)).abs().max().item()
        # Relative to the output's scale (at least 1): the stored fixtures are float32.
        worst[k] = max(report["ours_vs_release_f64"][k], report["ours_vs_stored_f32"][k]) / max(1.0, report["scale"][k])
    report["terminal_vs_shared_cost"] = (got["_costs_plain_terminal"] - got["costs"]).abs().max().item()
    # Same comparison with our sinusoid table in float64, to show what the float32 table costs.
    pe = ours.dynamics.prefix_encoder
    pe.positions = float64_positions(*pe.positions.shape)
    exact = ours_outputs(ours, frames, blocks.double())
    report["ours_f64_positions_vs_release_f64"] = {k: (exact[k] - rel[k]).abs().max().item() for k in stored}
    report["worst_relative"] = worst
    print(json.dumps(report, indent=1))
    bad = {k: v for k, v in worst.items() if v > TOL}
    if bad or report["terminal_vs_shared_cost"] > TOL:
        sys.exit(f"DISAGREEMENT above {TOL}: {bad}")
    inexact = {k: v for k, v in report["ours_f64_positions_vs_release_f64"].items()
               if v > EXACT_TOL * max(1.0, report["scale"][k])}
    if inexact:
        sys.exit(f"DISAGREEMENT in float64 end to end, above {EXACT_TOL} relative: {inexact}")
    print(f"OK: models.py reproduces the release model within {TOL} ({max(worst.values()):.2e} worst, relative)")


if __name__ == "__main__":
    main()
