"""Stand-in for the Fast-LeWM release's `module.py`, so fixtures carry the release's names.

The authors' checkpoints are pickles of their own classes (`torch.save(model)`) and state dicts
keyed by their attribute paths; to make such files without their code, this module rebuilds the
classes the released Fast-LeWM config instantiates under the same class names, constructor
arguments, attributes and submodule order, written here from a reading of the release (not
copied). Only the paths that config takes are implemented (transformer mixer, latent prefix
token from z_0, residual-MLP fusion, plus the no-latent-condition ablation); others raise.
One deliberate difference: where the release casts inputs with `.float()`, this casts to the
weights' dtype, which is the same in float32 and lets a float64 copy compute exact fixtures.
"""

import math

import torch
import torch.nn.functional as F
from torch import nn


def modulate(x, shift, scale):
    """AdaLN: scale around 1, then shift."""
    return x * (1 + scale) + shift


class SIGReg(nn.Module):
    """Epps-Pulley Gaussianity statistic over random 1-D projections (training loss only; kept
    because the release's Lightning module holds one and its buffers sit in the checkpoint)."""

    def __init__(self, knots=17, num_proj=1024, merge_time_into_batch=False):
        super().__init__()
        self.num_proj = num_proj
        self.merge_time_into_batch = merge_time_into_batch
        t = torch.linspace(0, 3, knots, dtype=torch.float32)
        step = 3 / (knots - 1)
        # Trapezoid weights on [0, 3], doubled (the integrand is even).
        trapezoid = torch.full((knots,), 2 * step, dtype=torch.float32)
        trapezoid[0] = trapezoid[-1] = step
        gauss = torch.exp(-0.5 * t * t)
        self.register_buffer("t", t)
        self.register_buffer("phi", gauss)
        self.register_buffer("weights", trapezoid * gauss)

    def forward(self, proj):
        """proj [T, B, D] -> scalar."""
        if self.merge_time_into_batch:
            proj = proj.reshape(1, -1, proj.shape[-1])
        dirs = torch.randn(proj.shape[-1], self.num_proj, device=proj.device)
        dirs = dirs / dirs.norm(dim=0)
        arg = (proj @ dirs).unsqueeze(-1) * self.t
        gap = (arg.cos().mean(-3) - self.phi) ** 2 + arg.sin().mean(-3) ** 2
        return ((gap @ self.weights) * proj.shape[-2]).mean()


class FeedForward(nn.Module):
    """Affine LayerNorm, then Linear -> GELU -> Dropout -> Linear -> Dropout (`net.0` .. `net.5`)."""

    def __init__(self, dim, hidden_dim, dropout=0.0):
        super().__init__()
        self.net = nn.Sequential(
            nn.LayerNorm(dim),
            nn.Linear(dim, hidden_dim),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(hidden_dim, dim),
            nn.Dropout(dropout),
        )

    def forward(self, x):
        return self.net(x)


def _split_heads(t, heads):
    b, n, _ = t.shape
    return t.view(b, n, heads, -1).transpose(1, 2)


def _merge_heads(t):
    b, h, n, d = t.shape
    return t.transpose(1, 2).reshape(b, n, h * d)


class Attention(nn.Module):
    """Own affine LayerNorm, bias-free qkv, (causal) SDPA, output Linear + Dropout."""

    def __init__(self, dim, heads=8, dim_head=64, dropout=0.0):
        super().__init__()
        inner = heads * dim_head
        self.heads = heads
        self.scale = dim_head**-0.5
        self.dropout = dropout
        self.norm = nn.LayerNorm(dim)
        self.attend = nn.Softmax(dim=-1)
        self.to_qkv = nn.Linear(dim, 3 * inner, bias=False)
        needs_out = heads != 1 or dim_head != dim
        self.to_out = nn.Sequential(nn.Linear(inner, dim), nn.Dropout(dropout)) if needs_out else nn.Identity()

    def forward(self, x, causal=True):
        q, k, v = (_split_heads(t, self.heads) for t in self.to_qkv(self.norm(x)).chunk(3, dim=-1))
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p, is_causal=causal)
        return self.to_out(_merge_heads(y))


