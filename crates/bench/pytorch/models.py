"""PyTorch reference of the fastlewm world models, written from docs/model.md §2 (not from LeWM's code).

The one PyTorch module set of the project: `cem_bench.py` and `train_bench.py` time it, and
`crates/interop/scripts/make_fixtures.py` (LeWM checkpoint parity) and
`crates/interop/scripts/make_torch_reference.py` (our own runs) compute fixtures with it, which
`crates/interop/tests/` compare with our burn model and fused engine at 1e-4. So the network the
speed comparison times is the one shown to reproduce ours.

Sizes come from the Rust `ModelConfig` JSON, so the shapes and parameter counts are the Rust
ones by construction; `parameter_counts` names the parts the way `fastlewm model-info` does,
and the Rust side compares the two. Module and parameter names are burn's (`load_run` reads a
run directory's `model.safetensors` by them); `lewm_state_dict` / `load_lewm_state_dict` give
and take LeWM's checkpoint keys instead.

In eval mode (planning) dropout is off and BatchNorm uses running statistics; in train mode
(`train_bench.py`) dropout acts where the Rust model has it: on the attention weights, on the
attention output and inside the MLP (after GELU and after the second linear) of the LeWM
predictor, and on the value branch and inside the MLP of Fast-LeWM's pointwise predictor (the
ViT and the prefix encoder have none), and BatchNorm normalises over the batch. LeWM's rollout re-runs the whole (truncated) context at every step, as LeWM's own
planning code does; Fast-LeWM predicts all H latents in one pass.

Planning (`plan_anchor` + `predict_terminal_shared`) takes the savings our engine takes for one
anchor shared by every candidate, where they are exact: Fast-LeWM's latent token and its
keys/values once per plan, the fusion folded with the anchor, each value branch as one layer,
the action tokens' two linears merged, and the last prefix layer's query for the last token only.
`predict` / `predict_terminal` stay the plain forward they are checked against.
"""

import json
import math
import pathlib
import re

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# Epsilon of the parameter-free LayerNorm that AdaLN modulates (both models).
ADALN_EPS = 1e-6


def plain_norm(x):
    """LayerNorm over the last dim without affine parameters."""
    return F.layer_norm(x, x.shape[-1:], eps=ADALN_EPS)


def modulate(x, shift, scale):
    return x * (1 + scale) + shift


def sinusoidal_positions(n, dim):
    """[n, dim]: even channels sin(pos / 10000^(2i/dim)), odd channels cos of the same angle."""
    table = torch.zeros(n, dim)
    for pos in range(n):
        for i in range(dim // 2):
            angle = pos / 10000 ** (2 * i / dim)
            table[pos, 2 * i] = math.sin(angle)
            table[pos, 2 * i + 1] = math.cos(angle)
    return table


class Attention(nn.Module):
    """Multi-head self-attention through PyTorch's fused scaled_dot_product_attention."""

    def __init__(self, width, heads, head_dim, qkv_bias, causal, dropout=0.0):
        super().__init__()
        self.heads, self.head_dim, self.causal, self.dropout = heads, head_dim, causal, dropout
        self.qkv = nn.Linear(width, 3 * heads * head_dim, bias=qkv_bias)
        self.out = nn.Linear(heads * head_dim, width)

    def forward(self, x):
        b, t, _ = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p, is_causal=self.causal)
        return self.out(y.transpose(1, 2).reshape(b, t, self.heads * self.head_dim))

    def forward_last(self, x):
        """The output at the last position only [B, 1, width]: keys and values of every token, one
        query (under the causal mask the last token sees them all)."""
        b, t, _ = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q[:, :, -1:], k, v, dropout_p=p)
        return self.out(y.transpose(1, 2).reshape(b, 1, self.heads * self.head_dim))

    def heads_of(self, y, parts):
        """Projection output [B, T, parts * heads * head_dim] -> `parts` tensors [B, heads, T, head_dim]."""
        b, t, _ = y.shape
        return y.view(b, t, parts, self.heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)

    def project_out(self, y):
        """Attention context [B, heads, T, head_dim] -> output projection [B, T, width]."""
        b, _, t, _ = y.shape
        return self.out(y.transpose(1, 2).reshape(b, t, self.heads * self.head_dim))


class Mlp(nn.Module):
    """Linear -> exact GELU -> dropout -> Linear -> dropout."""

    def __init__(self, width, hidden, dropout=0.0):
        super().__init__()
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        return self.drop(self.fc2(self.drop(F.gelu(self.fc1(x)))))


