"""Candidate learned task-5 scores on still views of validation subjects: does each peak on an acceptable view?

    python scripts/task5_score_design.py 10:slim 11:normal 12:obese

For each subject: the views the scanner's sweeps see (the atlas window and ``survey_windows``, elevations ±3 cm,
3 mm apart; still, end-expiration, 5 N, exact registration), the hilum located from all of them
(``controllers.perception.hilum``), and for each candidate score the view it ranks first (ties: the nearest the
atlas window's centre) with the oracle's verdict there (``ok``, visible share, offset [mm], angle [deg]):

* ``atlas``: the shipped learned share (3 cm ROI round the atlas hilum, of the atlas's section, capped at 1);
* ``located``: the same ROI round the located hilum (``&hilum=located``);
* ``plane``: ``located`` minus the located hilum's distance from the imaging plane / 3 cm (``&score=plane``);
* ``band``: ``plane`` with the distance counted only beyond ``search.HILUM_BAND_M`` (``&hilum=band``);
* ``oracle``: the oracle's visible share (what ``hybrid`` maximises), for reference.

Refuses protocol subjects (validation-pool design only).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from controllers.base import local_pose
from controllers.perception.hilum import HilumEstimate, plane_distance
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
from twin.views.planes import contact_onset, pose_at_force
from twin.views.quality import plane_quality

TASK = 5
ELEVATIONS_M = np.arange(-0.03, 0.0301, 0.003)
SCORES = ("atlas", "located", "plane", "band", "oracle")


def views(subject_id: int, body: str, iq: ImageQuality) -> tuple[list[dict], np.ndarray | None]:
    """Every still view of the sweeps, with its scores; and the located hilum."""
    subject = make_subject(subject_id, body)
    T_atlas = atlas_plane(TASK, body).T_torso_probe
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    est = HilumEstimate(atlas_plane(TASK, body).target_point)
    rows = []
    for w, window in enumerate([T_atlas, *survey_windows(TASK, T_atlas)]):
        for dy in ELEVATIONS_M:
            T = window @ local_pose(dy=dy)
            T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
            T = pose_at_force(subject, T, 5.0)
            frame = sim.render(T, 5.0)
            classes = iq.segmenter.segment(frame.bmode)
            est.add(classes, T)
            q = plane_quality(frame.labels, subject, TASK, T)
            rows.append(dict(w=w, dy=float(dy), T=T, classes=classes, ok=q.ok, vis=q.visible_frac,
                             off=1e3 * q.offset_err_m, ang=float(np.degrees(q.angle_err_rad))))
    hilum = est.point()
    for r in rows:
        r["atlas"] = iq.share(r["classes"], TASK, T_atlas, r["T"])
        r["located"] = iq.share(r["classes"], TASK, T_atlas, r["T"], hilum) if hilum is not None else r["atlas"]
        distance = plane_distance(r["T"], hilum) if hilum is not None else math.nan
        r["plane"] = learned_score(r["located"], distance, "plane")
        r["band"] = learned_score(r["located"], distance, "band")
        r["oracle"] = r["vis"]
    return rows, hilum


def main(argv: list[str]) -> None:
    pairs = [(int(a.split(":")[0]), a.split(":")[1]) for a in argv]
    refuse_protocol_subjects([s for s, _ in pairs], "scripts/task5_score_design.py")
    iq = ImageQuality()
    tally = {s: 0 for s in SCORES}
    for sid, body in pairs:
        rows, hilum = views(sid, body, iq)
        line = {"s": sid, "body": body, "any_ok": any(r["ok"] for r in rows)}
        for s in SCORES:
            best = max(rows, key=lambda r: (round(r[s], 6), -r["w"], -abs(r["dy"])))
            tally[s] += best["ok"]
            line[s] = dict(ok=best["ok"], w=best["w"], dy=round(1e3 * best["dy"]), score=round(best[s], 2),
                           vis=round(best["vis"], 2), off=round(best["off"], 1), ang=round(best["ang"], 1))
        print(json.dumps(line), flush=True)
    print(json.dumps({"subjects": len(pairs), "first-ranked view acceptable": tally}))


if __name__ == "__main__":
    main(sys.argv[1:])