class ValueOnlyProjection(nn.Module):
    """The value path of an attention layer alone: LayerNorm -> to_v (no bias) -> to_out."""

    def __init__(self, dim, value_heads=8, value_dim_head=64, dropout=0.0):
        super().__init__()
        inner = value_heads * value_dim_head
        self.norm = nn.LayerNorm(dim)
        self.to_v = nn.Linear(dim, inner, bias=False)
        needs_out = value_heads != 1 or value_dim_head != dim
        self.to_out = nn.Sequential(nn.Linear(inner, dim), nn.Dropout(dropout)) if needs_out else nn.Identity()

    def forward(self, x):
        return self.to_out(self.to_v(self.norm(x)))


class ConditionalPointwiseBlock(nn.Module):
    """AdaLN-zero block without token mixing: six vectors from SiLU -> Linear of the condition."""

    def __init__(self, dim, value_heads, value_dim_head, mlp_dim, dropout=0.0):
        super().__init__()
        self.value_proj = ValueOnlyProjection(dim, value_heads=value_heads, value_dim_head=value_dim_head, dropout=dropout)
        self.mlp = FeedForward(dim, mlp_dim, dropout=dropout)
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim, bias=True))
        nn.init.zeros_(self.adaLN_modulation[1].weight)
        nn.init.zeros_(self.adaLN_modulation[1].bias)

    def forward(self, x, c):
        sv, cv, gv, sm, cm, gm = self.adaLN_modulation(c).chunk(6, dim=-1)
        x = x + gv * self.value_proj(modulate(self.norm1(x), sv, cv))
        return x + gm * self.mlp(modulate(self.norm2(x), sm, cm))


class Block(nn.Module):
    """Pre-norm causal block; the parameter-free norm1/norm2 run before the branches' own norms."""

    def __init__(self, dim, heads, dim_head, mlp_dim, dropout=0.0):
        super().__init__()
        self.attn = Attention(dim, heads=heads, dim_head=dim_head, dropout=dropout)
        self.mlp = FeedForward(dim, mlp_dim, dropout=dropout)
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def _proj_or_identity(d_in, d_out):
    return nn.Linear(d_in, d_out) if d_in != d_out else nn.Identity()


class Transformer(nn.Module):
    """Stack of blocks between optional input / output projections, with a final LayerNorm."""

    def __init__(self, input_dim, hidden_dim, output_dim, depth, heads, dim_head, mlp_dim,
                 dropout=0.0, block_class=Block, block_kwargs=None):
        super().__init__()
        # Registration order fixes the state-dict order: norm, layers, then the projections.
        self.norm = nn.LayerNorm(hidden_dim)
        self.layers = nn.ModuleList()
        self.input_proj = _proj_or_identity(input_dim, hidden_dim)
        self.cond_proj = _proj_or_identity(input_dim, hidden_dim)
        self.output_proj = _proj_or_identity(hidden_dim, output_dim)
        extra = dict(block_kwargs or {})
        for _ in range(depth):
            self.layers.append(block_class(hidden_dim, heads, dim_head, mlp_dim, dropout, **extra))

    def forward(self, x, c=None):
        x = self.input_proj(x)
        if c is not None:
            c = self.cond_proj(c)
        for layer in self.layers:
            x = layer(x) if isinstance(layer, Block) else layer(x, c)
        return self.output_proj(self.norm(x))


class ConditionalTransitionStack(nn.Module):
    """ConditionalPointwiseBlocks between optional projections, with a final LayerNorm."""

    def __init__(self, input_dim, hidden_dim, output_dim, depth, value_heads, value_dim_head, mlp_dim, dropout=0.0):
        super().__init__()
        self.norm = nn.LayerNorm(hidden_dim)
        self.layers = nn.ModuleList()
        self.input_proj = _proj_or_identity(input_dim, hidden_dim)
        self.cond_proj = _proj_or_identity(input_dim, hidden_dim)
        self.output_proj = _proj_or_identity(hidden_dim, output_dim)
        for _ in range(depth):
            self.layers.append(ConditionalPointwiseBlock(hidden_dim, value_heads, value_dim_head, mlp_dim, dropout))

    def forward(self, x, c):
        x, c = self.input_proj(x), self.cond_proj(c)
        for layer in self.layers:
            x = layer(x, c)
        return self.output_proj(self.norm(x))


