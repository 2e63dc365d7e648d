"""Normalisation statistics (mean / std of state, force and actions) and the module that applies them.

The statistics dict, stored as ``stats.json`` in every checkpoint and accepted from a dataset's
``meta/stats.json`` in the same shape::

    {"state": {"mean": [12 floats], "std": [12 floats]},
     "force": {"mean": [6 floats], "std": [6 floats]},
     "actions": {"mean": [6 floats], "std": [6 floats]}}

Action statistics are per action dimension, pooled over every (non-padded) step of every chunk.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from twin.spec import CONTACT_FORCE_N

STAT_KEYS = ("state", "force", "actions")
STAGE_KEYS = ("actions_free", "actions_contact")  # per-stage action statistics (VLAConfig.stage_norm)
VIEW_KEY = "view"  # the view input's statistics (VLAConfig.view_input), in a view_input checkpoint only
STD_FLOOR = 1e-6  # a constant feature normalises to 0 instead of dividing by 0


def in_contact(force: Any) -> Any:
    """Whether each observation is in skin contact, from its force (..., 6): the probe-axis push ``-Fz``."""
    return -force[..., 2] > CONTACT_FORCE_N


def compute_stats(dataset: Any, max_items: int | None = 20_000) -> dict[str, dict[str, list[float]]]:
    """Mean and standard deviation of state, force and actions over a dataset of training items.

    Args:
        dataset: a sequence of items in the training format (``state`` (12,), ``force`` (6,), ``actions``
            (H, 6), optional ``action_is_pad`` (H,)), numpy arrays or tensors.
        max_items: look at most at this many items, evenly spaced (None: all of them).

    Returns:
        The statistics dict (lists of floats; see the module docstring).

    Raises:
        ValueError: the dataset is empty or an item lacks a key.
    """
    n = len(dataset)
    if n == 0:
        raise ValueError("cannot compute normalisation statistics of an empty dataset")
    indices = range(n) if max_items is None or n <= max_items else np.linspace(0, n - 1, max_items).astype(int)
    keys = (*STAT_KEYS, *STAGE_KEYS)
    sums = {k: None for k in keys}
    squares = {k: None for k in keys}
    counts = dict.fromkeys(keys, 0)
    for i in indices:
        item = dataset[int(i)]
        missing = [k for k in STAT_KEYS if k not in item]
        if missing:
            raise ValueError(f"dataset item {int(i)} lacks {missing}; has {sorted(item)}")
        rows = {"state": _as_np(item["state"])[None], "force": _as_np(item["force"])[None]}
        actions = _as_np(item["actions"])
        if "action_is_pad" in item:
            actions = actions[~_as_np(item["action_is_pad"]).astype(bool)]
        rows["actions"] = actions
        rows[STAGE_KEYS[int(bool(in_contact(rows["force"][0])))]] = actions
        for key, values in rows.items():
            sums[key] = values.sum(0) if sums[key] is None else sums[key] + values.sum(0)
            squares[key] = (values ** 2).sum(0) if squares[key] is None else squares[key] + (values ** 2).sum(0)
            counts[key] += values.shape[0]
    stats = {}
    for key in keys:
        if sums[key] is None:  # e.g. no frame in contact: fall back to the pooled statistics
            stats[key] = dict(stats["actions"])
            continue
        mean = sums[key] / max(counts[key], 1)
        var = np.maximum(squares[key] / max(counts[key], 1) - mean ** 2, 0.0)
        stats[key] = {"mean": [float(x) for x in mean], "std": [float(x) for x in np.sqrt(var)]}
    return stats


def _as_np(value: Any) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float64)


def identity_stats(state_dim: int, force_dim: int, action_dim: int) -> dict[str, dict[str, list[float]]]:
    """Statistics that leave values unchanged (mean 0, std 1): an untrained model's placeholder."""
    return {key: {"mean": [0.0] * n, "std": [1.0] * n}
            for key, n in (("state", state_dim), ("force", force_dim), ("actions", action_dim))}


def validate_stats(stats: Any, dims: dict[str, int]) -> dict[str, dict[str, list[float]]]:
    """Check the statistics dict's shape; return it with plain float lists.

    Args:
        stats: the candidate dict.
        dims: expected length per key, e.g. ``{"state": 12, "force": 6, "actions": 6}``.

    Raises:
        ValueError: naming the first key that is missing, of the wrong length, or not finite.
    """
    if not isinstance(stats, dict):
        raise ValueError(f"normalisation stats must be a dict with keys {list(STAT_KEYS)}, got "
                         f"{type(stats).__name__}")
    clean = {}
    for key, n in dims.items():
        entry = stats.get(key)
        if not isinstance(entry, dict) or "mean" not in entry or "std" not in entry:
            raise ValueError(f"normalisation stats lack {key!r}: {{'mean': [...], 'std': [...]}} expected")
        clean[key] = {}
        for part in ("mean", "std"):
            values = [float(x) for x in np.asarray(entry[part], dtype=np.float64).reshape(-1)]
            if len(values) != n:
                raise ValueError(f"normalisation stats {key}.{part} has {len(values)} values, expected {n}")
            if not all(math.isfinite(x) for x in values) or (part == "std" and min(values) < 0):
                raise ValueError(f"normalisation stats {key}.{part} must be finite (and >= 0 for std)")
            clean[key][part] = values
    return clean


class Normalizer(nn.Module):
    """z-score normalisation of state, force and actions (buffers rebuilt from stats.json, not saved twice).

    With per-stage statistics (``actions_free``, ``actions_contact``) the actions are normalised with those of
    their observation's stage (:func:`normalize_actions`).
    """

    def __init__(self, stats: dict[str, dict[str, list[float]]]):
        super().__init__()
        self.stage_norm = all(k in stats for k in STAGE_KEYS)
        extra = (VIEW_KEY,) if VIEW_KEY in stats else ()  # a view_input model's (vla.view_input)
        for key in STAT_KEYS + (STAGE_KEYS if self.stage_norm else ()) + extra:
            self.register_buffer(f"{key}_mean", torch.tensor(stats[key]["mean"], dtype=torch.float32),
                                 persistent=False)
            std = torch.tensor(stats[key]["std"], dtype=torch.float32).clamp_min(STD_FLOOR)
            self.register_buffer(f"{key}_std", std, persistent=False)

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) raw -> normalised."""
        return (x.float() - getattr(self, f"{key}_mean")) / getattr(self, f"{key}_std")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., dim) normalised -> raw."""
        return x.float() * getattr(self, f"{key}_std") + getattr(self, f"{key}_mean")

    def _action_stats(self, force: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) (b, 1, dim) of each sample's stage, or the pooled ones without per-stage statistics."""
        if not self.stage_norm:
            return self.actions_mean, self.actions_std
        contact = in_contact(force.float())[:, None, None]  # (b, 1, 1)
        mean = torch.where(contact, self.actions_contact_mean, self.actions_free_mean)
        std = torch.where(contact, self.actions_contact_std, self.actions_free_std)
        return mean, std

    def normalize_actions(self, actions: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
        """(b, H, dim) raw chunks -> normalised, with the statistics of each observation's stage."""
        mean, std = self._action_stats(force)
        return (actions.float() - mean) / std

    def unnormalize_actions(self, x: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
        """(b, H, dim) normalised chunks -> raw, with the statistics of each observation's stage."""
        mean, std = self._action_stats(force)
        return x.float() * std + mean
