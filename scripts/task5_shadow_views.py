"""Still task-5 views of validation subjects, saved for the learned share's shadow check (offline design data).

    python scripts/task5_shadow_views.py --out logs/t5s/views 10:slim 10:normal 160:obese ...

For each (subject, body type): the views the scanner's sweeps see (the atlas window and ``survey_windows``, elevations
±3 cm, 3 mm apart; still, end-expiration, 5 N, exact registration), each with its B-mode frame, the learned
segmentation, the simulator's visible and anatomical kidney masks round the subject's own hilum (truth, for the
diagnosis only), the probe pose and the oracle's verdict; the hilum located from all of them
(``controllers.perception.hilum``). One ``.npz`` per pair; ``scripts/task5_shadow_design.py`` scores them.
Refuses protocol subjects (validation-pool design only).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from controllers.base import local_pose
from controllers.perception.hilum import HilumEstimate
from controllers.perception.segmenter import ImageQuality
from controllers.scanners.survey import survey_windows
from scenarios.protocol.pools import refuse_protocol_subjects
from twin.anatomy.subjects import make_subject
from twin.breathing import Breathing
from twin.probe import DEFAULT_PROBE
from twin.spec import DEFAULT_US_SIZE
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views import atlas_plane
from twin.views.planes import contact_onset, pose_at_force, standard_plane, target_section_mask
from twin.views.quality import plane_quality

TASK = 5
ELEVATIONS_M = np.arange(-0.03, 0.0301, 0.003)


def pair_views(subject_id: int, body: str, iq: ImageQuality) -> dict[str, np.ndarray]:
    """The arrays of one (subject, body type)'s still views (the module docstring)."""
    subject = make_subject(subject_id, body)
    plane = standard_plane(subject, TASK)
    T_atlas = atlas_plane(TASK, body).T_torso_probe
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    est = HilumEstimate(atlas_plane(TASK, body).target_point)
    out: dict[str, list] = {k: [] for k in ("w", "dy", "T", "bmode", "classes", "seen_true", "section_true", "vis",
                                            "ok", "off", "ang")}
    labels = np.array(plane.target_labels)
    for w, window in enumerate([T_atlas, *survey_windows(TASK, T_atlas)]):
        for dy in ELEVATIONS_M:
            T = window @ local_pose(dy=dy)
            T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
            T = pose_at_force(subject, T, 5.0)
            frame = sim.render(T, 5.0)
            classes = iq.segmenter.segment(frame.bmode)
            est.add(classes, T)
            q = plane_quality(frame.labels, subject, TASK, T)
            roi = plane.tolerance.roi_m
            for key, value in (("w", w), ("dy", dy), ("T", T), ("bmode", frame.bmode), ("classes", classes),
                               ("seen_true", target_section_mask(frame.labels, labels, sim.geometry, T,
                                                                 plane.target_point, roi)),
                               ("section_true", target_section_mask(frame.anatomy, labels, sim.geometry, T,
                                                                    plane.target_point, roi)),
                               ("vis", q.visible_frac), ("ok", q.ok), ("off", 1e3 * q.offset_err_m),
                               ("ang", math.degrees(q.angle_err_rad))):
                out[key].append(value)
    hilum = est.point()
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays["hilum"] = np.full(3, np.nan) if hilum is None else hilum
    arrays["T_atlas"] = T_atlas
    return arrays


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pairs", nargs="+", help="SUBJECT:BODY, validation-pool subjects only")
    ap.add_argument("--out", type=Path, required=True, help="folder for one views-SUBJECT-BODY.npz a pair")
    args = ap.parse_args()
    pairs = [(int(a.split(":")[0]), a.split(":")[1]) for a in args.pairs]
    refuse_protocol_subjects([s for s, _ in pairs], "scripts/task5_shadow_views.py")
    args.out.mkdir(parents=True, exist_ok=True)
    iq = ImageQuality()
    for sid, body in pairs:
        path = args.out / f"views-{sid}-{body}.npz"
        if path.exists():
            continue
        np.savez_compressed(path, **pair_views(sid, body, iq))
        print(path, flush=True)


if __name__ == "__main__":
    main()
