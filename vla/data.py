"""Batches: collating training items, moving them to a device, and turning a spec observation into a batch.

A training item (what a torch Dataset returns) has ``wrist_image`` uint8 (Hc, Wc, 3), ``side_image`` uint8
(Hc, Wc, 3), ``ultrasound`` uint8 (Hu, Wu), ``state`` float32 (12,), ``force`` float32 (6,), ``prompt`` str,
``actions`` float32 (H, 6) raw probe-frame increments, ``action_is_pad`` bool (H,), ``stage`` int64 ()
(0 = no contact, 1 = skin contact). A batch has the same keys with a leading batch dimension, ``prompt`` a list.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from twin import spec

ITEM_KEYS = ("wrist_image", "side_image", "ultrasound", "state", "force", "prompt", "actions", "action_is_pad",
             "stage")
# spec observation key -> batch key
OBS_TO_BATCH = {spec.WRIST_IMAGE: "wrist_image", spec.SIDE_IMAGE: "side_image", spec.ULTRASOUND: "ultrasound",
                spec.STATE: "state", spec.FORCE: "force", spec.PROMPT: "prompt"}


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack items (numpy arrays or tensors) into a batch; ``prompt`` stays a list of str."""
    batch: dict[str, Any] = {}
    for key in items[0]:
        values = [item[key] for item in items]
        if key == "prompt":
            batch[key] = [str(v) for v in values]
        else:
            batch[key] = torch.stack([v if isinstance(v, torch.Tensor) else torch.as_tensor(np.asarray(v))
                                      for v in values])
    return batch


def to_device(batch: dict[str, Any], device: torch.device | str) -> dict[str, Any]:
    """Move every tensor of a batch to ``device`` (float64 becomes float32)."""
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            value = value.float() if value.dtype == torch.float64 else value
            value = value.to(device, non_blocking=True)
        out[key] = value
    return out


def observation_to_batch(obs: dict[str, Any], device: torch.device | str = "cpu") -> dict[str, Any]:
    """A single spec observation (``observation/...`` keys) -> a batch of one on ``device``."""
    batch: dict[str, Any] = {}
    for obs_key, batch_key in OBS_TO_BATCH.items():
        if batch_key == "prompt":
            batch[batch_key] = [str(obs[obs_key])]
        else:
            batch[batch_key] = torch.from_numpy(np.ascontiguousarray(obs[obs_key]))[None].to(device)
    return batch


def resolve_device(name: str | torch.device = "auto") -> torch.device:
    """``"auto"``: CUDA when available, else the CPU; otherwise the named device.

    Raises:
        ValueError: CUDA was asked for and is not available.
    """
    if str(name) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {str(name)!r} asked for but CUDA is not available; use 'cpu' or 'auto'")
    return device
