"""Joint speed limits: |q̇_i| ≤ v_max,i."""

from __future__ import annotations

import numpy as np

from controllers.limits.base import Constraint, QPContext


class JointVelocityLimit:
    """Box ``−v_max ≤ q̇ ≤ v_max`` [rad/s] (the UR7e allows π rad/s; scanning needs far less).

    Args:
        v_max_rad_s: per-joint bound (scalar or (6,)).
    """

    def __init__(self, v_max_rad_s: float | np.ndarray = 1.5):
        self.v_max = np.broadcast_to(np.asarray(v_max_rad_s, float), (6,)).copy()
        if np.any(self.v_max <= 0) or np.any(self.v_max > np.pi):
            raise ValueError(f"joint speed limits must lie in (0, π] rad/s, got {self.v_max}")

    def compute_qp_inequalities(self, context: QPContext) -> Constraint:
        """Bounds on q̇ [rad/s]."""
        return Constraint(lb=-self.v_max, ub=self.v_max)