class Block(nn.Module):
    """Pre-norm transformer block (the ViT and the Fast-LeWM prefix encoder)."""

    def __init__(self, width, heads, mlp_dim, eps, causal, dropout=0.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(width, eps=eps)
        self.attn = Attention(width, heads, width // heads, qkv_bias=True, causal=causal, dropout=dropout)
        self.norm2 = nn.LayerNorm(width, eps=eps)
        self.mlp = Mlp(width, mlp_dim, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        x = x + self.drop(self.attn(self.norm1(x)))
        return x + self.mlp(self.norm2(x))

    def forward_last(self, x):
        """The block's output at the last position only (causal blocks)."""
        x = x[:, -1:] + self.drop(self.attn.forward_last(self.norm1(x)))
        return x + self.mlp(self.norm2(x))


class Projector(nn.Module):
    """Linear -> BatchNorm1d -> GELU -> Linear (docs/model.md §2.1); also LeWM's pred_proj."""

    def __init__(self, d_in, hidden, d_out):
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.norm = nn.BatchNorm1d(hidden, eps=1e-5, momentum=0.1)
        self.fc2 = nn.Linear(hidden, d_out)

    def forward(self, rows):
        return self.fc2(F.gelu(self.norm(self.fc1(rows))))


class VitEncoder(nn.Module):
    """uint8 frames [N, S, S, 3] -> CLS token of the last hidden state [N, width]."""

    def __init__(self, e):
        super().__init__()
        p, w = e["patch_size"], e["width"]
        patches = (e["image_size"] // p) ** 2
        self.patch_embed = nn.Conv2d(3, w, kernel_size=p, stride=p)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, w))
        self.pos_embed = nn.Parameter(torch.zeros(1, patches + 1, w))
        eps = e["layer_norm_eps"]
        self.blocks = nn.ModuleList(Block(w, e["heads"], e["mlp_dim"], eps, causal=False) for _ in range(e["depth"]))
        self.norm = nn.LayerNorm(w, eps=eps)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, frames):
        # In the module's dtype (float64 for the parity fixtures), not always float32.
        x = (frames.permute(0, 3, 1, 2).to(self.mean.dtype) / 255.0 - self.mean) / self.std
        x = self.patch_embed(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], 1) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 0]


class ActionEmbedder(nn.Module):
    """Linear(5A -> 10) -> Linear(10 -> hidden) -> SiLU -> Linear(hidden -> D) (docs/model.md §2.2)."""

    def __init__(self, a, block_dim, d):
        super().__init__()
        self.bottleneck = nn.Linear(block_dim, a["bottleneck"])
        self.fc1 = nn.Linear(a["bottleneck"], a["hidden"])
        self.fc2 = nn.Linear(a["hidden"], d)

    def forward(self, blocks):
        return self.fc2(F.silu(self.fc1(self.bottleneck(blocks))))


# ---------------------------------------------------------------- LeWM (docs/model.md §2.3)


class ConditionalBlock(nn.Module):
    """DiT block: shift/scale/gate for attention and MLP from SiLU -> Linear(D, 6D) of the action."""

    def __init__(self, d, lw, dropout=0.0):
        super().__init__()
        self.adaln = nn.Linear(d, 6 * d)
        self.attn_norm = nn.LayerNorm(d)
        self.attn = Attention(d, lw["heads"], lw["head_dim"], qkv_bias=False, causal=True, dropout=dropout)
        self.mlp_norm = nn.LayerNorm(d)
        self.mlp = Mlp(d, lw["mlp_dim"], dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, cond):
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = self.adaln(F.silu(cond)).chunk(6, -1)
        x = x + gate_a * self.drop(self.attn(self.attn_norm(modulate(plain_norm(x), shift_a, scale_a))))
        return x + gate_m * self.mlp(self.mlp_norm(modulate(plain_norm(x), shift_m, scale_m)))


class LewmPredictor(nn.Module):
    def __init__(self, c):
        super().__init__()
        d = c["latent_dim"]
        self.pos_embed = nn.Parameter(torch.zeros(1, c["history"], d))
        self.blocks = nn.ModuleList(ConditionalBlock(d, c["lewm"], c["dropout"]) for _ in range(c["lewm"]["depth"]))
        self.norm = nn.LayerNorm(d)

    def forward(self, latents, actions):
        # Learned position embedding by position in the window.
        x = latents + self.pos_embed[:, : latents.shape[1]]
        for block in self.blocks:
            x = block(x, actions)
        return self.norm(x)


