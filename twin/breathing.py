"""Respiratory motion shared by the skin (contact, cameras) and the anatomy (ultrasound).

Free breathing at 0.29 Hz (range 0.15–0.46 Hz); liver cranio-caudal excursion 12.4 ± 1.8 mm, kidney 7.5 mm free
breathing (39–43 mm in deep breathing); the abdominal wall rises a few millimetres (docs/design.md, "Breathing"). The
signal is a raised cosine, s = 0 at end-expiration and 1 at end-inspiration; inspiration moves organs caudally (−x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

AMPLITUDES_M = {  # peak-to-peak excursion [m] for each mode
    "none": {"liver": 0.0, "kidney": 0.0, "wall": 0.0},
    "normal": {"liver": 0.0124, "kidney": 0.0075, "wall": 0.004},
    "deep": {"liver": 0.040, "kidney": 0.040, "wall": 0.012},
}


@dataclass(frozen=True)
class Breathing:
    """Breathing of one patient: mode ``none`` / ``normal`` / ``deep``, rate [Hz] and phase [rad]."""

    mode: str = "normal"
    rate_hz: float = 0.29
    phase_rad: float = 0.0

    def __post_init__(self):
        if self.mode not in AMPLITUDES_M:
            raise ValueError(f"unknown breathing mode {self.mode!r}; valid: {', '.join(AMPLITUDES_M)}")

    def signal(self, t_s: float) -> float:
        """Breathing state in [0, 1] at time t [s]."""
        return 0.5 - 0.5 * math.cos(2.0 * math.pi * self.rate_hz * t_s + self.phase_rad)

    def displacement_m(self, part: str, t_s: float) -> float:
        """Excursion of ``liver``, ``kidney`` (cranio-caudal, positive = caudal) or ``wall`` (anterior lift) [m]."""
        return AMPLITUDES_M[self.mode][part] * self.signal(t_s)
