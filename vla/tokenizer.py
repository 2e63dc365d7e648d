"""Prompt tokenizer: a fixed word vocabulary (stored in the checkpoint's config) with hashed unseen words.

Layout of one tokenised prompt (length ``config.prompt_len``)::

    [BOS, w_1, ..., w_m, PAD, ..., PAD]                       (max_prompt_tokens positions)
    [STATE, s_1, ..., s_12]                                    (pi0.5 only: the discretised state)

Words are lower-cased runs of letters and digits; a prompt longer than ``max_prompt_tokens - 1`` words is
truncated. Unseen words map to one of ``hash_buckets`` ids by CRC32 (stable across processes, unlike
``hash``), so free-text instructions work without a learned tokenizer.
"""

from __future__ import annotations

import re
import zlib

import torch

from vla.config import VLAConfig

PAD, BOS, STATE = 0, 1, 2
_N_SPECIAL = 3
_WORD = re.compile(r"[a-z0-9]+")


class PromptTokenizer:
    """Turns instructions (and, for pi0.5, the normalised state) into token ids."""

    def __init__(self, config: VLAConfig):
        self.config = config
        self.word_ids = {w: _N_SPECIAL + i for i, w in enumerate(config.vocab_words)}
        self.hash_offset = _N_SPECIAL + len(config.vocab_words)
        self.state_offset = self.hash_offset + config.hash_buckets
        self.vocab_size = self.state_offset + (config.state_bins if config.base == "pi0.5" else 0)

    def word_token(self, word: str) -> int:
        """Id of one lower-case word."""
        if word in self.word_ids:
            return self.word_ids[word]
        return self.hash_offset + zlib.crc32(word.encode("utf-8")) % self.config.hash_buckets

    def encode_words(self, prompts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ids and mask, both (b, max_prompt_tokens); mask True for real tokens."""
        n = self.config.max_prompt_tokens
        ids = torch.full((len(prompts), n), PAD, dtype=torch.long)
        for row, prompt in enumerate(prompts):
            tokens = [BOS] + [self.word_token(w) for w in _WORD.findall(str(prompt).lower())][: n - 1]
            ids[row, : len(tokens)] = torch.tensor(tokens, dtype=torch.long)
        return ids, ids != PAD

    def state_tokens(self, state_norm: torch.Tensor) -> torch.Tensor:
        """(b, state_dim) normalised state -> (b, 1 + state_dim) ids [STATE, bin_1, ...] (pi0.5)."""
        c, bins = self.config.state_clip, self.config.state_bins
        scaled = (state_norm.clamp(-c, c) + c) / (2 * c)  # [0, 1]
        bin_ids = (scaled * bins).long().clamp(0, bins - 1) + self.state_offset
        marker = torch.full((state_norm.shape[0], 1), STATE, dtype=torch.long, device=state_norm.device)
        return torch.cat([marker, bin_ids], dim=1)

    def encode(self, prompts: list[str], state_norm: torch.Tensor | None = None,
               device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        """Full prompt ids and mask, (b, prompt_len); ``state_norm`` is required for pi0.5."""
        ids, mask = self.encode_words(prompts)
        return self.with_state(ids.to(device), mask.to(device), state_norm)

    def with_state(self, ids: torch.Tensor, mask: torch.Tensor,
                   state_norm: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Word ids and mask (``encode_words``) -> the full prompt: for pi0.5 the state tokens appended (tensor
        operations only, so a trace can take the word ids as inputs); unchanged for pi0."""
        if self.config.base == "pi0.5":
            if state_norm is None:
                raise ValueError("pi0.5 prompts need the normalised state")
            state_ids = self.state_tokens(state_norm)
            ids = torch.cat([ids, state_ids], dim=1)
            mask = torch.cat([mask, torch.ones_like(state_ids, dtype=torch.bool)], dim=1)
        return ids, mask
