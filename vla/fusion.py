"""Force fusion modules: FUSFM and SAMM (ForceU-VLA, paper's Method section) and ForceVLA's force MoE.

Conventions: F_vl (b, n, d) VLM output tokens, F_u (b, m, d) ultrasound tokens, F_f (b, 1, d) force token.
Forces entering SAMM are raw sensor values [N]; the force *token* is built from the normalised force.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vla.layers import MLP, SelfAttentionBlock, merge_heads, split_heads


class CrossAttention(nn.Module):
    """Multi-head attention with queries from one token set and keys/values from another.

    Inputs are already layer-normalised by the caller (the paper writes Q = LN(F)W^Q, K = LN(F')W^K, ...).
    ``zero_out`` zero-initialises the output projection (weights and bias), so the block outputs exactly 0.
    """

    def __init__(self, dim: int, heads: int, zero_out: bool):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)
        if zero_out:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def forward(self, query: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """query (b, nq, d), context (b, nk, d) -> (b, nq, d)."""
        q = split_heads(self.q(query), self.heads)  # (b, h, nq, k)
        k, v = (split_heads(t, self.heads) for t in self.kv(context).chunk(2, dim=-1))  # (b, h, nk, k)
        return self.out(merge_heads(F.scaled_dot_product_attention(q, k, v)))


class FUSFM(nn.Module):
    """Force-Ultrasound Synergistic Fusion Module.

    Ultrasound stream (the paper's equations as written)::

        F_uf = LN(F_u + MHA(LN(F_u) W_Q, LN(F_f) W_K, LN(F_f) W_V))      # output projection zero-initialised

    F_vl stream, written as residual updates so that the module is exactly the identity on F_vl at
    initialisation (the paper's stated intent; an outer LN around F_vl + MHA would make it LN(F_vl) instead)::

        F_fus = F_vl + MHA(LN(F_vl) W_Q, LN(F_uf) W_K, LN(F_uf) W_V)      # output projection zero-initialised
        F_m   = F_fus + FFN(LN(F_fus))                                     # GELU; final linear zero-initialised

    With a single force token the first softmax is over one key, so its output is a force-dependent vector
    added to every ultrasound token; we keep the paper's single F_f token.
    """

    def __init__(self, dim: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm_u = nn.LayerNorm(dim)
        self.norm_f = nn.LayerNorm(dim)
        self.attn_uf = CrossAttention(dim, heads, zero_out=True)
        self.norm_uf = nn.LayerNorm(dim)  # F_uf = LN(F_u + MHA)
        self.norm_vl = nn.LayerNorm(dim)
        self.norm_uf_kv = nn.LayerNorm(dim)
        self.attn_vl = CrossAttention(dim, heads, zero_out=True)
        self.norm_ffn = nn.LayerNorm(dim)
        self.ffn = MLP(dim, mlp_ratio * dim)
        nn.init.zeros_(self.ffn.fc2.weight)
        nn.init.zeros_(self.ffn.fc2.bias)

    def forward(self, f_vl: torch.Tensor, f_u: torch.Tensor, f_f: torch.Tensor) -> torch.Tensor:
        """f_vl (b, n, d), f_u (b, m, d), f_f (b, 1, d) -> F_m (b, n, d)."""
        f_uf = self.norm_uf(f_u + self.attn_uf(self.norm_u(f_u), self.norm_f(f_f)))  # (b, m, d)
        f_fus = f_vl + self.attn_vl(self.norm_vl(f_vl), self.norm_uf_kv(f_uf))  # (b, n, d)
        return f_fus + self.ffn(self.norm_ffn(f_fus))


def inverse_softplus(y: float) -> float:
    """x with softplus(x) = y, for y > 0 (log(exp(y) - 1), written to stay finite for large y)."""
    return y + math.log(-math.expm1(-y))


class SAMM(nn.Module):
    """Stage-Adaptive Modulation: alpha(F) = a_low + (a_high - a_low) * sigmoid((|f| - tau) / gamma).

    ``|f|`` is the norm of the measured force (Fx, Fy, Fz) [N]. tau (threshold [N]) and gamma (transition
    width [N]) are learnable and kept positive through a softplus: the stored parameters are their inverse
    softplus, so ``tau`` and ``gamma`` read back exactly their initial values (5 N and 2 N).
    """

    def __init__(self, tau_init_n: float, gamma_init_n: float, alpha_low: float, alpha_high: float):
        super().__init__()
        self.tau_raw = nn.Parameter(torch.tensor(inverse_softplus(tau_init_n)))
        self.gamma_raw = nn.Parameter(torch.tensor(inverse_softplus(gamma_init_n)))
        self.alpha_low, self.alpha_high = float(alpha_low), float(alpha_high)

    @property
    def tau(self) -> torch.Tensor:
        """Contact threshold [N]."""
        return F.softplus(self.tau_raw)

    @property
    def gamma(self) -> torch.Tensor:
        """Transition width [N]."""
        return F.softplus(self.gamma_raw)

    def forward(self, force: torch.Tensor) -> torch.Tensor:
        """force (b, >=3) raw [N] (only Fx, Fy, Fz are used) -> alpha (b,)."""
        magnitude_n = torch.linalg.vector_norm(force[:, :3].float(), dim=-1)
        return self.alpha_low + (self.alpha_high - self.alpha_low) * torch.sigmoid(
            (magnitude_n - self.tau) / self.gamma)

    def target(self, stage: torch.Tensor) -> torch.Tensor:
        """alpha* from the stage label: alpha_low for 0 (no contact), alpha_high for 1 (skin contact)."""
        return torch.where(stage.bool(), self.alpha_high, self.alpha_low).float()

    def stage_loss(self, alpha: torch.Tensor, stage: torch.Tensor) -> torch.Tensor:
        """L_stage = mean over the batch of (alpha(F) - alpha*)^2."""
        return (alpha - self.target(stage)).pow(2).mean()


class Top1MoE(nn.Module):
    """A mixture of GELU MLP experts with top-1 routing (each token goes to one expert, scaled by its gate).

    Every expert runs on every token and the router's choice masks the results: at these sizes the dense form
    is faster on a CPU than gathering tokens, and it is deterministic.
    """

    def __init__(self, dim: int, hidden: int, experts: int):
        super().__init__()
        self.router = nn.Linear(dim, experts)
        self.experts = nn.ModuleList(MLP(dim, hidden) for _ in range(experts))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (b, n, d) -> (b, n, d)."""
        probs = self.router(x).softmax(dim=-1)  # (b, n, E)
        gate, choice = probs.max(dim=-1)  # (b, n)
        out = torch.zeros_like(x)
        for e, expert in enumerate(self.experts):
            out = out + ((choice == e) * gate)[..., None] * expert(x)
        return out


class ForceMoE(nn.Module):
    """ForceVLA-style force fusion: a transformer layer over [F_vl; force token] whose FFN is a top-1 MoE."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int, experts: int):
        super().__init__()
        self.block = SelfAttentionBlock(dim, heads, mlp_ratio, mlp=Top1MoE(dim, mlp_ratio * dim, experts))
        self.norm = nn.LayerNorm(dim)

    def forward(self, f_vl: torch.Tensor, f_f: torch.Tensor, vl_mask: torch.Tensor) -> torch.Tensor:
        """f_vl (b, n, d), f_f (b, 1, d), vl_mask (b, n) -> (b, n + 1, d)."""
        mask = torch.cat([vl_mask, torch.ones_like(vl_mask[:, :1])], dim=1)
        return self.norm(self.block(torch.cat([f_vl, f_f], dim=1), mask))
