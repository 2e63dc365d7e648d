"""A trained VLA checkpoint as a twin Policy: ``reset()`` and ``infer(obs) -> {"actions": (H, 6)}``.

``infer`` takes the spec observation (``twin.spec.OBS_KEYS``: uint8 images, float32 state and force, the
prompt), normalises inside the model, computes the prefix once, integrates ``num_steps`` Euler steps and
returns raw probe-frame increments (H, 6) float32 [m, rad] at 15 Hz. The initial noise comes from a generator
reseeded by ``reset()``, so an episode replays exactly.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from twin import spec
from vla.checkpoint import CheckpointError, load_model  # noqa: F401  (CheckpointError: part of the API)
from vla.data import observation_to_batch, resolve_device
from vla.traced import TracedPrefix, TracedVelocity


class VLAPolicy:
    """Wraps a :class:`vla.model.VLAModel` (in eval mode) as a Policy.

    Args:
        model: the model.
        seed: seed of the initial-noise generator, reapplied by :meth:`reset`.
        trace: run the prefix and the denoising steps through TorchScript traces (``vla.traced``:
            bit-identical, faster on the CPU); False runs them eagerly.
    """

    def __init__(self, model, seed: int = 0, trace: bool = True):
        self.model = model.eval()
        self.config = model.config
        self.device = next(model.parameters()).device
        self.seed = int(seed)
        self._velocity = TracedVelocity(self.model) if trace else None
        self._prefix = TracedPrefix(self.model) if trace else None
        self.reset()

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "auto", seed: int = 0,
                        threads: int | None = 1) -> VLAPolicy:
        """Load a checkpoint folder (or the latest checkpoint of a training run folder).

        Args:
            threads: torch CPU threads for inference (process-wide). One by default: a chunk is small, and on a
                shared or busy machine torch's default thread pool oversubscribes the cores — measured here, a
                20 ms chunk took a median 390 ms beside two training jobs. None keeps torch's setting.

        Raises:
            CheckpointError: the checkpoint is missing, corrupted or does not match its config.
        """
        if threads is not None:
            torch.set_num_threads(int(threads))
        return cls(load_model(path, device=resolve_device(device)), seed=seed)

    @property
    def controller(self) -> str:
        """The low-level controller the checkpoint expects (recorded in its config)."""
        return self.config.controller

    @property
    def replan_steps(self) -> int:
        """Executed steps of a chunk before the next inference (recorded in the checkpoint's config)."""
        return self.config.replan_steps

    @property
    def metadata(self) -> dict[str, Any]:
        """What a server announces about this policy."""
        cfg = self.config
        return {"policy": "vla", "preset": cfg.name, "size": cfg.size, "action_horizon": cfg.horizon,
                "action_dim": cfg.action_dim, "policy_hz": spec.POLICY_HZ, "controller": cfg.controller,
                "replan_steps": cfg.replan_steps, "force_targets": cfg.force_targets}

    def reset(self) -> None:
        """Restart the noise generator (the model itself is stateless between chunks)."""
        self._generator = torch.Generator().manual_seed(self.seed)

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """One action chunk for one observation.

        Raises:
            twin.spec.SpecError: the observation lacks a key or has the wrong shape/dtype for this checkpoint.
        """
        obs = spec.public_observation(obs)
        spec.check_observation(obs, camera_size=self.config.camera_size, us_size=self.config.us_size)
        batch = observation_to_batch(obs, self.device)
        noise = torch.randn(1, self.config.horizon, self.config.action_dim, generator=self._generator)
        with torch.inference_mode():
            actions = self.model.sample_actions(batch, noise=noise.to(self.device), velocity=self._velocity,
                                               prefix=self._prefix)
        return {"actions": actions[0].float().cpu().numpy().astype(np.float32)}
