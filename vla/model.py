"""The VLA model: encoders -> VLM prefix -> (FUSFM + SAMM | force MoE) -> flow-matching action expert.

One class serves every preset (``vla.config``); modules a preset ablates are not built, so their parameters do
not exist. Conventions (openpi): actions are normalised, flow time t = 1 is pure noise and t = 0 the data,
``x_t = t * noise + (1 - t) * actions``, the velocity target is ``u = noise - actions``, and sampling takes
``num_steps`` Euler steps from t = 1 to t = 0 with the prefix computed once per chunk.

Batch format (``vla.data``): ``wrist_image``/``side_image`` uint8 (b, H, W, 3), ``ultrasound`` uint8 (b, Hu, Wu),
``state`` (b, 12), ``force`` (b, 6) [N, N m], ``prompt`` list of b str (with ``us_history`` also
``ultrasound_prev`` uint8 (b, Hu, Wu) or its cached ``us_tokens_prev``; with ``view_input`` ``view`` (b, 6),
``vla.view_input``); for training also ``actions`` (b, H, 6)
raw, ``action_is_pad`` bool (b, H) and ``stage`` int (b,) (0 no contact, 1 skin contact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from vla.config import VLAConfig
from vla.fusion import FUSFM, SAMM, ForceMoE
from vla.layers import AdaRMSModulation, ExpertBlock, PatchViT, RMSNorm, SelfAttentionBlock, posemb_sincos
from vla.normalize import Normalizer, identity_stats, validate_stats
from vla.tokenizer import PromptTokenizer


@dataclass
class PrefixCache:
    """What one observation contributes to every denoising step (computed once per chunk)."""

    kv: list[tuple[torch.Tensor, torch.Tensor]]  # per expert layer: keys, values (b, heads, n, k)
    mask: torch.Tensor  # (b, 1, s, n + s) additive attention mask of the suffix tokens (0 or -inf)
    state_token: torch.Tensor | None  # (b, 1, d_expert) pi0's state token, None for pi0.5 (state in the prompt)
    fused: torch.Tensor | None  # (b, H, d_expert) added to the last H expert tokens, or None
    alpha: torch.Tensor | None  # (b,) SAMM weight, or None
    view: torch.Tensor | None = None  # (b, 1, d_expert) the view input's embedding (view_input), or None


class VLMTrunk(nn.Module):
    """The built-in VLM: bidirectional transformer over the prefix tokens [F_l; F_w; F_s (; F_u)]."""

    def __init__(self, config: VLAConfig):
        super().__init__()
        self.blocks = nn.ModuleList(SelfAttentionBlock(config.width, config.heads, config.mlp_ratio)
                                    for _ in range(config.depth))
        # F_vl is read only by FUSFM / the force MoE; without them the norm would be a parameter without gradient
        self.final_norm = RMSNorm(config.width) if config.uses_last_prefix_tokens else nn.Identity()
        self.n_layers = config.depth

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """x (b, n, d), mask (b, n) -> (hidden states [input of layer 0, ..., output of the last], F_vl)."""
        hidden = [x]
        for block in self.blocks:
            x = block(x, mask)
            hidden.append(x)
        return hidden, self.final_norm(x)


def _image_encoder(config: VLAConfig, backbone: str | None, image_size, channels: int, patch: int,
                   depth: int) -> nn.Module:
    if backbone:
        from vla.backbones import HFImageEncoder  # transformers only when asked for

        return HFImageEncoder(backbone, channels=channels, out_dim=config.width)
    return PatchViT(image_size, channels, patch, config.width, depth, config.heads, config.mlp_ratio,
                    config.width)


def _checked_stats(cfg: VLAConfig, stats: dict[str, Any] | None) -> dict[str, Any]:
    """The model's normalisation statistics checked against its config (identity ones when None)."""
    dims = {"state": cfg.state_dim, "force": cfg.force_dim, "actions": cfg.action_dim}
    if cfg.stage_norm:
        dims.update(actions_free=cfg.action_dim, actions_contact=cfg.action_dim)
    base = stats or identity_stats(cfg.state_dim, cfg.force_dim, cfg.action_dim)
    if cfg.stage_norm and stats is None:
        base = {**base, "actions_free": base["actions"], "actions_contact": base["actions"]}
    if cfg.view_input:  # the view numbers' (vla.view_input); a checkpoint trained with them stores them
        dims["view"] = cfg.view_dim
        if stats is None:
            base = {**base, "view": {"mean": [0.0] * cfg.view_dim, "std": [1.0] * cfg.view_dim}}
    return validate_stats(base, dims)