class LewmDynamics(nn.Module):
    def __init__(self, c):
        super().__init__()
        d = c["latent_dim"]
        self.history = c["history"]
        self.action_encoder = ActionEmbedder(c["action_embedder"], action_block_dim(c), d)
        self.predictor = LewmPredictor(c)
        self.pred_proj = Projector(d, c["projector_hidden"], d)

    def predict_window(self, latents, actions):
        """Every token of the window through the predictor and pred_proj (LeWM's `predict`)."""
        b, t, d = latents.shape
        return self.pred_proj(self.predictor(latents, actions).reshape(b * t, d)).view(b, t, d)

    def forward(self, z, blocks):
        """z [B, D], blocks [B, H, 5A] -> [B, H, D]: at each step, the last `history` pairs are
        run through the whole model again and the last output token is appended."""
        actions = self.action_encoder(blocks)
        latents = z.unsqueeze(1)
        for step in range(blocks.shape[1]):
            start = max(0, step + 1 - self.history)
            window = self.predict_window(latents[:, start:], actions[:, start : step + 1])
            latents = torch.cat([latents, window[:, -1:]], 1)
        return latents[:, 1:]


# ---------------------------------------------------------------- Fast-LeWM (docs/model.md §2.4, the authors' release)


class LatentToken(nn.Module):
    """The prefix encoder's first token, Linear -> GELU -> Linear of z_t."""

    def __init__(self, d, hidden):
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, z):
        return self.fc2(F.gelu(self.fc1(z)))


class PrefixBlock(nn.Module):
    """Causal block normalised twice before each branch (parameter-free, then the branch's own
    affine LayerNorm), qkv without bias, no dropout."""

    def __init__(self, d, f):
        super().__init__()
        self.attn_norm = nn.LayerNorm(d)
        self.attn = Attention(d, f["prefix_heads"], f["prefix_head_dim"], qkv_bias=False, causal=True)
        self.mlp_norm = nn.LayerNorm(d)
        self.mlp = Mlp(d, f["prefix_mlp_dim"])

    def attn_input(self, x):
        return self.attn_norm(plain_norm(x))

    def mlp_branch(self, x):
        return x + self.mlp(self.mlp_norm(plain_norm(x)))

    def forward(self, x):
        return self.mlp_branch(x + self.attn(self.attn_input(x)))

    def forward_last(self, x):
        """The block's output at the last position only."""
        return self.mlp_branch(x[:, -1:] + self.attn.forward_last(self.attn_input(x)))


class PrefixEncoder(nn.Module):
    """Action tokens behind the latent token, sinusoidal positions from 0, the causal blocks, a
    final norm, the latent position dropped, an output norm."""

    def __init__(self, c):
        super().__init__()
        d, f = c["latent_dim"], c["fast"]
        self.tokens = ActionEmbedder({"bottleneck": f["token_dim"], "hidden": f["token_hidden"]}, action_block_dim(c), d)
        self.latent = LatentToken(d, f["latent_hidden"]) if c["variant"] != "no-state-token" else None
        self.blocks = nn.ModuleList(PrefixBlock(d, f) for _ in range(f["prefix_depth"]))
        self.norm = nn.LayerNorm(d)
        self.out_norm = nn.LayerNorm(d)
        self.register_buffer("positions", sinusoidal_positions(c["horizon"] + 1, d), persistent=False)

    def forward(self, z, blocks, last_only=False):
        """Prefixes [B, H, D] of z [B, D] and blocks [B, H, 5A], or with `last_only` the last
        [B, 1, D]: the last block then runs past its keys/values on that token alone."""
        actions = self.tokens(blocks)
        h = actions.shape[1]
        if self.latent is None:
            x, offset = actions + self.positions[:h], 0
        else:
            x = torch.cat([self.latent(z).unsqueeze(1), actions], 1) + self.positions[: h + 1]
            offset = 1
        blocks = list(self.blocks)
        for block in blocks[:-1] if last_only else blocks:
            x = block(x)
        if last_only:
            x = blocks[-1].forward_last(x) if blocks else x[:, -1:]
        else:
            x = x[:, offset:]
        return self.out_norm(self.norm(x))

    def latent_kv(self, z):
        """The keys and values of the latent token of one anchor z [1, D] at every layer,
        ([1, heads, 1, head_dim], same) per layer. Position 0 of a causal encoder attends to
        itself alone (its context is its own value), so its whole path is a function of z_t:
        with one anchor for every candidate it runs once per plan, as in our engine
        (crates/engine/src/fast_lewm.rs, `state_kv`). Inference only."""
        kv, x = [], (self.latent(z) + self.positions[0]).unsqueeze(1)
        for block in self.blocks:
            a = block.attn
            _, k, v = a.heads_of(a.qkv(block.attn_input(x)), 3)
            kv.append((k, v))
            x = block.mlp_branch(x + a.project_out(v))
        return tuple(kv)

    def forward_shared(self, actions, kv):
        """The last prefix [B, 1, D] of action tokens [B, H, D] (positions added) behind a latent
        token whose keys/values `kv` (from `latent_kv`; empty without one) every candidate
        shares: queries, attention and MLPs for the action tokens alone, and in the last layer,
        past the keys/values, for the last token alone. Inference only."""
        x, (b, h, _) = actions, actions.shape
        offset = 1 if kv else 0
        # Action token i sees the latent token and action tokens 0..=i (bottom-right aligned,
        # which sdpa's is_causal is not when there are more keys than queries).
        mask = torch.ones(h, h + 1, dtype=torch.bool, device=x.device).tril(1) if offset else None
        if not self.blocks:
            x = x[:, -1:]
        for i, block in enumerate(self.blocks):
            a, last = block.attn, i + 1 == len(self.blocks)
            n = block.attn_input(x)
            if last:
                # The qkv weight's rows are [queries | keys | values]: split, not copied.
                inner, w = a.heads * a.head_dim, a.qkv.weight
                (q,) = a.heads_of(F.linear(n[:, -1:], w[:inner]), 1)
                k, v = a.heads_of(F.linear(n, w[inner:]), 2)
            else:
                q, k, v = a.heads_of(a.qkv(n), 3)
            if offset:
                sk, sv = kv[i]
                k = torch.cat([sk.expand(b, -1, -1, -1), k], 2)
                v = torch.cat([sv.expand(b, -1, -1, -1), v], 2)
            if last:  # the last token sees every key
                y = F.scaled_dot_product_attention(q, k, v)
            elif offset:
                y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
            else:
                y = F.scaled_dot_product_attention(q, k, v, is_causal=True)
            x = block.mlp_branch((x[:, -1:] if last else x) + a.project_out(y))
        return self.out_norm(self.norm(x))


