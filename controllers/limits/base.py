"""The Limit protocol and what a limit sees and returns."""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np


class QPContext(NamedTuple):
    """The state a limit is computed from.

    Attributes:
        q: measured joint positions [rad].
        J: probe_tip Jacobian (v; ω) in base axes, (6, 6).
        R_base_probe: probe orientation in base_link (its z column is the probe axis).
        force_n: filtered probe-axis contact force [N], positive when pressing.
        dt_s: control period [s].
    """

    q: np.ndarray
    J: np.ndarray
    R_base_probe: np.ndarray
    force_n: float
    dt_s: float


class Constraint(NamedTuple):
    """Constraints on q̇: rows ``G q̇ ≤ h`` and/or bounds ``lb ≤ q̇ ≤ ub`` (any may be None)."""

    G: np.ndarray | None = None
    h: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None


@runtime_checkable
class Limit(Protocol):
    """One inequality of the QP."""

    def compute_qp_inequalities(self, context: QPContext) -> Constraint:
        """Constraints on q̇ for the next control period."""
