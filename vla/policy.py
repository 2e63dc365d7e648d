"""A trained VLA checkpoint as a twin Policy: ``reset()`` and ``infer(obs) -> {"actions": (H, 6)}``.

``infer`` takes the spec observation (``twin.spec.OBS_KEYS``: uint8 images, float32 state and force, the
prompt), normalises inside the model, computes the prefix once, integrates ``num_steps`` Euler steps and
returns raw probe-frame increments (H, 6) float32 [m, rad] at 15 Hz. The initial noise comes from a generator
reseeded by ``reset()``, so an episode replays exactly.
"""

from __future__ import annotations

import collections
import copy
import math
import os
from typing import Any, Sequence

import numpy as np
import torch

from twin import spec
from vla.checkpoint import CheckpointError, load_model  # noqa: F401  (CheckpointError: part of the API)
from vla.data import observation_to_batch, resolve_device
from vla.traced import READY_RUNS, TracedPrefix, TracedVelocity


class VLAPolicy:
    """Wraps a :class:`vla.model.VLAModel` (in eval mode) as a Policy.

    Args:
        model: the model.
        seed: seed of the initial-noise generator, reapplied by :meth:`reset`.
        trace: run the prefix and the denoising steps through TorchScript traces (``vla.traced``:
            bit-identical, faster on the CPU); False runs them eagerly.
        ensemble: temporal ensembling of overlapping chunks (ACT, Zhao et al. 2023): the increment returned for
            a step is the mean of every stored chunk's prediction for it, weighted ``exp(-ensemble * i)`` with
            ``i`` the chunk's rank from the oldest (ACT's weighting: older predictions count more; ACT used 0.01).
            Chunks are placed in time by counting calls, one every ``replan_steps`` steps, which is how the
            episode runner asks. None (the default) returns each chunk as sampled.
        replan_steps: executed steps of a chunk before the next inference, overriding the checkpoint's
            (``config.replan_steps``, 2 for the presets); None keeps it.
        noise_scale: the initial noise's standard deviation (1.0, the default, is the distribution the model was
            trained from; 0 starts every chunk at the noise's mean, so the chunk is a deterministic function of
            the observation; values between sharpen the sampled distribution, as a sampling temperature would).
            The generator is drawn from either way, so the draws of later chunks do not depend on it.
    """

    def __init__(self, model, seed: int = 0, trace: bool = True, ensemble: float | None = None,
                 replan_steps: int | None = None, noise_scale: float = 1.0):
        self.model = model.eval()
        self.config = model.config
        self.device = next(model.parameters()).device
        self.seed = int(seed)
        if replan_steps is not None and not (isinstance(replan_steps, int) and not isinstance(replan_steps, bool)
                                             and 1 <= replan_steps <= self.config.horizon):
            raise ValueError(f"replan_steps={replan_steps!r}: give an integer in 1..{self.config.horizon} (the "
                             f"chunk's horizon), or None for the checkpoint's {self.config.replan_steps}")
        if self.config.us_history and replan_steps not in (None, self.config.replan_steps):
            raise ValueError(f"replan_steps={replan_steps!r}: this checkpoint (us_history) was trained on the frame "
                             f"{self.config.history_steps} steps earlier, so it must re-plan every "
                             f"{self.config.replan_steps} steps (leave replan_steps at None)")
        self._replan_steps = self.config.replan_steps if replan_steps is None else replan_steps
        if ensemble is not None and not (isinstance(ensemble, (int, float)) and not isinstance(ensemble, bool)
                                         and math.isfinite(ensemble) and ensemble >= 0.0):
            raise ValueError(f"ensemble={ensemble!r}: give a finite weight decay >= 0 per chunk of age "
                             "(0: a plain mean of the overlapping chunks), or None for no ensembling")
        self.ensemble = None if ensemble is None else float(ensemble)
        if not (isinstance(noise_scale, (int, float)) and not isinstance(noise_scale, bool)
                and math.isfinite(noise_scale) and noise_scale >= 0.0):
            raise ValueError(f"noise_scale={noise_scale!r}: give a finite standard deviation >= 0 of the initial "
                             "noise (1.0: as trained; 0: every chunk from the noise's mean)")
        self.noise_scale = float(noise_scale)
        self._velocity = TracedVelocity(self.model) if trace else None
        self._prefix = TracedPrefix(self.model) if trace else None
        if trace:
            self.warmup()
        self.reset()

    def warmup(self, batch_size: int = 1) -> None:
        """Build the traces now, on a blank observation of the spec's shapes (the layout every episode's
        observations have), and run them until TorchScript has optimised them (``vla.traced.READY_RUNS``
        chunks), so that no episode's first chunk pays for either: the runner times each answer against the
        supervisor's deadline (1 s); two traces built on a loaded machine came close to it, and the prefix's
        optimisation at its second run made an episode's first chunk 2-4 times a later one (docs/control.md).
        The noise generator is not touched, so episodes replay exactly whether or not this ran.

        Args:
            batch_size: the number of observations per forward to build them for (``infer_batch``: one trace
                per batch size; the lockstep runner warms every size it will use).
        """
        cfg = self.config
        blank = {spec.WRIST_IMAGE: np.zeros((*cfg.camera_size, 3), np.uint8),
                 spec.SIDE_IMAGE: np.zeros((*cfg.camera_size, 3), np.uint8),
                 spec.ULTRASOUND: np.zeros(tuple(cfg.us_size), np.uint8),
                 spec.STATE: np.zeros(spec.STATE_DIM, np.float32), spec.FORCE: np.zeros(spec.FORCE_DIM, np.float32),
                 spec.PROMPT: ""}
        spec.check_observation(blank, camera_size=cfg.camera_size, us_size=cfg.us_size)
        b = int(batch_size)
        views = [np.zeros(cfg.view_dim, np.float32)] * b if cfg.view_input else None
        for _ in range(READY_RUNS):  # each chunk runs the prefix once and the step num_steps times
            self._sample_many([blank] * b, [torch.zeros(1, cfg.horizon, cfg.action_dim)] * b,
                              [blank[spec.ULTRASOUND]] * b, views)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "auto", seed: int = 0,
                        threads: int | None = 1, ensemble: float | None = None,
                        replan_steps: int | None = None, noise_scale: float = 1.0) -> VLAPolicy:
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
        return cls(load_model(path, device=resolve_device(device)), seed=seed, ensemble=ensemble,
                   replan_steps=replan_steps, noise_scale=noise_scale)

    @property
    def controller(self) -> str:
        """The low-level controller the checkpoint expects (recorded in its config)."""
        return self.config.controller

    @property
    def required_keys(self) -> tuple[str, ...] | None:
        """The observation keys the model reads (``twin.spec``'s policy attribute): every key but the B-mode image
        for a checkpoint without ultrasound (``config.ultrasound == "none"``: the pi0 / pi0.5 baselines, whose prefix
        never reads it), so the runner does not form that image for them; None (every key) otherwise. A request
        without the image gets a blank one (``_check``), which such a model ignores: the same actions bit for bit."""
        if self.config.ultrasound == "none" and not self.config.us_history:
            return tuple(k for k in spec.OBS_KEYS if k != spec.ULTRASOUND)
        return None

    @property
    def privileged(self) -> bool:
        """A ``view_input`` checkpoint reads the registration, the atlas plane, the task and the seed
        (``vla.view_input.CONTEXT_KEYS``), so the runner must give it privileged keys; any other reads none."""
        return bool(self.config.view_input)

    @property
    def privileges(self) -> tuple[str, ...]:
        """What it uses of them (``controllers.scanners.privileges``): those of ``hybrid?perception=learned``."""
        from vla.view_input import PRIVILEGES

        return PRIVILEGES if self.config.view_input else ()

    @property
    def replan_steps(self) -> int:
        """Executed steps of a chunk before the next inference (the checkpoint's config unless overridden)."""
        return self._replan_steps

    @property
    def metadata(self) -> dict[str, Any]:
        """What a server announces about this policy."""
        cfg = self.config
        return {"policy": "vla", "preset": cfg.name, "size": cfg.size, "action_horizon": cfg.horizon,
                "action_dim": cfg.action_dim, "policy_hz": spec.POLICY_HZ, "controller": cfg.controller,
                "replan_steps": self.replan_steps, "force_targets": cfg.force_targets, "ensemble": self.ensemble,
                "noise_scale": self.noise_scale,
                # the image sizes it reads: forceu serve refuses other sizes before infer (scenarios.policies.frames)
                "camera_size": list(cfg.camera_size), "us_size": list(cfg.us_size)}

    def reset(self) -> None:
        """Restart the noise generator (and forget the previous B-mode frame of a ``us_history`` model, the
        episode's view numbers of a ``view_input`` one)."""
        self._generator = torch.Generator().manual_seed(self.seed)
        self._chunks: list[tuple[int, np.ndarray]] = []  # (first step, chunk) of the chunks still overlapping
        self._calls = 0
        # us_history: the B-mode frames of the last history_steps / replan_steps requests and this one
        self._us_frames: collections.deque = collections.deque(
            maxlen=self.config.history_steps // self.config.replan_steps + 1)  # history_steps is 0 without it
        self._view = None  # view_input: this episode's view numbers (vla.view_input.EpisodeView), from its 1st chunk

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """One action chunk for one observation.

        Raises:
            twin.spec.SpecError: the observation lacks a key or has the wrong shape/dtype for this checkpoint.
        """
        prepared = self._prepare(obs)  # (obs, noise, history frame[, view numbers])
        return self._finish(self._sample_many(*([part] for part in prepared))[0])

    # ------------------------------------------------------------------ batches (the plug-in opt-in, twin.spec)
    def fork(self) -> VLAPolicy:
        """A policy for one more episode in lockstep: this one's model, weights and traces, its own episode state
        (noise generator at ``seed``, ensembling chunks, B-mode history, view numbers), reset."""
        twin_policy = copy.copy(self)
        twin_policy.reset()
        return twin_policy

    def infer_batch(self, members: Sequence[VLAPolicy], observations: Sequence[dict[str, Any]]) -> list[dict]:
        """What ``[m.infer(o) for m, o in zip(members, observations)]`` returns, from one forward of the model
        for all of them: each member draws its own noise from its own generator and keeps its own history and
        ensembling; the observations are stacked into one batch (b = len(members)).

        The batched forward gives each episode the actions of its single forward to float tolerance, bit for bit
        on the CPU where the kernels' results do not depend on the batch size (``tests/vla/test_vla_batch.py``
        says which; docs/twin.md, "Batched policy calls").

        Raises:
            ValueError: the members are not forks of this policy (another model), or the counts differ.
            twin.spec.SpecError: an observation does not follow the spec (no member's state has moved then).
        """
        if len(members) != len(observations) or not members:
            raise ValueError(f"infer_batch: {len(members)} members for {len(observations)} observations; give one "
                             "observation per member, at least one")
        strangers = [i for i, m in enumerate(members) if getattr(m, "model", None) is not self.model]
        if strangers:
            raise ValueError(f"infer_batch: members {strangers} are not forks of this policy (another model)")
        for member, obs in zip(members, observations):  # all checked before any generator moves
            member._view_context(obs)
            member._check(obs)
        prepared = [m._prepare(obs) for m, obs in zip(members, observations)]
        chunks = self._sample_many(*(list(part) for part in zip(*prepared)))
        return [m._finish(chunk) for m, chunk in zip(members, chunks)]

    def _check(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The public observation, checked against this checkpoint's spec (SpecError otherwise)."""
        obs = spec.public_observation(obs)
        if spec.ULTRASOUND not in obs and self.required_keys is not None:  # a model that never reads it
            obs[spec.ULTRASOUND] = np.zeros(tuple(self.config.us_size), np.uint8)
        spec.check_observation(obs, camera_size=self.config.camera_size, us_size=self.config.us_size)
        return obs

    def _prepare(self, obs: dict[str, Any]) -> tuple:
        """(public observation, initial noise (1, H, 6), history frame or None[, view numbers (6,) of a
        ``view_input`` checkpoint]) of one request; moves this episode's generator, history and view tracker."""
        # checked before the noise is drawn and the frame kept: a refused observation leaves the episode as it was
        context = self._view_context(obs)
        obs = self._check(obs)
        noise = torch.randn(1, self.config.horizon, self.config.action_dim, generator=self._generator)
        if self.noise_scale != 1.0:
            noise = noise * self.noise_scale
        previous = None
        if self.config.us_history:  # the history frame: the request history_steps earlier, else the episode's first
            self._us_frames.append(np.array(obs[spec.ULTRASOUND], copy=True))
            previous = self._us_frames[0]
        if context is None:
            return obs, noise, previous
        if self._view is None:
            from vla.view_input import EpisodeView

            self._view = EpisodeView()
        return obs, noise, previous, self._view.update(obs, context)

    def _view_context(self, obs: dict[str, Any]):
        """A ``view_input`` checkpoint's (task, atlas plane, torso pose, seed) of the observation
        (``vla.view_input.EpisodeView.context``; None for any other); raises ``vla.view_input.ViewInputError``
        naming the keys it lacks."""
        if not self.config.view_input:
            return None
        from vla.view_input import EpisodeView

        return EpisodeView.context(obs)

    def _finish(self, chunk: np.ndarray) -> dict[str, Any]:
        """The reply of one sampled chunk (H, 6), ensembled with this episode's earlier chunks if asked."""
        if self.ensemble is not None:
            chunk = self._ensembled(chunk)
        return {"actions": chunk}

    def _sample(self, obs: dict[str, Any], noise: torch.Tensor, previous_us: np.ndarray | None = None) -> np.ndarray:
        """The raw chunk (H, 6) float32 for a public observation already checked against the spec, from
        ``noise`` (``previous_us``: the history frame, for ``us_history`` models)."""
        return self._sample_many([obs], [noise], [previous_us])[0]

    def _sample_many(self, observations: list[dict[str, Any]], noises: list[torch.Tensor],
                     previous_us: list[np.ndarray | None], views: list[np.ndarray] | None = None) -> list[np.ndarray]:
        """Raw chunks (H, 6) float32 of checked public observations, in one forward (b = len(observations));
        ``views``: the view numbers of each (``view_input`` checkpoints)."""
        singles = [observation_to_batch(obs, self.device) for obs in observations]
        batch = {key: ([p for one in singles for p in one[key]] if key == "prompt"
                       else torch.cat([one[key] for one in singles]))
                 for key in singles[0]}  # (b, ...) tensors; a batch of one is the single batch unchanged
        if self.config.us_history:
            batch["ultrasound_prev"] = torch.stack([torch.from_numpy(np.ascontiguousarray(p))
                                                    for p in previous_us]).to(self.device)
        if views is not None:
            batch["view"] = torch.from_numpy(np.stack(views).astype(np.float32)).to(self.device)
        with torch.inference_mode():
            actions = self.model.sample_actions(batch, noise=torch.cat(noises).to(self.device),
                                               velocity=self._velocity, prefix=self._prefix)  # (b, H, 6)
        return [a.float().cpu().numpy().astype(np.float32) for a in actions]

    def _ensembled(self, chunk: np.ndarray) -> np.ndarray:
        """The weighted mean, step by step, of ``chunk`` and the earlier chunks that cover the same steps."""
        start = self._calls * self.replan_steps
        self._calls += 1
        horizon = len(chunk)
        self._chunks = [(s, c) for s, c in self._chunks if s + len(c) > start] + [(start, chunk)]
        total = np.zeros(chunk.shape, np.float64)
        weight = np.zeros((horizon, 1), np.float64)
        for rank, (s, c) in enumerate(self._chunks):  # oldest first, as ACT weights them
            w = math.exp(-self.ensemble * rank)
            lo = start - s
            n = min(len(c) - lo, horizon)
            total[:n] += w * c[lo:lo + n]
            weight[:n] += w
        return (total / weight).astype(np.float32)
