"""A synthetic episode source: plausible expert-like frames without physics, for tests and writer timing.

Task Description:
    The probe starts 12 cm from the target skin point in one of 8 directions, 8 cm above it, descends to the
    skin (stage 0 -> 1), then holds ~5 N (plus breathing ripple) while sweeping a few millimetres.
Randomizations:
    Episode length, contact frame, target point, sweep phase and sensor noise, all from the seed.
Success Conditions:
    Random with probability ``1 - fail_rate`` (fixed by the seed), to exercise the discard path; never when
    the drawn length exceeds the time limit (the episode is then cut there, as the runner does).

Frames follow the recorded-frame contract: action k is ``pose_log(T_k^-1 T_{k+1})``, the probe-frame increment
to the next frame's probe pose (``twin.spec`` action convention), the last one zero.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from scenarios.dataset.sources import SourceEpisode
from scenarios.protocol.collection import PlanEntry
from twin import spec
from twin.tasks import TASKS


def _ultrasound(rng: np.random.Generator, contact: bool, phase: float, size: tuple[int, int]) -> np.ndarray:
    """A B-mode-like sector: Rayleigh speckle on a layered echogenicity map, dark outside the sector."""
    h, w = size
    if not contact:
        return rng.integers(0, 6, size=(h, w), dtype=np.uint8)
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)
    angle = np.arctan2(cols - w / 2, rows + h * 0.3)
    inside = np.abs(angle) < 0.55
    depth = rows / h
    echo = 0.35 + 0.25 * np.sin(depth * 18 + phase) ** 2
    centre_row = h * (0.6 + 0.05 * np.sin(phase))
    organ = ((rows - centre_row) / (h * 0.18)) ** 2 + ((cols - w / 2) / (w * 0.25)) ** 2 < 1
    echo = np.where(organ, 0.15, echo) * np.exp(-1.2 * depth)
    speckle = rng.rayleigh(1.0, size=(h, w)).astype(np.float32)
    return np.clip(255 * echo * speckle * inside, 0, 255).astype(np.uint8)


def _camera(size: tuple[int, int], probe_uv: tuple[float, float], probe_height: float, wrist: bool) -> np.ndarray:
    """A flat-shaded render stand-in: bed, body ellipse and probe (side) or skin seen from the probe (wrist)."""
    h, w = size
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (0.55 + 0.25 * rows / h)[..., None] * np.array([180, 185, 190], np.float32)
    if wrist:
        radius = w * (0.2 + 2.0 * max(0.0, 0.1 - probe_height))
        skin = (rows - h / 2) ** 2 + (cols - w / 2) ** 2 < (w * 0.45 + radius) ** 2
        img[skin] = np.array([215, 170, 140], np.float32) * (0.8 + 0.2 * np.cos(cols[skin] / w * 3))[:, None]
        shade = np.clip(1.0 - probe_height * 4, 0.3, 1.0)
        return np.clip(img * shade, 0, 255).astype(np.uint8)
    img[rows > h * 0.7] = (90, 110, 130)  # bed
    body = ((rows - h * 0.6) / (h * 0.14)) ** 2 + ((cols - w * 0.5) / (w * 0.4)) ** 2 < 1
    img[body] = (210, 165, 135)
    u, v = probe_uv
    probe = (np.abs(cols - u * w) < w * 0.03) & (rows > v * h - h * 0.12) & (rows < v * h)
    img[probe] = (40, 40, 45)
    return img.astype(np.uint8)


@dataclass(frozen=True)
class SyntheticSource:
    """Generate an episode from a plan entry and seed (deterministic: same seed, same frames)."""

    frames: tuple[int, int] = (150, 290)  # episode length range [frames]; mean ~222 as the paper's 100k/450
    fail_rate: float = 0.1
    delay_s: float = 0.0  # sleep per episode, to give kill tests a window
    camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE
    us_size: tuple[int, int] = spec.DEFAULT_US_SIZE

    @classmethod
    def from_options(cls, options: dict[str, str]) -> "SyntheticSource":
        """Build from ``{"frames": "LO-HI", "fail_rate": "P", "delay_s": "S"}`` (all optional)."""
        kwargs: dict = {}
        unknown = set(options) - {"frames", "fail_rate", "delay_s"}
        if unknown:
            raise ValueError(f"unknown options {sorted(unknown)}")
        if "frames" in options:
            lo, _, hi = options["frames"].partition("-")
            kwargs["frames"] = (int(lo), int(hi or lo))
        if "fail_rate" in options:
            kwargs["fail_rate"] = float(options["fail_rate"])
        if "delay_s" in options:
            kwargs["delay_s"] = float(options["delay_s"])
        return cls(**kwargs)

    def __call__(self, entry: PlanEntry, seed: int, max_duration_s: float = 20.0) -> SourceEpisode:
        rng = np.random.default_rng(seed)
        n = int(rng.integers(self.frames[0], self.frames[1] + 1))
        too_long = n > max_duration_s * spec.POLICY_HZ + 1  # the runner's time limit: no success
        n = min(n, int(max_duration_s * spec.POLICY_HZ) + 1)
        contact = max(1, int(n * rng.uniform(0.25, 0.4)))
        heading = entry.start_direction * np.pi / 4
        target = np.array([0.45 + 0.03 * rng.standard_normal(), 0.02 * rng.standard_normal(), 0.18])
        target[0] += spec.LYING_POSITIONS[entry.lying_position]
        start = target + np.array([0.12 * np.cos(heading), 0.12 * np.sin(heading), 0.08])
        t = np.arange(n) / spec.POLICY_HZ
        s = np.clip(np.arange(n) / contact, 0, 1)
        ease = 3 * s**2 - 2 * s**3
        sweep = np.where(np.arange(n) >= contact, 0.004 * np.sin(0.8 * (t - t[contact]) + rng.uniform(0, 6)), 0.0)
        pos = start + (target - start) * ease[:, None]
        pos[:, 1] += sweep
        pos[:, 2] -= np.where(np.arange(n) >= contact, 0.004, 0.0)  # indentation [m]
        tilt = (1 - ease) * 0.3
        rotvecs = np.stack([np.pi + 0 * tilt, tilt * np.sin(heading), tilt * np.cos(heading)], axis=1)
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, :3, :3] = Rotation.from_rotvec(rotvecs).as_matrix()
        poses[:, :3, 3] = pos
        actions = np.zeros((n, spec.ACTION_DIM), np.float32)
        for k in range(n - 1):  # T_{k+1} = T_k @ exp(a_k), the spec's action convention
            actions[k] = spec.pose_log(np.linalg.inv(poses[k]) @ poses[k + 1])
        q_home = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
        breathing = 0.6 * np.sin(2 * np.pi * 0.29 * t)
        frames = []
        for k in range(n):
            in_contact = k >= contact
            fz = (5.0 + breathing[k] if in_contact else 0.0) + 0.1 * rng.standard_normal()
            force = np.array([0.2 * rng.standard_normal(), 0.2 * rng.standard_normal(), fz,
                              *(0.005 * rng.standard_normal(3))], np.float32)
            joints = q_home + np.array([pos[k, 1], pos[k, 2] - 0.2, pos[k, 0] - 0.45, tilt[k], 0.0, sweep[k] * 20])
            state = np.concatenate([joints, pos[k], rotvecs[k]]).astype(np.float32)
            uv = (0.5 + (pos[k, 0] - 0.45) * 2.0, 0.55 - (pos[k, 2] - 0.18) * 2.0)
            frames.append({
                spec.WRIST_IMAGE: _camera(self.camera_size, uv, pos[k, 2] - target[2], wrist=True),
                spec.SIDE_IMAGE: _camera(self.camera_size, uv, pos[k, 2] - target[2], wrist=False),
                spec.ULTRASOUND: _ultrasound(rng, in_contact, 0.3 * t[k], self.us_size),
                spec.STATE: state,
                spec.FORCE: force,
                spec.PROMPT: TASKS[entry.task].instruction,
                spec.ACTION: actions[k],
                spec.STAGE: int(in_contact),
                "timestamp": float(t[k]),
            })
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        success = bool(rng.random() >= self.fail_rate) and not too_long
        return SourceEpisode(frames=frames, success=success, body_type=spec.BODY_TYPES[entry.subject % 3],
                             metrics={"steps": n, "contact_frame": contact, "source": "synthetic"})