class MLP(nn.Module):
    """Linear -> norm (BatchNorm1d for projector / pred_proj) -> activation -> Linear (`net.0..3`)."""

    def __init__(self, input_dim, hidden_dim, output_dim=None, norm_fn=nn.LayerNorm, act_fn=nn.GELU):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(input_dim, hidden_dim),
            norm_fn(hidden_dim) if norm_fn is not None else nn.Identity(),
            act_fn(),
            nn.Linear(hidden_dim, output_dim or input_dim),
        )

    def forward(self, x):
        return self.net(x)


def sinusoid_table(length, dim, device=None, dtype=None):
    """[1, length, dim]: channel 2i sin(pos * 10000^(-2i/dim)), channel 2i+1 cos of that angle."""
    pos = torch.arange(length, device=device, dtype=dtype)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, device=device, dtype=dtype) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim, device=device, dtype=dtype)
    table[:, 0::2] = torch.sin(pos * freq)
    odd = table[:, 1::2].shape[1]
    table[:, 1::2] = torch.cos(pos * freq[:odd])
    return table[None]


class ActionPrefixEmbedder(nn.Module):
    """Action blocks -> one prefix state per block: per-block tokens, optionally behind a token of
    z_0, sinusoidal positions, a causal transformer, the z_0 position dropped, an output norm."""

    def __init__(self, input_dim=10, smoothed_dim=32, emb_dim=64, mlp_scale=4, variable_frameskip=False,
                 use_positional_encoding=True, temporal_mixer_type="transformer", rnn_layers=1,
                 transformer_depth=2, transformer_heads=8, transformer_dim_head=64, transformer_mlp_dim=None,
                 use_latent_condition=False, latent_condition_mode="prefix", use_learnable_latent_token=False,
                 latent_dim=None, dropout=0.0):
        super().__init__()
        self.input_dim = int(input_dim)
        self.variable_frameskip = bool(variable_frameskip)
        self.use_positional_encoding = bool(use_positional_encoding)
        self.emb_dim = int(emb_dim)
        self.temporal_mixer_type = str(temporal_mixer_type).lower()
        self.rnn_layers = int(rnn_layers)
        self.use_latent_condition = bool(use_latent_condition)
        self.use_learnable_latent_token = bool(use_learnable_latent_token)
        if self.use_learnable_latent_token:
            raise NotImplementedError("learnable latent token: not a path of the released config")
        if self.temporal_mixer_type != "transformer":
            raise NotImplementedError(f"temporal_mixer_type={temporal_mixer_type!r}: only 'transformer'")
        self.latent_condition_mode = str(latent_condition_mode).lower()
        self.latent_dim = int(latent_dim) if latent_dim is not None else self.emb_dim
        self.transformer_mlp_dim = int(transformer_mlp_dim) if transformer_mlp_dim is not None else 4 * self.emb_dim
        if self.use_latent_condition:
            self.latent_proj = nn.Sequential(
                nn.Linear(self.latent_dim, 4 * self.emb_dim), nn.GELU(), nn.Linear(4 * self.emb_dim, self.emb_dim)
            )
        else:
            self.latent_proj = None
        self.register_parameter("learnable_latent_token", None)
        self.token_proj = nn.Linear(self.input_dim, smoothed_dim)
        self.embed = nn.Sequential(
            nn.Linear(smoothed_dim, mlp_scale * self.emb_dim), nn.SiLU(), nn.Linear(mlp_scale * self.emb_dim, self.emb_dim)
        )
        self.temporal_mixer = Transformer(
            input_dim=self.emb_dim, hidden_dim=self.emb_dim, output_dim=self.emb_dim,
            depth=int(transformer_depth), heads=int(transformer_heads), dim_head=int(transformer_dim_head),
            mlp_dim=self.transformer_mlp_dim, dropout=dropout, block_class=Block,
        )
        self.out_norm = nn.LayerNorm(self.emb_dim)

    @staticmethod
    def _sinusoidal_pos_encoding(length, dim, device, dtype):
        return sinusoid_table(length, dim, device, dtype)

    def forward(self, x, return_last_only=False, latent=None):
        """x [B, F, input_dim], latent [B, D] or [B, T, D] (its first step is used) -> [B, F, emb_dim]."""
        dtype = self.token_proj.weight.dtype
        x = self.embed(self.token_proj(x.to(dtype)))
        prefixed = False
        if self.use_latent_condition:
            latent = latent.to(dtype)
            if latent.dim() == 2:
                latent = latent[:, None]
            x = torch.cat([self.latent_proj(latent[:, :1]), x], dim=1)
            prefixed = True
        if self.use_positional_encoding:
            x = x + self._sinusoidal_pos_encoding(x.shape[1], x.shape[2], x.device, x.dtype)
        # The mixer's final norm acts per token, before the z_0 position is cut off.
        x = self.temporal_mixer(x, c=None)
        if prefixed:
            x = x[:, 1:]
        x = self.out_norm(x)
        return x[:, -1:] if return_last_only else x


