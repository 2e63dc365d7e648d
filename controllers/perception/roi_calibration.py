"""The learned task-5 share's ROI centre calibrated on the atlas: where the hilum locator lands against the atlas's own
target point (``roi=calibrated``, the learned default; issue 31, docs/control.md "Task 5 with learned perception").

The learned scanner counts the segmented kidney within the task's 3 cm ROI round the hilum it located (where the
segmented vessels leave the kidney's contour, ``controllers.perception.hilum``) and divides by the atlas's section
counted round the atlas's **target point**. The locator does not land on the target point: on the atlases' own still
sweeps it lands 6.9-9.9 mm from it, and the ball round the located point holds 1.13-1.23 times the section the ball
round the target holds. On a part-shadowed section it holds more (1.5-1.9 times the visible kidney round the target on
fresh subjects' over-counted views, ``scripts/task5_overcount_cause.py``), so the share reads 0.9-1.0 where the oracle
sees 0.4-0.6. ``atlas_offset`` is the atlas's target point less the point the same locator finds on the atlas
subject's own sweep (the atlas plane, ±3 cm in elevation, 3 mm apart, still, 5 N): the scanner adds it to the hilum it
locates to centre the share's ROI where the atlas's section was counted. The atlas is the population-mean subject
the scanner is given; nothing of the scanned subject's truth is read.
"""

from __future__ import annotations

import numpy as np

SWEEP_M = np.arange(-0.03, 0.0301, 0.003)  # the atlas subject's sweep (the survey's: sweeps.SURVEY_SWEEP_M, 3 mm bins)
_OFFSETS: dict = {}


def atlas_offset(task_id: int, T_atlas: np.ndarray, segmenter) -> np.ndarray:
    """The atlas's target point less the hilum located on its own sweep (torso frame, m); zeros where the locator
    finds none there. Computed once per (task, atlas plane) and cached: 21 rendered, segmented frames."""
    from controllers.perception.segmenter import atlas_for

    key = (int(task_id), np.round(np.asarray(T_atlas, float), 6).tobytes())
    if key not in _OFFSETS:
        plane, subject = atlas_for(int(task_id), T_atlas)
        located = _located_on_atlas(plane, subject, segmenter)
        _OFFSETS[key] = np.zeros(3) if located is None else np.asarray(plane.target_point, float) - located
    return _OFFSETS[key]


def _located_on_atlas(plane, subject, segmenter) -> np.ndarray | None:
    """The hilum the locator finds on the atlas subject's still sweep of its own plane (None: too few pixels)."""
    from controllers.base import local_pose
    from controllers.perception.hilum import HilumEstimate
    from twin.breathing import Breathing
    from twin.probe import DEFAULT_PROBE
    from twin.spec import DEFAULT_US_SIZE
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views.planes import WINDOW_FORCE_N, contact_onset, pose_at_force

    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    estimate = HilumEstimate(plane.target_point)
    for dy in SWEEP_M:
        T = np.asarray(plane.T_torso_probe, float) @ local_pose(dy=float(dy))
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        T = pose_at_force(subject, T, WINDOW_FORCE_N)
        estimate.add(segmenter.segment(sim.render(T, WINDOW_FORCE_N).bmode), T)
    return estimate.point()
