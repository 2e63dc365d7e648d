"""``hilum=slides``: the learned task-5 scanner's last look before it holds, a breath at its plane and 6 mm either side.

Task 5's target is the hilum slid 0 or ±6 mm along the kidney's axis, to whichever the twin's window shows best
(``twin.views.planes``); the learned scanner locates the hilum itself (within ~1 mm, still) but not the slide, so the
plane term (``hilum=plane``) holds the plane up to ~6 mm off the target and the breath (±3.75 mm) takes the view past
the 8 mm tolerance, and the share under 0.6, for part of each cycle. A sonographer who sees a view that will not stay
good moves the probe a little either way along the kidney and keeps the one that looks best through a whole breath.
When the compass search settles, this check does that once: it measures the learned score (the share round the located
hilum, less the plane term, both moved with the candidate) at the search's plane and at ``SLIDE_SHIFTS_M`` along the
plane's normal (the atlas's, about the kidney's axis), each averaged over ``BREATH_STEPS`` frames (a breath at the
nominal rate, so the breath's swing averages out), and dwells on the best, which must beat the search's own plane by
``SLIDE_GAIN`` (a wrong side puts the plane 12 mm off the target: never acceptable). Only the segmentation and the
estimated probe pose are read. An experiment (docs/control.md, "Task 5 with learned perception").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SLIDE_SHIFTS_M = (0.0, -0.006, 0.006)  # the search's plane first (no move), then the twin's slides either side
BREATH_STEPS = 52  # one breath at the nominal 0.29 Hz in 15 Hz frames (twin.breathing; the scanner knows no rate)
SLIDE_GAIN = 0.05  # a shifted plane replaces the search's only when this much better (survey.MIN_GAIN)
MOVE_STEPS = 45  # a candidate not reached in 3 s (an arm limit) is measured where the probe got to


@dataclass
class SlideCheck:
    """The check's progress: the search's parameters, the candidates left and each one's mean score.

    Attributes:
        p0: the compass search's accepted parameters (sy, fan, yaw, sx, rock).
        base_shift_m: the plane-term point's shift along the normal when the check began [m].
        shifts_m: the candidate shifts not yet measured [m] (the current one first).
        means: (shift [m], mean score) of each candidate measured.
    """

    p0: np.ndarray
    base_shift_m: float
    shifts_m: list = field(default_factory=lambda: list(SLIDE_SHIFTS_M))
    means: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    steps: int = 0  # steps spent on the current candidate (moving, settling, measuring)
    wait: int = 0  # steps at the candidate

    def candidate(self, sy_limit_m: float, shift_m: float | None = None) -> np.ndarray:
        """The search parameters of a candidate (default the current one): the search's plane moved by its shift
        in elevation, within the search's bound ``sy_limit_m``."""
        p = np.array(self.p0, float)
        shift_m = self.shifts_m[0] if shift_m is None else shift_m
        p[0] = float(np.clip(p[0] + shift_m, -sy_limit_m, sy_limit_m))
        return p

    def record(self, score: float, arrived: bool, settle_steps: int) -> bool:
        """Count one frame of the current candidate (``arrived``: the probe is there); returns whether the check
        has measured every candidate."""
        self.steps += 1
        if arrived or self.steps > MOVE_STEPS:
            self.wait += 1
            if self.wait > settle_steps:
                self.samples.append(float(score))
        if len(self.samples) >= BREATH_STEPS:
            self.means.append((self.shifts_m.pop(0), float(np.mean(self.samples))))
            self.samples, self.steps, self.wait = [], 0, 0
        return not self.shifts_m

    def choice(self) -> tuple[float, float]:
        """(shift [m], mean score) kept: the best shifted plane where it beats the search's by ``SLIDE_GAIN``, else
        the search's own."""
        own = self.means[0]
        best = max(self.means[1:], key=lambda m: m[1], default=own)
        return best if best[1] > own[1] + SLIDE_GAIN else own