class PointwiseBlock(nn.Module):
    """x += gate_v * Out(V(LN_v(modulate(LN x)))), x += gate_m * MLP(LN_m(modulate(LN x))), the six
    vectors from Linear(SiLU(p)); every row on its own."""

    def __init__(self, d, f, dropout=0.0):
        super().__init__()
        vi = f["value_heads"] * f["value_head_dim"]
        self.modulation = nn.Linear(d, 6 * d)
        self.value_norm = nn.LayerNorm(d)
        self.to_v = nn.Linear(d, vi, bias=False)
        self.to_out = nn.Linear(vi, d)
        self.mlp_norm = nn.LayerNorm(d)
        self.mlp = Mlp(d, f["predictor_mlp_dim"], dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, p, silu_p=None, value=None):
        """`silu_p` SiLU(p) when the caller has it; `value` the folded value branch
        (`folded_value`) to use instead of the three layers."""
        sv, cv, gv, sm, cm, gm = self.modulation(F.silu(p) if silu_p is None else silu_p).chunk(6, -1)
        h = modulate(plain_norm(x), sv, cv)
        if value is None:
            v = self.drop(self.to_out(self.to_v(self.value_norm(h))))
        else:
            v = F.linear(F.layer_norm(h, h.shape[-1:], eps=1e-5), *value)
        x = x + gv * v
        return x + gm * self.mlp(self.mlp_norm(modulate(plain_norm(x), sm, cm)))

    def folded_value(self):
        """to_out(to_v(LN_v(h))) as one [D, D] layer on the standardised h: nothing nonlinear lies
        between the three (our engine's `PointwiseBlockWeights::value`). Inference only."""
        w = self.to_out.weight @ self.to_v.weight
        return w * self.value_norm.weight, w @ self.value_norm.bias + self.to_out.bias


