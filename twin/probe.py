"""Geometry of the convex abdominal probe (frame ``probe_tip``: centre of the face, z into the tissue, x along the array).

Values from docs/design.md, "The convex probe": 2.5–5 MHz convex probes with about 256 elements, a 60–73° sector and a
45–50 mm radius of curvature, imaging 160–200 mm deep (NVIDIA i4h ``ultrasound_raytracing.py`` uses 73°, 45 mm, 2.5 MHz,
180 mm). With a 50 mm radius a 73° sector gives a 59.5 mm footprint, the "about 60 × 20 mm" of the hardware.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ConvexProbe:
    """A curvilinear array. The face is the arc z = R cos θ − R, x = R sin θ, |θ| ≤ sector/2, |y| ≤ width/2."""

    radius_m: float = 0.050
    sector_rad: float = math.radians(73.0)
    width_m: float = 0.020  # elevation (across the array)
    n_elements: int = 256
    centre_frequency_hz: float = 3.5e6
    depth_m: float = 0.16  # displayed imaging depth below the face

    @property
    def half_sector(self) -> float:
        """Half the sector angle [rad]."""
        return 0.5 * self.sector_rad

    @property
    def footprint_m(self) -> tuple[float, float]:
        """(length along the array, width) of the face [m]."""
        return 2.0 * self.radius_m * math.sin(self.half_sector), self.width_m

    def element_angles(self, n: int | None = None) -> np.ndarray:
        """Angles θ [rad] of ``n`` evenly spaced scan lines across the sector (default: every element)."""
        n = self.n_elements if n is None else n
        return np.linspace(-self.half_sector, self.half_sector, n)

    def face_points(self, angles: np.ndarray, y: float = 0.0) -> np.ndarray:
        """Points of the face at arc angles ``angles`` in the probe frame, shape (n, 3) [m]."""
        r = self.radius_m
        return np.stack([r * np.sin(angles), np.full_like(angles, y), r * np.cos(angles) - r], axis=1)

    def arc_support(self, dx: float, dz: float) -> tuple[float, float]:
        """(x, z) of the arc point reaching furthest along the direction (dx, ·, dz) in the probe's x–z plane;
        continuous in the direction (clamped to the sector's ends). The flat elevation is handled by the caller."""
        th = math.atan2(dx, dz) if (dx or dz) else 0.0
        th = min(self.half_sector, max(-self.half_sector, th))
        r = self.radius_m
        return r * math.sin(th), r * math.cos(th) - r


DEFAULT_PROBE = ConvexProbe()