class VLAModel(nn.Module):
    """ForceU-VLA and its baselines (see ``vla.config`` for the presets)."""

    def __init__(self, config: VLAConfig, stats: dict[str, Any] | None = None):
        super().__init__()
        cfg = self.config = config
        self.stats = _checked_stats(cfg, stats)
        self.normalizer = Normalizer(self.stats)
        d, e, H = cfg.width, cfg.expert_width, cfg.horizon

        # ----- encoders -----
        self.tokenizer = PromptTokenizer(cfg)
        self.lang_embed = nn.Embedding(self.tokenizer.vocab_size, d)
        self.vision = _image_encoder(cfg, cfg.vision_backbone, cfg.camera_size, 3, cfg.patch, cfg.vision_depth)
        if cfg.ultrasound != "none":
            self.us_encoder = _image_encoder(cfg, cfg.us_backbone, cfg.us_size, 1, cfg.us_patch, cfg.us_depth)
        if cfg.us_history:  # marks the previous frame's tokens (the frozen encoder gives both frames alike)
            self.us_prev_embed = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        if cfg.ultrasound == "fusfm" or cfg.force_moe:
            self.force_proj = nn.Linear(cfg.force_dim, d)  # F_f = Linear(6 -> d)
        if cfg.vlm_backbone:
            from vla.backbones import HFTrunk

            self.trunk = HFTrunk(cfg.vlm_backbone, width=d)
        else:
            self.trunk = VLMTrunk(cfg)
        n_prefix = self._count_prefix_tokens()
        if cfg.uses_last_prefix_tokens and n_prefix < H:
            raise ValueError(f"the prefix has {n_prefix} tokens, fewer than horizon={H}")
        self.prefix_pos = nn.Parameter(torch.randn(1, n_prefix, d) * 0.02)

        # ----- force fusion -----
        if cfg.ultrasound == "fusfm":
            self.fusfm = FUSFM(d, cfg.fusion_heads, cfg.fusion_mlp_ratio)
            if cfg.samm:
                self.samm = SAMM(cfg.tau_init_n, cfg.gamma_init_n, cfg.alpha_low, cfg.alpha_high)
        if cfg.force_moe:
            self.moe = ForceMoE(d, cfg.fusion_heads, cfg.fusion_mlp_ratio, cfg.moe_experts)
        if cfg.uses_last_prefix_tokens and d != e:
            self.fusion_out = nn.Linear(d, e)

        # ----- action expert -----
        self.expert_blocks = nn.ModuleList(ExpertBlock(e, d, cfg.heads, cfg.expert_mlp_ratio)
                                           for _ in range(cfg.depth))
        self.expert_norm = RMSNorm(e)
        self.action_in_proj = nn.Linear(cfg.action_dim, e)
        self.action_pos = nn.Parameter(torch.randn(1, H, e) * 0.02)
        if cfg.base == "pi0":
            self.state_proj = nn.Linear(cfg.state_dim, e)  # pi0's state token
            self.action_time_mlp_in = nn.Linear(2 * e, e)  # pi0: time enters through the action tokens
            self.action_time_mlp_out = nn.Linear(e, e)
        else:
            self.time_mlp_in = nn.Linear(e, e)  # pi0.5: time enters through adaRMS in every layer
            self.time_mlp_out = nn.Linear(e, e)
            self.adarms = AdaRMSModulation(e, e, 2 * cfg.depth + 1)  # 2 norms per layer + the final (gate unused)
        self.action_out_proj = nn.Linear(e, cfg.action_dim)
        if cfg.view_input:  # zero-initialised: the model starts as the same model without the view input
            self.view_proj = nn.Linear(cfg.view_dim, e)
            nn.init.zeros_(self.view_proj.weight)
            nn.init.zeros_(self.view_proj.bias)

    # ------------------------------------------------------------------ prefix
    def _count_prefix_tokens(self) -> int:
        cfg = self.config
        with torch.no_grad():
            cam = self.vision(torch.zeros(1, *cfg.camera_size, 3, dtype=torch.uint8)).shape[1]
            us = 0
            if cfg.ultrasound == "prefix":
                us = self.us_encoder(torch.zeros(1, *cfg.us_size, dtype=torch.uint8)).shape[1]
                us *= 2 if cfg.us_history else 1
        return cfg.prompt_len + 2 * cam + us

    def embed_prefix(self, batch: dict[str, Any], state_norm: torch.Tensor,
                     words: tuple[torch.Tensor, torch.Tensor] | None = None):
        """Prefix tokens [F_l; F_w; F_s (; F_u for 'prefix' ultrasound)] (b, n, d) and their mask (b, n).

        ``words``: the prompt's word ids and mask (``tokenizer.encode_words``) on the model's device, when the
        caller has them (``vla.traced.TracedPrefix``); else they come from ``batch["prompt"]``."""
        cfg, b = self.config, state_norm.shape[0]
        if words is None:
            words = self.tokenizer.encode_words(batch["prompt"])
        ids, lang_mask = self.tokenizer.with_state(words[0].to(state_norm.device), words[1].to(state_norm.device),
                                                   state_norm if cfg.base == "pi0.5" else None)
        lang = self.lang_embed(ids) * math.sqrt(cfg.width)  # (b, L, d), Gemma's embedding scale
        cams = self.camera_tokens(batch)  # (2b, Tc, d): wrist then side
        parts = [lang, cams[:b], cams[b:]]
        if cfg.ultrasound == "prefix":
            parts.append(self.us_tokens(batch))
            if cfg.us_history:
                parts.append(self.us_prev_tokens(batch))
        x = torch.cat(parts, dim=1) + self.prefix_pos  # (b, n, d)
        mask = torch.cat([lang_mask, torch.ones(b, x.shape[1] - lang_mask.shape[1], dtype=torch.bool,
                                                device=x.device)], dim=1)
        return x, mask

    def camera_tokens(self, batch: dict[str, Any]) -> torch.Tensor:
        """F_w, F_s stacked (2b, Tc, d): from ``camera_tokens`` (b, 2, Tc, d) cached by ``vla.pretrain`` when the
        batch has them (frozen encoders), else from the images."""
        if "camera_tokens" in batch:
            tokens = batch["camera_tokens"].float()
            return torch.cat([tokens[:, 0], tokens[:, 1]], dim=0)
        return self.vision(torch.cat([batch["wrist_image"], batch["side_image"]], dim=0))

    def us_tokens(self, batch: dict[str, Any]) -> torch.Tensor:
        """F_u (b, m, d): cached ``us_tokens`` when present, else from the B-mode image."""
        if "us_tokens" in batch:
            return batch["us_tokens"].float()
        return self.us_encoder(batch["ultrasound"])

    def us_prev_tokens(self, batch: dict[str, Any]) -> torch.Tensor:
        """The previous frame's F_u (b, m, d) plus the learned marker (``us_history``): cached ``us_tokens_prev``
        when present, else from the ``ultrasound_prev`` image."""
        if "us_tokens_prev" in batch:
            tokens = batch["us_tokens_prev"].float()
        elif "ultrasound_prev" in batch:
            tokens = self.us_encoder(batch["ultrasound_prev"])
        else:
            raise KeyError("this model has us_history=True: the batch needs 'ultrasound_prev' (the B-mode frame of "
                           "the previous chunk request) or 'us_tokens_prev' (its cached tokens)")
        return tokens + self.us_prev_embed

    def _suffix_mask(self, prefix_mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """(b, n) -> additive (b, 1, s, n + s), built once per chunk (a bool mask would be converted at every
        attention call). pi0: the state token sees the prefix and itself, not the actions."""
        H, b, n = self.config.horizon, prefix_mask.shape[0], prefix_mask.shape[1]
        s = H + (1 if self.config.base == "pi0" else 0)
        suffix = torch.ones(s, s, dtype=torch.bool, device=prefix_mask.device)
        if self.config.base == "pi0":
            suffix[0, 1:] = False
        allowed = torch.cat([prefix_mask[:, None, :].expand(b, s, n), suffix.expand(b, s, s)], dim=2)[:, None]
        return torch.zeros(allowed.shape, dtype=dtype, device=allowed.device).masked_fill(~allowed, float("-inf"))

    def encode_prefix(self, batch: dict[str, Any],
                      words: tuple[torch.Tensor, torch.Tensor] | None = None) -> PrefixCache:
        """Everything that depends on the observation only: run once per chunk (``words``: see
        :meth:`embed_prefix`)."""
        cfg, H = self.config, self.config.horizon
        state_norm = self.normalizer.normalize("state", batch["state"])
        x, mask = self.embed_prefix(batch, state_norm, words)
        hidden, f_vl = self.trunk(x, mask)  # hidden: n_layers + 1 tensors (b, n, d); F_vl (b, n, d)
        n_layers = len(hidden) - 1
        # expert layer i reads the output of VLM layer i (scaled when the trunk has more layers), so the last
        # VLM block feeds the expert in every preset (reading layer inputs left it without gradient without FUSFM)
        kv = [block.prefix_kv(hidden[(i + 1) * n_layers // cfg.depth]) for i, block in enumerate(self.expert_blocks)]
        fused = alpha = None
        if cfg.ultrasound == "fusfm" or cfg.force_moe:
            f_f = self.force_proj(self.normalizer.normalize("force", batch["force"]))[:, None]  # (b, 1, d)
        if cfg.ultrasound == "fusfm":
            f_u = self.us_tokens(batch)  # (b, m, d)
            if cfg.us_history:
                f_u = torch.cat([f_u, self.us_prev_tokens(batch)], dim=1)  # (b, 2m, d)
            # FUSFM acts per query token, so only the last H F_vl tokens (the ones read out) are computed
            f_m = self.fusfm(f_vl[:, -H:], f_u, f_f)  # (b, H, d)
            alpha = self.samm(batch["force"]) if cfg.samm else torch.ones(f_m.shape[0], device=f_m.device)
            fused = alpha[:, None, None].to(f_m.dtype) * f_m  # alpha(F) * F_m
        elif cfg.force_moe:
            fused = self.moe(f_vl, f_f, mask)[:, -H:]  # last H tokens of MoE([F_vl; F_f])
        if fused is not None and hasattr(self, "fusion_out"):
            fused = self.fusion_out(fused)
        state_token = self.state_proj(state_norm)[:, None, :] if cfg.base == "pi0" else None
        return PrefixCache(kv=kv, mask=self._suffix_mask(mask, x.dtype), state_token=state_token, fused=fused,
                           alpha=alpha, view=self.view_embedding(batch) if cfg.view_input else None)

    def view_embedding(self, batch: dict[str, Any]) -> torch.Tensor:
        """(b, 1, e) of the batch's ``view`` numbers (b, 6) (``vla.view_input``), normalised (``view_input``)."""
        if "view" not in batch:
            from vla.view_input import VIEW_INPUTS, MissingViewFeatures

            raise MissingViewFeatures(f"this model has view_input=True: the batch needs 'view' (b, "
                                      f"{len(VIEW_INPUTS)}): {', '.join(VIEW_INPUTS)} (vla.view_input)")
        return self.view_proj(self.normalizer.normalize("view", batch["view"]))[:, None, :]

    # ------------------------------------------------------------------ suffix
    def time_condition(self, time: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """What a denoising step takes from the flow time (b,) alone: pi0.5's adaRMS modulations
        (2 depth + 1, 3, b, 1, e), pi0's time embedding (b, e), in ``dtype`` (the action tokens'). The same at a
        given step of every chunk, so an inference path may keep it (``vla.traced.TracedVelocity``)."""
        cfg = self.config
        t_emb = posemb_sincos(time, cfg.expert_width, cfg.time_min_period, cfg.time_max_period).to(dtype)
        if cfg.base == "pi0":
            return t_emb
        cond = F.silu(self.time_mlp_out(F.silu(self.time_mlp_in(t_emb))))  # (b, e) adaRMS condition
        return self.adarms(cond)  # (2 depth + 1, 3, b, 1, e)

    def velocity(self, cache: PrefixCache, x_t: torch.Tensor, time: torch.Tensor | None,
                 time_cond: torch.Tensor | None = None) -> torch.Tensor:
        """Predicted velocity v_t (b, H, 6) for noisy normalised actions x_t (b, H, 6) at flow time (b,)
        (``time_cond``: :meth:`time_condition` of it, when the caller has it; ``time`` is then not read)."""
        cfg, H = self.config, self.config.horizon
        tokens = self.action_in_proj(x_t) + self.action_pos  # (b, H, e)
        if cache.view is not None:
            tokens = tokens + cache.view.to(tokens.dtype)  # the view input, on every action token
        cond = self.time_condition(time, tokens.dtype) if time_cond is None else time_cond
        mods = None
        if cfg.base == "pi0":
            t_tok = cond[:, None, :].expand(-1, H, -1)  # (b, H, e)
            tokens = self.action_time_mlp_out(F.silu(self.action_time_mlp_in(torch.cat([tokens, t_tok], -1))))
            tokens = torch.cat([cache.state_token.to(tokens.dtype), tokens], dim=1)  # (b, 1 + H, e)
        else:
            mods = cond
        for i, (block, kv) in enumerate(zip(self.expert_blocks, cache.kv)):
            tokens = block(tokens, kv, cache.mask, None if mods is None else mods[2 * i:2 * i + 2])
        final_mod = None if mods is None else (mods[-1][0], mods[-1][1])
        h = self.expert_norm(tokens, final_mod)[:, -H:]  # the last H expert tokens (b, H, e)
        if cache.fused is not None:
            h = h + cache.fused  # v_t = Linear(F_vl + alpha(F) * F_m), F_vl = expert (VLM-suffix) features
        return self.action_out_proj(h)

    # ------------------------------------------------------------------ training / sampling
    def compute_loss(self, batch: dict[str, Any], noise: torch.Tensor | None = None,
                     time: torch.Tensor | None = None,
                     generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """L = L_action + lambda * L_stage (the stage term only with SAMM).

        Args:
            batch: a training batch on the model's device.
            noise: (b, H, 6) standard normal; drawn from ``generator`` when None.
            time: (b,) flow times; drawn ~ Beta(1.5, 1) * 0.999 + 0.001 when None.
            generator: random source for noise and time.

        Returns:
            The total loss and its parts (detached): ``action``, and with SAMM ``stage`` and ``alpha_mean``.
        """
        actions = self.normalizer.normalize_actions(batch["actions"], batch["force"])  # (b, H, 6)
        b, dev = actions.shape[0], actions.device
        if noise is None:
            noise = torch.randn(actions.shape, generator=generator, device=dev)
        if time is None:
            # Beta(1.5, 1) by inverse CDF (CDF = t^1.5) so that a torch.Generator drives it
            u = torch.rand(b, generator=generator, device=dev)
            time = u.pow(1.0 / 1.5) * 0.999 + 0.001
        t = time[:, None, None]
        x_t = t * noise + (1.0 - t) * actions
        target = noise - actions
        cache = self.encode_prefix(batch)
        v_t = self.velocity(cache, x_t, time)
        per_step = (v_t.float() - target).pow(2).mean(-1)  # (b, H)
        valid = (~batch["action_is_pad"]).float() if "action_is_pad" in batch else torch.ones_like(per_step)
        l_action = (per_step * valid).sum() / valid.sum().clamp_min(1.0)
        parts = {"action": l_action.detach()}
        loss = l_action
        if self.config.samm:
            l_stage = self.samm.stage_loss(cache.alpha, batch["stage"])
            loss = loss + self.config.stage_loss_weight * l_stage
            parts.update(stage=l_stage.detach(), alpha_mean=cache.alpha.detach().mean())
        return loss, parts

    @torch.no_grad()
    def sample_actions(self, batch: dict[str, Any], noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None, num_steps: int | None = None,
                       velocity=None, prefix=None) -> torch.Tensor:
        """Raw (unnormalised) action chunks (b, H, 6): Euler integration from noise (t = 1) to t = 0.

        ``velocity`` / ``prefix``: what computes a denoising step and the prefix, ``self.velocity`` and
        ``self.encode_prefix`` by default (``vla.traced``: the same results through traces)."""
        cfg = self.config
        velocity = velocity or self.velocity
        cache = (prefix or self.encode_prefix)(batch)  # once per chunk
        b, dev = cache.mask.shape[0], cache.mask.device
        steps = num_steps or cfg.num_steps
        x = noise if noise is not None else torch.randn(b, cfg.horizon, cfg.action_dim, generator=generator,
                                                        device=dev)
        dt = -1.0 / steps
        for i in range(steps):
            time = torch.full((b,), 1.0 - i / steps, device=dev)
            x = x + dt * velocity(cache, x, time).float()
        return self.normalizer.unnormalize_actions(x, batch["force"])