class PointwisePredictor(nn.Module):
    """z fused with each prefix, x = z + MLP(LN([z, p, z * p])), then the blocks and a final norm."""

    def __init__(self, c):
        super().__init__()
        d, f = c["latent_dim"], c["fast"]
        self.fusion_norm = nn.LayerNorm(3 * d)
        self.fusion_fc1 = nn.Linear(3 * d, f["fusion_hidden"])
        self.fusion_fc2 = nn.Linear(f["fusion_hidden"], d)
        self.blocks = nn.ModuleList(PointwiseBlock(d, f, c["dropout"]) for _ in range(f["predictor_depth"]))
        self.norm = nn.LayerNorm(d)

    def forward(self, z, prefixes):
        z = z.unsqueeze(1).expand_as(prefixes)
        u = torch.cat([z, prefixes, z * prefixes], -1)
        x = z + self.fusion_fc2(F.gelu(self.fusion_fc1(self.fusion_norm(u))))
        for block in self.blocks:
            x = block(x, prefixes)
        return self.norm(x)

    def fused_anchor(self, z):
        """The fusion's first product for rows that all hold the anchor z [1, D]: with the
        affine folded in (W', b'), W' LN(u) + b' = (c0 + M p - mu g) / sigma + b' for
        u = [z, p, z * p], M = W'_p + W'_zp diag(z), c0 = W'_z z, g = W' 1 (our engine's
        `AnchorFusion`). Inference only."""
        d = z.shape[-1]
        fc1, norm = self.fusion_fc1, self.fusion_norm
        w = fc1.weight * norm.weight
        wz, wp, wzp = w.split(d, 1)
        return wp + wzp * z, wz @ z[0], w.sum(1), fc1.bias + fc1.weight @ norm.bias

    def forward_anchor(self, z, prefixes, fused, values):
        """`forward` for rows that all start at the anchor z [1, D] that `fused_anchor` folded,
        with each block's value branch folded (`values`)."""
        m, c0, g, b = fused
        zz = z.expand_as(prefixes)
        var, mean = torch.var_mean(torch.cat([zz, prefixes, zz * prefixes], -1), -1, correction=0, keepdim=True)
        h = F.gelu((F.linear(prefixes, m) + c0 - mean * g) * torch.rsqrt(var + 1e-5) + b)
        x = zz + self.fusion_fc2(h)
        silu_p = F.silu(prefixes)
        for block, value in zip(self.blocks, values):
            x = block(x, prefixes, silu_p, value)
        return self.norm(x)


class FastLewmDynamics(nn.Module):
    def __init__(self, c):
        super().__init__()
        d = c["latent_dim"]
        self.prefix_encoder = PrefixEncoder(c)
        self.predictor = PointwisePredictor(c)
        self.pred_proj = Projector(d, c["projector_hidden"], d)

    def project(self, x):
        b, t, d = x.shape
        return self.pred_proj(x.reshape(b * t, d)).reshape(b, t, -1)

    def forward(self, z, blocks, last_only=False):
        """z [B, D] (rows may be one broadcast anchor), blocks [B, H, 5A] -> all H latents [B, H, D],
        or with `last_only` the latent after all H blocks [B, 1, D]: the predictor reads prefix
        k alone for output k, so the others need not be computed, nor the last prefix layer
        past its keys and values for any token but the last."""
        return self.project(self.predictor(z, self.prefix_encoder(z, blocks, last_only)))

    def anchor(self, z):
        """What every candidate of a plan shares, from its anchor z [1, D]: the action tokens'
        first two linears merged (no activation between them), the latent token's keys/values
        at every prefix layer, the fusion folded with z and each block's value branch folded.
        Once per plan; a tuple of tensors, so torch.compile takes it as input."""
        t = self.prefix_encoder.tokens
        act_w = t.fc1.weight @ t.bottleneck.weight
        act_b = t.fc1.weight @ t.bottleneck.bias + t.fc1.bias
        kv = self.prefix_encoder.latent_kv(z) if self.prefix_encoder.latent is not None else ()
        values = tuple(block.folded_value() for block in self.predictor.blocks)
        return z, act_w, act_b, kv, self.predictor.fused_anchor(z), values

    def predict_terminal_shared(self, anchor, blocks):
        """`forward(z, blocks, last_only=True)` for candidates blocks [B, H, 5A] that all start at
        the anchor of `anchor`: the latent after all H blocks, [B, 1, D]."""
        z, act_w, act_b, kv, fused, values = anchor
        pe = self.prefix_encoder
        actions = pe.tokens.fc2(F.silu(F.linear(blocks, act_w, act_b)))
        h, offset = actions.shape[1], 1 if kv else 0
        prefix = pe.forward_shared(actions + pe.positions[offset : offset + h], kv)
        return self.project(self.predictor.forward_anchor(z, prefix, fused, values))


# ---------------------------------------------------------------- the whole model


def action_block_dim(c):
    steps = c["frameskip"] * c["horizon"] if c["variant"] == "long-action" else c["frameskip"]
    return steps * c["action_dim"]


