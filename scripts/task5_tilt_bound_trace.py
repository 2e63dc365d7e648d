"""Diagnostic (issue 31, ``tilt=bound`` and ``turn``): what the learned scanner estimated at the survey's end in named
episodes of a protocol, against the truth: each window swept with its tilt estimate about its own array and the true
one, the chosen window's (fan, yaw) estimate and truth, and the bounds set (truth read for the diagnosis only).

    PYTHONPATH=.:scripts python scripts/task5_tilt_bound_trace.py --protocol scripts/task5_tilt_validation.json \
        --policies "hybrid?perception=learned&tilt=bound" --ids t5-normal-000 --out logs/a31t/trace

The episodes run as ``scripts/protocol_subset.py`` runs them (its records land in ``--out``); a JSON line per survey end
is printed (``TRACE {...}``).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np


def true_tilts(subject_id: int, body: str, T_true: np.ndarray) -> tuple[float, float]:
    """(fan, yaw) [deg] of a window (true torso frame) off the subject's kidney axis (scripts/task5_tilt_frames.py's
    convention)."""
    from twin.anatomy.subjects import make_subject

    e = make_subject(subject_id, body).anatomy.landmarks["left_kidney_axis"]
    x, n, z = T_true[:3, 0], T_true[:3, 1], T_true[:3, 2]
    e = e if e @ n > 0 else -e
    return (round(math.degrees(math.atan2(float(z @ (n - e)), float(n @ e))), 2),
            round(math.degrees(math.atan2(float(-x @ (n - e)), float(n @ e))), 2))


def main() -> int:
    import protocol_subset
    from controllers.scanners import sweeps
    from controllers.scanners.survey import SURVEY_SWEEP_M
    from controllers.scanners.tilt import plane_tilt, window_tilts

    plan_of: dict = {}
    original = sweeps.SweepSurvey._bound_tilt

    def traced(self, offset: float) -> float:
        base = self.base
        out = original(self, offset)
        task_id, T_atlas = self._task_atlas
        E = self._registration_error if self._registration_error is not None else np.eye(4)
        subject, body = plan_of["current"]
        tilts = window_tilts(task_id, T_atlas, self.swept, self.sweep_m, SURVEY_SWEEP_M,
                             self._image_quality.segmenter)
        chosen = T_atlas if base is None else base
        fan, yaw = plane_tilt(chosen, tilts)
        line = {"subject": subject, "body": body, "windows_swept": len(self.swept),
                "chosen": next(i for i, s in enumerate(self.swept) if s[0] is base), "turned": self.base is not base,
                "window_estimates_deg": [round(math.degrees(f), 2) for _, f in tilts],
                "window_truths": [true_tilts(subject, body, E @ (T_atlas if s[0] is None else s[0]))
                                  for s in self.swept],
                "fan_deg": round(math.degrees(fan), 2), "yaw_deg": round(math.degrees(yaw), 2),
                "chosen_truth": true_tilts(subject, body, E @ chosen),
                "low_deg": np.round(np.degrees(self.tilt_bound[0][1:3]), 2).tolist(),
                "high_deg": np.round(np.degrees(self.tilt_bound[1][1:3]), 2).tolist()}
        if self.base is not base:
            line["turned_truth"] = true_tilts(subject, body, E @ self.base)
        print("TRACE " + json.dumps(line), flush=True)
        return out

    sweeps.SweepSurvey._bound_tilt = traced
    from scenarios.sweep import engine

    run = engine.execute

    def execute(job, fn):
        plan_of["current"] = (int(job.plan.subject), str(job.plan.body_type))
        return run(job, fn)

    engine.execute = execute  # scenarios.sweep.lockstep imports it at each call
    return protocol_subset.main(sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())
