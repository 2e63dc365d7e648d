"""What a controller sees each tick: :class:`RobotState` (re-exported by twin.world; no PyBullet here, so the
controllers read it without loading the physics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RobotState:
    """What a controller sees each tick (never the PyBullet client).

    Attributes:
        t_s: simulation time [s].
        q: joint positions [rad]; qd: joint velocities [rad/s].
        wrench: FT 300-S reading in ft_sensor (contact wrench on the tool, gravity compensated) [N, N·m].
        T_base_probe: measured probe_tip pose in base_link (from the joint encoders through Pinocchio).
        flange_wrench: the UR's built-in flange F/T reading, every 500 Hz tick, coarse (twin/flange_ft.py), in
            ft_sensor's axes [N, N·m]; None where no such channel is modelled.
    """

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray
    T_base_probe: np.ndarray
    flange_wrench: np.ndarray | None = None

    @property
    def normal_force_n(self) -> float:
        """Probe-axis contact force, positive when pressing (sensor z is the probe axis)."""
        return float(-self.wrench[2])