class WorldModel(nn.Module):
    """Encoder + projector + dynamics, with the planner's two verbs."""

    def __init__(self, c):
        super().__init__()
        self.config = c
        self.encoder = VitEncoder(c["encoder"])
        self.projector = Projector(c["encoder"]["width"], c["projector_hidden"], c["latent_dim"])
        self.dynamics = LewmDynamics(c) if c["kind"] == "lewm" else FastLewmDynamics(c)

    def encode(self, frames):
        return self.projector(self.encoder(frames))

    def predict(self, z, blocks):
        """Anchor z [1, D] shared by all candidates, blocks [B, H, 5A] -> [B, H, D]."""
        return self.dynamics(z.expand(blocks.shape[0], -1), blocks)

    def predict_terminal(self, z, blocks):
        """What the planner's cost reads: the latent after all H blocks, [B, 1, D]. LeWM's
        rollout needs every step on the way; Fast-LeWM runs its predictor on the last prefix only,
        as the Rust engine does (`Engine::predict_outputs`)."""
        z = z.expand(blocks.shape[0], -1)
        if isinstance(self.dynamics, FastLewmDynamics):
            return self.dynamics(z, blocks, last_only=True)
        return self.dynamics(z, blocks)[:, -1:]

    def plan_anchor(self, z):
        """Once per plan, from the anchor z [1, D]: what `predict_terminal_shared` reads (for
        Fast-LeWM see `FastLewmDynamics.anchor`; LeWM shares nothing but z)."""
        if isinstance(self.dynamics, FastLewmDynamics):
            return self.dynamics.anchor(z)
        return (z,)

    def predict_terminal_shared(self, anchor, blocks):
        """`predict_terminal` with the savings one shared anchor allows (the planner's path)."""
        if isinstance(self.dynamics, FastLewmDynamics):
            return self.dynamics.predict_terminal_shared(anchor, blocks)
        return self.predict_terminal(anchor[0], blocks)

    def parameter_counts(self):
        """Trainable parameters per part, named as `fastlewm model-info` names them."""
        dyn = self.dynamics
        parts = {"encoder": self.encoder, "projector": self.projector}
        if isinstance(dyn, LewmDynamics):
            parts.update(action_encoder=dyn.action_encoder, predictor=dyn.predictor, pred_proj=dyn.pred_proj)
        else:
            parts.update(prefix_encoder=dyn.prefix_encoder, predictor=dyn.predictor, pred_proj=dyn.pred_proj)
        return {name: sum(p.numel() for p in m.parameters()) for name, m in parts.items()}


@torch.no_grad()
def randomise(model, std=0.05, seed=0):
    """Redraw every weight as the Rust benchmark does (fastlewm_engine::randomise): norm gammas
    1 + N(0, 0.1^2), BatchNorm running variances U(0.5, 2), everything else N(0, std^2), so no
    layer (AdaLN-zero included) is trivially zero."""
    g = torch.Generator().manual_seed(seed)
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            is_gamma = name == "weight" and isinstance(module, (nn.LayerNorm, nn.BatchNorm1d))
            p.copy_(torch.randn(p.shape, generator=g) * (0.1 if is_gamma else std) + (1.0 if is_gamma else 0.0))
        if isinstance(module, nn.BatchNorm1d):
            module.running_mean.copy_(torch.randn(module.running_mean.shape, generator=g) * std)
            module.running_var.copy_(torch.rand(module.running_var.shape, generator=g) * 1.5 + 0.5)
    return model.eval()


# ---------------------------------------------------------------- our run directories


# safetensors dtype names -> numpy (the ones burn writes, and LeWM's counters).
SAFETENSORS_DTYPES = {"F32": "<f4", "F64": "<f8", "I64": "<i8", "I32": "<i4"}


def read_safetensors(path):
    """name -> numpy array of a .safetensors file (8-byte little-endian header length, a JSON
    header of dtype / shape / data_offsets, then the raw data), read here so that the bench's
    venv needs nothing beyond torch and numpy."""
    raw = pathlib.Path(path).read_bytes()
    n = int.from_bytes(raw[:8], "little")
    header, data = json.loads(raw[8 : 8 + n]), memoryview(raw)[8 + n :]
    out = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        start, end = meta["data_offsets"]
        out[name] = np.frombuffer(data[start:end], dtype=SAFETENSORS_DTYPES[meta["dtype"]]).reshape(meta["shape"]).copy()
    return out


def burn_key(name):
    """Our module's name for one of burn's: the dynamics enum's variant goes
    (`dynamics.FastLewm.x` -> `dynamics.x`) and LayerNorm / BatchNorm gamma, beta are
    weight, bias; every other name is the same by construction."""
    name = re.sub(r"^dynamics\.(Lewm|FastLewm)\.", "dynamics.", name)
    return re.sub(r"\.gamma$", ".weight", re.sub(r"\.beta$", ".bias", name))


