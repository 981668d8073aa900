"""PyTorch reference of the fastlewm world models, written from SPEC §2 (not from LeWM's code).

Sizes come from the Rust `ModelConfig` JSON, so the shapes and parameter counts are the Rust
ones by construction; `parameter_counts` names the parts the way `fastlewm model-info` does,
and the Rust side compares the two.

In eval mode (planning) dropout is off and BatchNorm uses running statistics; in train mode
(`train_bench.py`) dropout acts where the Rust model has it: on the attention weights, on the
attention output and inside the MLP (after GELU and after the second linear) of the LeWM
predictor, the prefix encoder and the parallel predictor (the ViT has none), and BatchNorm
normalises over the batch. LeWM's rollout re-runs the whole (truncated) context at every step, as LeWM's own
planning code does; Fast-LeWM predicts all H latents in one pass.
"""

import math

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
    """Linear -> BatchNorm1d -> GELU -> Linear (SPEC §2.1); also LeWM's pred_proj."""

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
        x = (frames.permute(0, 3, 1, 2).float() / 255.0 - self.mean) / self.std
        x = self.patch_embed(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], 1) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 0]


class ActionEmbedder(nn.Module):
    """Linear(5A -> 10) -> Linear(10 -> hidden) -> SiLU -> Linear(hidden -> D) (SPEC §2.2)."""

    def __init__(self, a, block_dim, d):
        super().__init__()
        self.bottleneck = nn.Linear(block_dim, a["bottleneck"])
        self.fc1 = nn.Linear(a["bottleneck"], a["hidden"])
        self.fc2 = nn.Linear(a["hidden"], d)

    def forward(self, blocks):
        return self.fc2(F.silu(self.fc1(self.bottleneck(blocks))))


# ---------------------------------------------------------------- LeWM (SPEC §2.3)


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


# ---------------------------------------------------------------- Fast-LeWM (SPEC §2.4)


class StateToken(nn.Module):
    def __init__(self, d, hidden):
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, z):
        return self.fc2(F.silu(self.fc1(z)))


class PrefixEncoder(nn.Module):
    """Causal pre-norm transformer over [state token, action tokens], final LayerNorm."""

    def __init__(self, c):
        super().__init__()
        d, f = c["latent_dim"], c["fast"]
        self.blocks = nn.ModuleList(
            Block(d, f["prefix_heads"], f["prefix_mlp_dim"], 1e-5, causal=True, dropout=c["dropout"])
            for _ in range(f["prefix_depth"])
        )
        self.norm = nn.LayerNorm(d)

    def forward(self, tokens, last_only=False):
        """All positions [B, T, D], or with `last_only` the last [B, 1, D]: the last block then
        runs past its keys/values on that token alone, as the Rust engine does."""
        blocks = list(self.blocks)
        for block in blocks[:-1] if last_only else blocks:
            tokens = block(tokens)
        if last_only:
            tokens = blocks[-1].forward_last(tokens)
        return self.norm(tokens)


class ModulatedBlock(nn.Module):
    """z += gate * MLP(modulate(LN(z), shift, scale)), modulation from SiLU -> Linear -> SiLU -> Linear."""

    def __init__(self, d, f, dropout=0.0):
        super().__init__()
        self.mod_fc1 = nn.Linear(d, f["modulation_hidden"])
        self.mod_fc2 = nn.Linear(f["modulation_hidden"], 3 * d)
        self.mlp = Mlp(d, f["predictor_mlp_dim"], dropout)

    def forward(self, z, prefixes):
        shift, scale, gate = self.mod_fc2(F.silu(self.mod_fc1(F.silu(prefixes)))).chunk(3, -1)
        return z + gate * self.mlp(modulate(plain_norm(z), shift, scale))


class ParallelPredictor(nn.Module):
    def __init__(self, c):
        super().__init__()
        d, f = c["latent_dim"], c["fast"]
        self.blocks = nn.ModuleList(ModulatedBlock(d, f, c["dropout"]) for _ in range(f["predictor_depth"]))

    def forward(self, z, prefixes):
        z = z.unsqueeze(1).expand_as(prefixes)
        for block in self.blocks:
            z = block(z, prefixes)
        return z


class FastLewmDynamics(nn.Module):
    def __init__(self, c):
        super().__init__()
        d, f = c["latent_dim"], c["fast"]
        self.state_token = StateToken(d, f["state_hidden"]) if c["variant"] != "no-state-token" else None
        self.action_encoder = ActionEmbedder(c["action_embedder"], action_block_dim(c), d)
        self.prefix_encoder = PrefixEncoder(c)
        self.predictor = ParallelPredictor(c)
        self.register_buffer("positions", sinusoidal_positions(c["horizon"] + 1, d), persistent=False)

    def forward(self, z, blocks, last_only=False):
        """z [B, D] (rows may be one broadcast anchor), blocks [B, H, 5A] -> all H latents [B, H, D],
        or with `last_only` the latent after all H blocks [B, 1, D]: predictor token k reads prefix
        k alone, so the others need not be computed, nor the last prefix layer past its keys and
        values for any token but the last."""
        actions = self.action_encoder(blocks)
        b, h, d = actions.shape
        if self.state_token is None:
            prefixes = self.prefix_encoder(actions + self.positions[1 : h + 1], last_only)
        else:
            state = self.state_token(z).unsqueeze(1)
            tokens = torch.cat([state, actions], 1) + self.positions[: h + 1]
            prefixes = self.prefix_encoder(tokens, last_only)
            if not last_only:
                prefixes = prefixes[:, 1:]
        return self.predictor(z, prefixes)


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

    def parameter_counts(self):
        """Trainable parameters per part, named as `fastlewm model-info` names them."""
        dyn = self.dynamics
        parts = {"encoder": self.encoder, "projector": self.projector, "action_encoder": dyn.action_encoder}
        if isinstance(dyn, LewmDynamics):
            parts.update(predictor=dyn.predictor, pred_proj=dyn.pred_proj)
        else:
            if dyn.state_token is not None:
                parts["state_token"] = dyn.state_token
            parts.update(prefix_encoder=dyn.prefix_encoder, predictor=dyn.predictor)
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
