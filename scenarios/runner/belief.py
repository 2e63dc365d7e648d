"""What a policy believed about its view, per 15 Hz step, beside what the oracle judged.

A policy may say what it believes about the frame it was last called on: a method ``view_belief()`` returning a
dict of floats, or None (the learned-perception scanners: their own score of the view, its terms and their search
phase, ``controllers.scanners.search.PlaneSearchScanner.view_belief``). ``BeliefLog`` asks after every call and
files the answer under the step whose observation the call read; a step the policy was not called on (the last,
or between re-plans of a policy that keeps a chunk) and a key missing from an answer are NaN. The series gains
the keys only where the policy answered at least once, so every other episode's series is what it was. Reading
the belief changes nothing the policy does.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class BeliefLog:
    """The ``view_belief()`` answers of one episode's policy, one row per 15 Hz step (a runner subscriber).

    Args:
        policy: the episode's policy; one without ``view_belief`` leaves the series as it was.
    """

    def __init__(self, policy: Any):
        self._ask = getattr(policy, "view_belief", None)
        self.rows: list[dict[str, float]] = []

    def on_step(self, step: Any) -> None:
        self.rows.append({})

    def on_chunk(self, latency_s: float, accepted: bool) -> None:
        if self._ask is None or not self.rows:
            return
        answer = self._ask()
        if answer:
            self.rows[-1] = {str(k): float(v) for k, v in answer.items()}

    def series(self) -> dict[str, np.ndarray]:
        """{key: per-step float array} of every key answered in the episode (NaN where not answered)."""
        keys = sorted({k for row in self.rows for k in row})
        return {k: np.array([row.get(k, math.nan) for row in self.rows], dtype=float) for k in keys}
