"""A synthetic scanning dataset with learnable structure, for tests and for ``forceu train`` without --data.

Each item is drawn from its own seeded generator (``(seed, index)``), so the dataset is deterministic, needs no
memory beyond its size and any index can be read in any order. The action chunk depends on what the model can
see, so a policy that uses its inputs can fit it and one that ignores them cannot:

* **stage 0 (no contact)**, |f| < 2.5 N, an empty (speckle-only) B-mode image: the probe advances along its z
  axis (1.5 mm per step) and moves laterally towards a bright target drawn in the side camera image.
* **stage 1 (skin contact)**, Fz 3-12 N, a bright structure in the B-mode image: the probe regulates force
  (dz proportional to 5 N - Fz), slides to centre the structure laterally, and rotates about z by an amount
  set by the task of the prompt.

Increments decelerate along the chunk (step k is scaled by 1 - k / (2H)). One item in five has its last steps
padded (``action_is_pad``), as a dataset does at the end of an episode.
"""

from __future__ import annotations

import numpy as np
import torch

from twin.spec import DEFAULT_CAMERA_SIZE, DEFAULT_US_SIZE
from twin.tasks import TASKS

APPROACH_STEP_M = 1.5e-3  # probe-z advance per 15 Hz step before contact [m]
LATERAL_GAIN_M = 1.0e-3  # lateral step per unit of normalised target offset [m]
FORCE_GAIN_M_PER_N = 6e-5  # probe-z step per newton of force error in contact [m/N]
FORCE_SETPOINT_N = 5.0
ROTATION_PER_TASK_RAD = 0.01  # drz per task index away from task 3 [rad]


class SyntheticScans(torch.utils.data.Dataset):
    """Deterministic synthetic items in the training format (see ``vla.data``).

    Args:
        n: number of items.
        horizon: action chunk length H.
        camera_size: (height, width) of wrist and side images.
        us_size: (depth rows, scan lines) of the ultrasound image.
        seed: base seed; item i is generated from ``(seed, i)``.
    """

    def __init__(self, n: int = 512, horizon: int = 10, camera_size=DEFAULT_CAMERA_SIZE, us_size=DEFAULT_US_SIZE,
                 seed: int = 0):
        if n < 1 or horizon < 1:
            raise ValueError(f"n and horizon must be >= 1, got n={n}, horizon={horizon}")
        self.n, self.horizon, self.seed = int(n), int(horizon), int(seed)
        self.camera_size, self.us_size = tuple(camera_size), tuple(us_size)
        self.instructions = [task.instruction for task in TASKS.values()]

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.n:
            raise IndexError(f"index {index} out of range for {self.n} items")
        rng = np.random.default_rng([self.seed, int(index)])
        ch, cw = self.camera_size
        uh, uw = self.us_size
        task = int(rng.integers(len(self.instructions)))
        stage = int(rng.random() < 0.5)
        target = rng.uniform(-1.0, 1.0, size=2)  # side-camera target offset (x, y) in [-1, 1]
        lateral = float(rng.uniform(-1.0, 1.0))  # B-mode structure offset along the array, [-1, 1]
        depth = float(rng.uniform(0.3, 0.8))  # its depth, fraction of the image

        force = np.zeros(6, dtype=np.float32)
        if stage:
            force[2] = rng.uniform(3.0, 12.0)
            force[:2] = rng.normal(0.0, 0.3, size=2)
        else:
            force[2] = rng.uniform(0.0, 2.5)
        force[3:] = rng.normal(0.0, 0.01, size=3)  # torques [N m]
        state = rng.normal(0.0, 0.2, size=12).astype(np.float32)

        side = rng.integers(0, 40, size=(ch, cw, 3), dtype=np.uint8)
        r = max(ch // 8, 2)
        cy, cx = int((target[1] + 1) / 2 * (ch - 2 * r)) + r, int((target[0] + 1) / 2 * (cw - 2 * r)) + r
        side[cy - r:cy + r, cx - r:cx + r] = (230, 200, 60)
        wrist = rng.integers(0, 30, size=(ch, cw, 3), dtype=np.uint8) + np.uint8(150 if stage else 40)
        us = rng.integers(0, 25, size=(uh, uw), dtype=np.uint8)
        if stage:
            rows, cols = np.mgrid[0:uh, 0:uw]
            blob = ((rows - depth * uh) / (0.08 * uh)) ** 2 + ((cols - (lateral + 1) / 2 * uw) / (0.1 * uw)) ** 2
            us = np.maximum(us, np.where(blob < 1.0, 220, 60).astype(np.uint8))

        step = np.zeros(6, dtype=np.float64)
        if stage:
            step[2] = FORCE_GAIN_M_PER_N * (FORCE_SETPOINT_N - force[2])
            step[0] = 1.5 * LATERAL_GAIN_M * lateral
            step[5] = ROTATION_PER_TASK_RAD * (task - 2)
        else:
            step[2] = APPROACH_STEP_M
            step[:2] = LATERAL_GAIN_M * target
        scale = 1.0 - np.arange(self.horizon) / (2.0 * self.horizon)  # decelerate along the chunk
        actions = (scale[:, None] * step[None, :]).astype(np.float32)  # (H, 6)
        is_pad = np.zeros(self.horizon, dtype=bool)
        if rng.random() < 0.2 and self.horizon > 1:
            is_pad[self.horizon - int(rng.integers(1, max(self.horizon // 2, 1) + 1)):] = True
            actions[is_pad] = 0.0
        return {"wrist_image": wrist, "side_image": side, "ultrasound": us, "state": state, "force": force,
                "prompt": self.instructions[task], "actions": actions, "action_is_pad": is_pad,
                "stage": np.int64(stage)}
