"""The expert demonstrator of the dataset: it knows the subject's standard plane and moves like a sonographer.

What it does (its variations are drawn per episode from the episode seed, so a recorded episode is
reproducible):

1. From the start pose (one of the paper's eight directions) it moves to a hover pose 2–4 cm above the
   skin over the landing point, at a peak speed drawn from 2–4 cm/s with a slow speed modulation (±30 %).
2. It lands near — not on — the standard plane: 6–14 mm off in elevation, 5–12° in fan, 8–18° in yaw and up
   to 10 mm / 8° in slide and rock (``LANDING_ERROR``), as a sonographer's first placement is; contact is
   established at a force set-point drawn from 4.5–6.5 N.
3. It corrects towards the true plane in 2–3 sub-movements, each leaving 30–60 % of the remaining error (the
   last one none), at a search speed drawn from 0.5–1.5 cm/s, pausing 0.5–1.5 s after each as if reading the
   image.
4. It holds the plane (the episode ends on success).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.scanners import keys as K
from controllers.scanners.base import DT_STEP, ScannerPhases, increments_towards, local_pose, normal_force, probe_pose
from twin.spec import DEFAULT_FORCE_SETPOINT_N

# |first placement error| per parameter (random sign): larger than the plane tolerances, so the view needs
# the corrections a sonographer makes while watching the image
LANDING_ERROR = {"sy": (0.006, 0.014), "fan": (np.radians(5.0), np.radians(12.0)),
                 "yaw": (np.radians(8.0), np.radians(18.0)), "sx": (0.0, 0.010), "rock": (0.0, np.radians(8.0))}


class ExpertScanner(ScannerPhases):
    """Sonographer-like demonstrations towards the subject's true standard plane (see the module docstring).

    Args:
        force_range_n: the per-episode force set-point is drawn from this range [N].
        seed: added to the episode seed (several experts over the same episodes).
    """

    controller = "hybrid"

    def __init__(self, force_range_n: tuple[float, float] = (4.5, 6.5), seed: int = 0):
        lo, hi = force_range_n
        if not 2.0 <= lo <= hi <= 10.0:
            raise ValueError(f"force_range_n must lie within [2, 10] N with lo <= hi, got {force_range_n}")
        self.force_range, self.seed = (float(lo), float(hi)), int(seed)
        super().__init__(DEFAULT_FORCE_SETPOINT_N)

    def reset(self) -> None:
        """Forget the episode; its variations are drawn at the first observation."""
        super().reset()
        self.rng = None
        self.phase = "hover"

    def _draw(self, episode_seed: int) -> None:
        self.rng = rng = np.random.default_rng([self.seed, episode_seed, 0xE4])
        self.keeper.setpoint = float(rng.uniform(*self.force_range))
        self.approach_speed = float(rng.uniform(0.02, 0.04))
        self.search_speed = float(rng.uniform(0.005, 0.015))
        self.hover_m = float(rng.uniform(0.02, 0.04))
        self.speed_phase = float(rng.uniform(0, 2 * np.pi))
        self.error = np.array([rng.choice((-1, 1)) * rng.uniform(*LANDING_ERROR[k]) for k in LANDING_ERROR])
        n = int(rng.integers(2, 4))
        self.remaining_share = [float(rng.uniform(0.3, 0.6)) for _ in range(n - 1)] + [0.0]
        self.pauses = [int(rng.uniform(0.5, 1.5) / DT_STEP) for _ in range(n)]
        self.correction = 0

    def _offset_pose(self, err: np.ndarray) -> np.ndarray:
        sy, fan, yaw, sx, rock = err
        return local_pose(dx=sx, dy=sy, yaw=yaw, fan=fan, rock=rock)

    def first_contact_pose(self, obs: dict[str, Any]) -> np.ndarray:
        """The landing pose: the true plane with this episode's placement error."""
        return np.asarray(obs[K.STANDARD_PLANE], float) @ self._offset_pose(self.error)

    def _speed(self, base: float) -> float:
        self.speed_phase += 2 * np.pi * 0.4 * DT_STEP
        return base * (1.0 + 0.3 * np.sin(self.speed_phase))

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The next chunk of the demonstration."""
        if self.rng is None:
            self._draw(int(obs.get(K.SEED, 0)))
        T_now = probe_pose(obs)
        T_base_torso = np.asarray(obs[K.T_BASE_TORSO], float)
        if self.phase == "hover":
            T_hover = T_base_torso @ self.first_contact_pose(obs) @ local_pose(dz=-self.hover_m)
            actions, lin, ang = increments_towards(T_now, T_hover, self.horizon, self._speed(self.approach_speed),
                                                   self._speed(0.5))
            if lin < 0.004 and ang < 0.04:
                self.goto("approach")
            return {"actions": actions.astype(np.float32)}
        if self.phase in ("approach", "contact", "settle"):
            chunk = self.approach_and_contact(obs)
            if chunk is not None:
                return chunk
            self.goto("correct")
        self.steps_in_phase += 1
        T_goal = T_base_torso @ np.asarray(obs[K.STANDARD_PLANE], float) @ self._offset_pose(self.error)
        actions, lin, ang = increments_towards(T_now, T_goal, self.horizon, self._speed(self.search_speed),
                                               self._speed(0.15), lateral=True)
        if self.phase == "correct" and lin < 0.001 and ang < 0.01:
            self.goto("pause")
        elif self.phase == "pause" and self.steps_in_phase >= self.pauses[min(self.correction, len(self.pauses) - 1)]:
            if self.correction < len(self.remaining_share):
                self.error = self.error * self.remaining_share[self.correction]
                self.correction += 1
                self.goto("correct")
            else:
                self.goto("hold")
        return self.keeper.apply(actions, normal_force(obs))
