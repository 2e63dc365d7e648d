"""What ``hilum=slides``'s check would keep on still-posed, breathing sweeps of training subjects, and whether it helps.

    python scripts/task5_hilum_slides.py 0 1 2 3 4 5 6 7 8 9

For each subject (its own body type; protocol subjects are refused), 5 N, exact registration, normal breathing:
the atlas window and the survey's windows (``controllers.scanners.survey.survey_windows``) swept in elevation over
±3 cm, 2 mm apart at the scanner's 15 mm/s (each frame at its time in the breath), every frame segmented and added
to a ``HilumEstimate``. The plane ``hilum=plane`` settles on is taken as the frame with the best learned score
(``search.learned_score``: the share round the located hilum less its distance / 3 cm) of the window whose best
frame scores best (``survey.better_window``'s order). The check's candidates, that plane and the plane moved
``slides.SLIDE_SHIFTS_M`` along the atlas normal, are each rendered at ``PHASES`` times spread over one breath and
scored as the scanner scores them (the point moved with the plane); ``SlideCheck.choice`` keeps one. A JSON line:
the target's slide from the hilum landmark (``twin.views.planes``), per candidate the scanner's mean score and the
oracle's view over the breath (the share of the breath the criterion accepts, ``acc``; visible share and offset
[mm] at their worst and best), the candidate kept, and the same for the plane through the located hilum itself in
that window (``pinned``: where the plane term is zero). Truth (the oracle terms) is read for the record only.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from controllers.base import local_pose
from controllers.perception.hilum import HilumEstimate, plane_distance
from controllers.perception.segmenter import ImageQuality
from controllers.scanners.search import learned_score
from controllers.scanners.slides import SLIDE_SHIFTS_M, SlideCheck
from controllers.scanners.survey import better_window, survey_windows
from scenarios.protocol.pools import refuse_protocol_subjects
from twin.anatomy.subjects import make_subject
from twin.breathing import Breathing
from twin.probe import DEFAULT_PROBE
from twin.spec import DEFAULT_US_SIZE
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views import atlas_plane
from twin.views.planes import contact_onset, pose_at_force, standard_plane
from twin.views.quality import plane_quality

TASK = 5
ELEVATIONS_M = np.arange(-0.03, 0.0301, 0.002)
FRAME_DT_S = 0.002 / 0.015  # 2 mm at the search's 15 mm/s
PHASES = 12  # frames over one breath per candidate
BREATHING = Breathing("normal")


def _pose(subject, window: np.ndarray, dy: float) -> np.ndarray:
    T = window @ local_pose(dy=dy)
    T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
    return pose_at_force(subject, T, 5.0)


def _settled(subject, sim, iq, atlas) -> tuple[np.ndarray | None, np.ndarray, float]:
    """The sweeps: (located hilum, the window ``plane`` settles in, its elevation [m])."""
    estimate, swept, t = HilumEstimate(atlas.target_point), [], 0.0
    for window in [atlas.T_torso_probe, *survey_windows(TASK, atlas.T_torso_probe)]:
        frames = []
        for dy in ELEVATIONS_M:
            T = _pose(subject, window, dy)
            classes = iq.segmenter.segment(sim.render(T, 5.0, t_s=t).bmode)
            estimate.add(classes, T)
            frames.append((dy, classes, T))
            t += FRAME_DT_S
        swept.append((window, frames))
    point = estimate.point()
    best = None
    for window, frames in swept:
        scored = [(learned_score(iq.share(c, TASK, atlas.T_torso_probe, T, point),
                                 np.nan if point is None else plane_distance(T, point)), dy) for dy, c, T in frames]
        score, dy = max(scored, key=lambda s: (s[0], -abs(s[1])))
        if best is None or better_window(score, best[0]):
            best = (score, window, dy)
    return point, best[1], best[2]


def _candidate(subject, sim, iq, atlas, window, dy, point, shift) -> dict:
    """One candidate over a breath: the scanner's mean score and the oracle's view."""
    n = atlas.T_torso_probe[:3, 1] / np.linalg.norm(atlas.T_torso_probe[:3, 1])
    centre = None if point is None else point + shift * n
    T = _pose(subject, window, dy + shift)
    scores, acc, vis, off = [], [], [], []
    for k in range(PHASES):
        t = k / (PHASES * BREATHING.rate_hz)
        frame = sim.render(T, 5.0, t_s=t)
        classes = iq.segmenter.segment(frame.bmode)
        scores.append(learned_score(iq.share(classes, TASK, atlas.T_torso_probe, T, centre),
                                    np.nan if centre is None else plane_distance(T, centre)))
        q = plane_quality(frame.labels, subject, TASK, T, t, BREATHING)
        acc.append(q.ok)
        vis.append(q.visible_frac)
        off.append(1e3 * q.offset_err_m)
    return {"shift_mm": round(1e3 * shift), "score": round(float(np.mean(scores)), 3),
            "acc": round(float(np.mean(acc)), 2), "vis": [round(min(vis), 2), round(max(vis), 2)],
            "off_mm": [round(min(off), 1), round(max(off), 1)]}


def check(subject_id: int, iq: ImageQuality) -> dict:
    """The still-posed check of one subject."""
    t0 = time.process_time()
    subject = make_subject(subject_id)
    atlas = atlas_plane(TASK, subject.body_type)
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, BREATHING)
    point, window, dy = _settled(subject, sim, iq, atlas)
    rows = [_candidate(subject, sim, iq, atlas, window, dy, point, s) for s in SLIDE_SHIFTS_M]
    pinned = None  # the plane through the located hilum itself (the plane term's zero) in the same window
    if point is not None:
        dy_hilum = float(window[:3, 1] @ (point - window[:3, 3])) / float(np.linalg.norm(window[:3, 1]))
        pinned = {"dy_mm": round(1e3 * dy_hilum, 1),
                  **_candidate(subject, sim, iq, atlas, window, dy_hilum, point, 0.0)}
    kept = SlideCheck(np.zeros(5), 0.0, shifts_m=[], means=[(r["shift_mm"], r["score"]) for r in rows]).choice()[0]
    marks = subject.anatomy.landmarks
    slide = float(marks["left_kidney_axis"] @ (standard_plane(subject, TASK).target_point - marks["left_hilum"]))
    return {"s": subject_id, "body": subject.body_type, "target_slide_mm": round(1e3 * slide),
            "located": point is not None, "settled_dy_mm": round(1e3 * dy, 1), "candidates": rows,
            "kept_mm": kept, "pinned": pinned, "cpu_s": round(time.process_time() - t0, 1)}


def main(argv: list[str]) -> None:
    subjects = [int(a) for a in argv]
    refuse_protocol_subjects(subjects, "scripts/task5_hilum_slides.py")
    iq = ImageQuality()
    for s in subjects:
        print(json.dumps(check(s, iq)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