class Embedder(nn.Module):
    """Wrapper whose `impl` is the action-prefix embedder (hence `action_encoder.impl.*` keys)."""

    def __init__(self, *, embed_type="action_prefix", **kwargs):
        super().__init__()
        self.embed_type = str(embed_type).lower()
        self.impl = ActionPrefixEmbedder(**kwargs)

    def forward(self, x, **kwargs):
        return self.impl(x, **kwargs)


class ARPredictor(nn.Module):
    """z fused with each prefix state (x = z + MLP(LN([z, c, z * c]))), then every (x, c) row
    through the conditional transition stack on its own."""

    def __init__(self, *, depth, mlp_dim, input_dim, hidden_dim, output_dim=None, value_heads=None,
                 value_dim_head=None, heads=None, dim_head=None, dropout=0.0, emb_dropout=0.0,
                 token_processing="batch", action_fusion="residual_mlp", action_fusion_hidden_dim=None,
                 action_fusion_zero_init=True):
        super().__init__()
        self.dropout = nn.Dropout(emb_dropout)
        self.input_dim = int(input_dim)
        self.token_processing = str(token_processing).lower()
        self.action_fusion = str(action_fusion).lower()
        self.value_heads = int(value_heads if value_heads is not None else heads)
        self.value_dim_head = int(value_dim_head if value_dim_head is not None else (dim_head if dim_head is not None else 64))
        d = self.input_dim
        if self.action_fusion in ("none", "off", "disabled"):
            self.action_fusion_norm = None
            self.action_fusion_mlp = None
        else:
            width = int(action_fusion_hidden_dim) if action_fusion_hidden_dim is not None else max(int(hidden_dim), 4 * d)
            self.action_fusion_norm = nn.LayerNorm(3 * d)
            self.action_fusion_mlp = nn.Sequential(nn.Linear(3 * d, width), nn.GELU(), nn.Linear(width, d))
            if action_fusion_zero_init:
                nn.init.zeros_(self.action_fusion_mlp[2].weight)
                nn.init.zeros_(self.action_fusion_mlp[2].bias)
        self.transition_stack = ConditionalTransitionStack(
            input_dim, hidden_dim, output_dim or input_dim, depth, self.value_heads, self.value_dim_head, mlp_dim, dropout
        )

    def forward(self, x, c):
        """x [B, D] or [B, T, D] (one step is broadcast over c's steps), c [B, F, D] -> [B, F, D_out]."""
        if x.dim() == 2:
            x = x[:, None]
        if x.shape[1] == 1 and c.shape[1] > 1:
            x = x.expand(-1, c.shape[1], -1)
        x = self.dropout(x)
        if self.action_fusion_mlp is not None:
            x = x + self.action_fusion_mlp(self.action_fusion_norm(torch.cat([x, c, x * c], dim=-1)))
        b, t, d = x.shape
        out = self.transition_stack(x.reshape(b * t, 1, d), c.reshape(b * t, 1, c.shape[-1]))
        return out.reshape(b, t, -1)