def load_burn_state(model, tensors, path="weights"):
    """Fill `model` from burn's tensors (`WorldModel::save`): names by `burn_key`, burn's
    Linear weights [in, out] transposed to torch's [out, in], the patch linear
    [3 p p, W] (rows in (channel, row, column) order, a flattened conv kernel) reshaped to the
    patch conv [W, 3, p, p]. Every tensor must land on a parameter or buffer of the same shape
    and every parameter and running statistic must be filled (BatchNorm's num_batches_tracked,
    which burn does not keep, stays 0)."""
    own = model.state_dict()
    state, problems = {}, []
    for name, array in tensors.items():
        key = burn_key(name)
        if key not in own:
            problems.append(f"unexpected {name}")
            continue
        t = torch.from_numpy(array).to(own[key].dtype)
        if key == "encoder.patch_embed.weight":
            t = t.T.reshape(own[key].shape)
        elif t.dim() == 2 and key.endswith(".weight"):
            t = t.T
        if tuple(t.shape) != tuple(own[key].shape):
            problems.append(f"{name} has shape {list(array.shape)}, {key} is {list(own[key].shape)}")
            continue
        state[key] = t
    problems += [f"missing {k}" for k in own if k not in state and not k.endswith("num_batches_tracked")]
    if problems:
        raise ValueError(f"{path}: does not fit this model config: " + "; ".join(problems))
    model.load_state_dict(state, strict=False)
    return model


def load_run(run_dir, dtype=torch.float32):
    """The world model of a fastlewm run directory (`config.json`, a RunConfig whose `model` is
    the ModelConfig, and burn's `model.safetensors`), in eval mode."""
    run_dir = pathlib.Path(run_dir)
    config = json.loads((run_dir / "config.json").read_text())["model"]
    model = WorldModel(config)
    load_burn_state(model, read_safetensors(run_dir / "model.safetensors"), run_dir / "model.safetensors")
    return model.to(dtype).eval()


# ---------------------------------------------------------------- LeWM's checkpoint layout


def config_from_lewm(m, frameskip=5):
    """Our ModelConfig (as JSON) for a LeWM model config (its released config.json layout),
    as `crates/interop/src/lewm_config.rs` reads it: the paper preset with LeWM's sizes."""
    vit = {"tiny": (192, 12, 3), "small": (384, 12, 6), "base": (768, 12, 12)}[m["encoder"].get("size", "tiny")]
    e, p, a = m["encoder"], m["predictor"], m["action_encoder"]
    width = e.get("hidden_size", vit[0])
    d = p["input_dim"]
    return {
        "preset": "lewm-import", "kind": "lewm", "variant": "full",
        "action_dim": a["input_dim"] // frameskip, "frameskip": frameskip, "horizon": 5,
        "history": p["num_frames"], "latent_dim": d, "projector_hidden": m["projector"]["hidden_dim"],
        "dropout": p.get("dropout", 0.0), "sigreg_lambda": 0.09, "sigreg_projections": 1024,
        "encoder": {"image_size": e["image_size"], "patch_size": e["patch_size"], "width": width,
                    "depth": e.get("num_hidden_layers", vit[1]), "heads": e.get("num_attention_heads", vit[2]),
                    "mlp_dim": e.get("intermediate_size", 4 * width), "layer_norm_eps": 1e-12},
        "action_embedder": {"bottleneck": a.get("smoothed_dim", 10), "hidden": a.get("mlp_scale", 4) * d},
        "lewm": {"depth": p["depth"], "heads": p["heads"], "head_dim": p.get("dim_head", 64), "mlp_dim": p["mlp_dim"]},
        "fast": {"state_hidden": 768, "prefix_depth": 3, "prefix_heads": 6 if d % 6 == 0 else 1,
                 "prefix_mlp_dim": 768, "predictor_depth": 6, "modulation_hidden": 768, "predictor_mlp_dim": 2048},
    }


