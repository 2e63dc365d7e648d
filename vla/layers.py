"""Transformer building blocks shared by the encoders, the VLM trunk and the action expert.

Shapes: ``b`` batch, ``n`` prefix tokens, ``s`` suffix (action-expert) tokens, ``d`` width, ``h`` heads,
``k`` head size.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def posemb_sincos(t: torch.Tensor, dim: int, min_period: float, max_period: float) -> torch.Tensor:
    """Sine-cosine embedding of scalars (openpi's flow-matching time embedding).

    Args:
        t: (b,) positions or flow times.
        dim: embedding size (even).
        min_period, max_period: shortest and longest period, geometrically spaced.

    Returns:
        (b, dim) float32.
    """
    fraction = torch.linspace(0.0, 1.0, dim // 2, device=t.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** fraction
    angle = t.float()[:, None] * (2.0 * math.pi / period)[None, :]  # (b, dim/2)
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)


class RMSNorm(nn.Module):
    """RMS normalisation (Gemma style: scale = 1 + weight), optionally modulated (pi0.5's adaRMS).

    ``modulation`` is (scale, shift) of shape (b, 1, d) each, computed from the flow time by
    :class:`AdaRMSModulation`: the output is then ``rms(x) * (1 + scale) + shift``.
    """

    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor, modulation: tuple[torch.Tensor, torch.Tensor] | None = None):
        # in float32 also under bf16 autocast (a no-op for float32 inputs)
        normed = F.rms_norm(x.float(), x.shape[-1:], 1.0 + self.weight, self.eps).to(x.dtype)
        if modulation is None:
            return normed
        scale, shift = modulation
        return normed * (1.0 + scale) + shift


class AdaRMSModulation(nn.Module):
    """(scale, shift, gate) for every adaptive norm of the action expert from the time condition, in one matmul.

    The linear is zero-initialised: scale = shift = 0 and every gated residual branch starts closed
    (adaLN-Zero), as openpi's adaptive RMSNorm does. Computed once per denoising step, not once per norm.
    """

    def __init__(self, cond_dim: int, dim: int, n_norms: int):
        super().__init__()
        self.n_norms, self.dim = n_norms, dim
        self.linear = nn.Linear(cond_dim, n_norms * 3 * dim)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, cond: torch.Tensor) -> torch.Tensor:
        """cond (b, cond_dim) -> (n_norms, 3, b, 1, dim): [norm][scale | shift | gate]."""
        b = cond.shape[0]
        return self.linear(cond).view(b, self.n_norms, 3, 1, self.dim).permute(1, 2, 0, 3, 4)


class MLP(nn.Module):
    """Two-layer GELU MLP."""

    def __init__(self, dim: int, hidden: int, out_dim: int | None = None):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, out_dim or dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


def split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    """(b, n, h*k) -> (b, h, n, k)."""
    b, n, _ = x.shape
    return x.view(b, n, heads, -1).transpose(1, 2)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    """(b, h, n, k) -> (b, n, h*k)."""
    b, h, n, k = x.shape
    return x.transpose(1, 2).reshape(b, n, h * k)


class SelfAttentionBlock(nn.Module):
    """Pre-norm transformer block with bidirectional self-attention (encoders, the VLM trunk, ForceVLA's MoE).

    ``mlp`` replaces the feed-forward branch (any module mapping (b, n, d) -> (b, n, d)).
    """

    def __init__(self, dim: int, heads: int, mlp_ratio: int, mlp: nn.Module | None = None):
        super().__init__()
        self.heads = heads
        self.norm1 = RMSNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.norm2 = RMSNorm(dim)
        self.mlp = mlp if mlp is not None else MLP(dim, mlp_ratio * dim)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None = None) -> torch.Tensor:
        """x (b, n, d); key_mask (b, n) True where the token is real (padding is never attended)."""
        h = self.norm1(x)
        q, k, v = (split_heads(t, self.heads) for t in self.qkv(h).chunk(3, dim=-1))  # (b, h, n, k)
        mask = None if key_mask is None else key_mask[:, None, None, :]  # (b, 1, 1, n)
        x = x + self.out(merge_heads(F.scaled_dot_product_attention(q, k, v, attn_mask=mask)))
        return x + self.mlp(self.norm2(x))


class ExpertBlock(nn.Module):
    """One action-expert layer: suffix tokens attend jointly to the prefix (cached K/V) and to themselves.

    This is pi0's layout (one expert layer per VLM layer, one attention over [prefix; suffix]), with one
    difference: the prefix keys and values are computed by this layer's own projections from the VLM layer's
    hidden states, so any trunk that returns per-layer hidden states (the built-in one or a ``transformers``
    model) can serve as the VLM. They depend only on the observation: :meth:`prefix_kv` runs once per chunk.
    """

    def __init__(self, dim: int, prefix_dim: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.heads = heads
        self.prefix_norm = RMSNorm(prefix_dim)
        self.prefix_kv_proj = nn.Linear(prefix_dim, 2 * dim)
        self.norm1 = RMSNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)
        self.norm2 = RMSNorm(dim)
        self.mlp = MLP(dim, mlp_ratio * dim)

    def prefix_kv(self, prefix_hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(b, n, d_vlm) hidden states of the matching VLM layer -> keys, values (b, h, n, k)."""
        k, v = self.prefix_kv_proj(self.prefix_norm(prefix_hidden)).chunk(2, dim=-1)
        return split_heads(k, self.heads), split_heads(v, self.heads)

    def forward(self, x: torch.Tensor, prefix_kv: tuple[torch.Tensor, torch.Tensor], mask: torch.Tensor,
                modulation: torch.Tensor | None = None) -> torch.Tensor:
        """x (b, s, d) suffix tokens; mask (b, 1, s, n + s) additive (0 = may attend, -inf = may not).

        ``modulation`` (2, 3, b, 1, d) from :class:`AdaRMSModulation` (pi0.5) or None (pi0).
        """
        mod1, mod2 = (None, None) if modulation is None else (modulation[0], modulation[1])
        h = self.norm1(x, None if mod1 is None else (mod1[0], mod1[1]))
        q, k, v = (split_heads(t, self.heads) for t in self.qkv(h).chunk(3, dim=-1))  # (b, h, s, k)
        k = torch.cat([prefix_kv[0], k], dim=2)  # (b, h, n + s, k)
        v = torch.cat([prefix_kv[1], v], dim=2)
        branch = self.out(merge_heads(F.scaled_dot_product_attention(q, k, v, attn_mask=mask)))
        x = x + (branch if mod1 is None else mod1[2] * branch)
        branch = self.mlp(self.norm2(x, None if mod2 is None else (mod2[0], mod2[1])))
        return x + (branch if mod2 is None else mod2[2] * branch)


class PatchViT(nn.Module):
    """A small ViT over square patches: the built-in SigLIP (RGB) and USFM (B-mode) stand-ins.

    Input pixels are scaled to [-1, 1] (SigLIP's convention); the output tokens are projected to the trunk
    width, like PaliGemma's multimodal projector.
    """

    def __init__(self, image_size: tuple[int, int], channels: int, patch: int, dim: int, depth: int, heads: int,
                 mlp_ratio: int, out_dim: int):
        super().__init__()
        self.patch_embed = nn.Conv2d(channels, dim, kernel_size=patch, stride=patch)
        n_tokens = (image_size[0] // patch) * (image_size[1] // patch)
        self.pos = nn.Parameter(torch.randn(1, n_tokens, dim) * 0.02)
        self.blocks = nn.ModuleList(SelfAttentionBlock(dim, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)
        self.proj = nn.Linear(dim, out_dim)

    def forward(self, pixels_uint8: torch.Tensor) -> torch.Tensor:
        """(b, H, W, C) or (b, H, W) uint8 -> (b, tokens, out_dim)."""
        x = pixels_uint8 if pixels_uint8.dim() == 4 else pixels_uint8[..., None]
        x = x.permute(0, 3, 1, 2).float() * (2.0 / 255.0) - 1.0  # (b, C, H, W) in [-1, 1]
        x = self.patch_embed(x).flatten(2).transpose(1, 2) + self.pos  # (b, tokens, dim)
        for block in self.blocks:
            x = block(x)
        return self.proj(self.norm(x))
