"""Where the learned task-5 scanner's hilum locator lands against the subject's own hilum, on still sweeps.

    python scripts/task5_hilum_band.py 0 1 2 3 4 5 6 7 8 9

For each subject (its own body type; protocol subjects are refused): the atlas window and the survey's windows
(``controllers.scanners.survey.survey_windows``) swept in elevation over ±3 cm, 2 mm apart, still (end-expiration,
no breathing), 5 N, exact registration; every frame segmented and added to a ``HilumEstimate`` as the scanner's
sweeps do. A JSON line: the located hilum's distance from the subject's hilum (the standard plane's target) and its
signed part along the atlas plane's normal [mm], the hilum pixels counted, and per frame that counted any: (window,
the frame's signed elevation from the subject's hilum [mm], pixels). Also, along the normal [mm]: the located hilum
from the anatomy's hilum landmark (``err_landmark_normal_mm``; the target is that landmark slid 0 or ±6 mm along the
kidney's axis, ``target_slide_mm``), and the point ``hilum=side`` scores best over these frames (the better of
``hilum.side_points`` by its best frame's score, as the survey's best bin would pick it) from the target
(``err_side_normal_mm``).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from controllers.base import local_pose
from controllers.perception.hilum import HilumEstimate, plane_distance, side_points
from controllers.perception.segmenter import ImageQuality
from controllers.scanners.search import learned_score
from controllers.scanners.survey import survey_windows
from scenarios.protocol.pools import refuse_protocol_subjects
from twin.anatomy.subjects import make_subject
from twin.breathing import Breathing
from twin.probe import DEFAULT_PROBE
from twin.spec import DEFAULT_US_SIZE
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views import atlas_plane
from twin.views.planes import contact_onset, pose_at_force, standard_plane

TASK = 5
ELEVATIONS_M = np.arange(-0.03, 0.0301, 0.002)


def locate(subject_id: int, iq: ImageQuality) -> dict:
    """The still sweeps of one subject and where their hilum pixels place the hilum."""
    t0 = time.process_time()
    subject = make_subject(subject_id)
    atlas = atlas_plane(TASK, subject.body_type)
    truth = standard_plane(subject, TASK).target_point
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    estimate = HilumEstimate(atlas.target_point)
    frames, seen = [], []
    for w, window in enumerate([atlas.T_torso_probe, *survey_windows(TASK, atlas.T_torso_probe)]):
        for dy in ELEVATIONS_M:
            T = window @ local_pose(dy=dy)
            T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
            T = pose_at_force(subject, T, 5.0)
            classes = iq.segmenter.segment(sim.render(T, 5.0).bmode)
            seen.append((classes, T))
            counted = estimate.add(classes, T)
            if counted:
                frames.append((w, round(1e3 * float(T[:3, 1] @ (T[:3, 3] - truth)), 1), counted))
    point = estimate.point()
    normal = atlas.T_torso_probe[:3, 1]
    landmark = subject.anatomy.landmarks["left_hilum"]
    along = subject.anatomy.landmarks["left_kidney_axis"]
    side = None if point is None else _side_point(point, atlas.T_torso_probe, seen, iq)

    def mm(v):
        return None if v is None else round(1e3 * float(v), 1)

    return {"s": subject_id, "body": subject.body_type, "n": estimate.n_points,
            "err_mm": None if point is None else mm(np.linalg.norm(point - truth)),
            "err_normal_mm": None if point is None else mm(normal @ (point - truth)),
            "err_landmark_normal_mm": None if point is None else mm(normal @ (point - landmark)),
            "target_slide_mm": mm(along @ (truth - landmark)),
            "err_side_normal_mm": None if side is None else mm(normal @ (side - truth)),
            "cpu_s": round(time.process_time() - t0, 1), "frames": frames}


def _side_point(point: np.ndarray, T_atlas: np.ndarray, seen: list, iq: ImageQuality) -> np.ndarray:
    """Of ``hilum.side_points`` round the located hilum, the one whose best frame scores higher (the learned share
    round it less its distance from the frame's plane / ``PLANE_SCALE_M`` (``search.learned_score``), as
    ``hilum=side`` scores a frame)."""
    def best(p):
        return max(learned_score(iq.share(c, TASK, T_atlas, T, p), plane_distance(T, p)) for c, T in seen)

    return max(side_points(point, T_atlas[:3, 1]), key=best)


def main(argv: list[str]) -> None:
    subjects = [int(a) for a in argv]
    refuse_protocol_subjects(subjects, "scripts/task5_hilum_band.py")
    iq = ImageQuality()
    for s in subjects:
        print(json.dumps(locate(s, iq)), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