def lewm_layout(c):
    """Every key of LeWM's state dict, in LeWM's order, with the name of ours it is and how:
    (lewm_key, our_key, part), part None (same tensor), ("qkv", i) (HF ViT's separate query,
    key, value: rows i of our fused qkv), or "conv1d" (the action embedder's 1x1 Conv1d
    [out, in, 1], our bottleneck Linear [out, in]). The mapping of
    crates/interop/src/lewm_keys.rs, on torch's side of it (both layouts [out, in] here)."""
    rows = []

    def same(lewm, ours, part=None):
        rows.append((lewm, ours, part))

    def dense(lewm, ours, bias=True, part=None):
        same(f"{lewm}.weight", f"{ours}.weight", part)
        if bias:
            same(f"{lewm}.bias", f"{ours}.bias", part)

    def batch_norm(lewm, ours):
        for leaf in ("weight", "bias", "running_mean", "running_var", "num_batches_tracked"):
            same(f"{lewm}.{leaf}", f"{ours}.{leaf}")

    same("encoder.embeddings.cls_token", "encoder.cls_token")
    same("encoder.embeddings.position_embeddings", "encoder.pos_embed")
    dense("encoder.embeddings.patch_embeddings.projection", "encoder.patch_embed")
    for i in range(c["encoder"]["depth"]):
        hf, ours = f"encoder.encoder.layer.{i}", f"encoder.blocks.{i}"
        for j, part in enumerate(("query", "key", "value")):
            dense(f"{hf}.attention.attention.{part}", f"{ours}.attn.qkv", part=("qkv", j))
        dense(f"{hf}.attention.output.dense", f"{ours}.attn.out")
        dense(f"{hf}.intermediate.dense", f"{ours}.mlp.fc1")
        dense(f"{hf}.output.dense", f"{ours}.mlp.fc2")
        dense(f"{hf}.layernorm_before", f"{ours}.norm1")
        dense(f"{hf}.layernorm_after", f"{ours}.norm2")
    dense("encoder.layernorm", "encoder.norm")
    pred = "dynamics.predictor"
    same("predictor.pos_embedding", f"{pred}.pos_embed")
    dense("predictor.transformer.norm", f"{pred}.norm")
    for i in range(c["lewm"]["depth"]):
        lw, ours = f"predictor.transformer.layers.{i}", f"{pred}.blocks.{i}"
        dense(f"{lw}.attn.norm", f"{ours}.attn_norm")
        dense(f"{lw}.attn.to_qkv", f"{ours}.attn.qkv", bias=False)
        dense(f"{lw}.attn.to_out.0", f"{ours}.attn.out")
        dense(f"{lw}.mlp.net.0", f"{ours}.mlp_norm")
        dense(f"{lw}.mlp.net.1", f"{ours}.mlp.fc1")
        dense(f"{lw}.mlp.net.4", f"{ours}.mlp.fc2")
        dense(f"{lw}.adaLN_modulation.1", f"{ours}.adaln")
    dense("action_encoder.patch_embed", "dynamics.action_encoder.bottleneck", part="conv1d")
    dense("action_encoder.embed.0", "dynamics.action_encoder.fc1")
    dense("action_encoder.embed.2", "dynamics.action_encoder.fc2")
    for lewm, ours in (("projector", "projector"), ("pred_proj", "dynamics.pred_proj")):
        dense(f"{lewm}.net.0", f"{ours}.fc1")
        batch_norm(f"{lewm}.net.1", f"{ours}.norm")
        dense(f"{lewm}.net.3", f"{ours}.fc2")
    return rows


def lewm_state_dict(model):
    """The state dict of a LeWM `WorldModel` under LeWM's keys (what `torch.load` of a
    released weights.pt gives)."""
    own = model.state_dict()
    out = {}
    for lewm, ours, part in lewm_layout(model.config):
        t = own[ours]
        if part == "conv1d" and ours.endswith(".weight"):
            t = t.unsqueeze(-1)
        elif isinstance(part, tuple):
            t = t.chunk(3, 0)[part[1]]
        out[lewm] = t.clone()
    return out


def load_lewm_state_dict(model, state):
    """Fill a LeWM `WorldModel` from a state dict under LeWM's keys; like
    `load_state_dict(strict=True)`, any missing, unexpected or mis-shaped key is an error."""
    layout = lewm_layout(model.config)
    want = {lewm for lewm, _, _ in layout}
    problems = [f"missing {k}" for k in sorted(want - set(state))] + [f"unexpected {k}" for k in sorted(set(state) - want)]
    if problems:
        raise KeyError("; ".join(problems))
    parts, own = {}, model.state_dict()
    for lewm, ours, part in layout:
        t = state[lewm]
        if part == "conv1d" and ours.endswith(".weight"):
            t = t.squeeze(-1)
        if isinstance(part, tuple):
            parts.setdefault(ours, [None] * 3)[part[1]] = t
            continue
        parts[ours] = t
    parts = {k: torch.cat(v, 0) if isinstance(v, list) else v for k, v in parts.items()}
    bad = [f"{k} has shape {list(v.shape)}, expected {list(own[k].shape)}" for k, v in parts.items() if v.shape != own[k].shape]
    if bad or set(parts) != set(own):
        raise ValueError("; ".join(bad + [f"not filled: {k}" for k in sorted(set(own) - set(parts))]))
    model.load_state_dict(parts, strict=True)
    return model
