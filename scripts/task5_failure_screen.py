"""Screen (subject, body type) pairs for the learned scanners' task-5 failure type: the survey stops at a part-shadowed
atlas window that the learned share over-counts (fresh or validation subjects only; issue 31).

    PYTHONPATH=. python scripts/task5_failure_screen.py 549-648 --out logs/ft5/screen.jsonl

For each pair, the atlas window's elevation sweep as the learned scanner's survey sees it (±3 cm, 3 mm apart: one view
a ``sweeps.SWEEP_BIN_M`` bin; still, end-expiration, 5 N, exact registration): per view the oracle's visible share,
verdict, offset and angle (truth), the learned atlas share (``segmenter.ImageQuality.share``) and score
(``hilum_modes.learned_score``, the default ``plane`` term) round the hilum located from these frames alone (as the
scanner has it when it decides whether the survey stops), and the own share (``own_section.own_share``). A line per
pair (resumable: pairs already in ``--out`` are skipped) with the views and the pair's summary (``summary``):

* ``stops``: the atlas window ends the survey (its best view scores ``survey.LEARNED_GOOD_WINDOW`` and the hilum is
  located), ``start_ok``: the view the search would start from is acceptable, ``window_ok``: any view of the window is;
* ``over``: views near the plane (offset <= 8 mm, angle <= 10°; the sweep's and the start view's compass neighbours,
  one ``search.INITIAL_STEP`` either way in fan, yaw, slide and rock, within ``survey.SURVEY_LIMITS``) the learned share puts at >= 0.9 while the oracle
  sees < 0.6 (the over-count), ``plateau_bad``: sweep views scoring within 0.05 of the window's best that are not
  acceptable, ``climbs_bad``: neighbours that score more than the compass search's 0.01 above the start view and are
  not acceptable (where the search's first moves go wrong), ``climbs_shadowed`` those of them under 0.6 visible;
* ``own_stop``: the own share of the start view reaches ``survey.GOOD_WINDOW`` (``share=own_stop`` would stop too).

The failure type of the paper protocol's learned task-5 failures is ``stops`` with ``over`` > 0 (a plateau of
over-counted views the search can settle on). Refuses protocol subjects.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

TASK = 5
ELEVATIONS_M = np.arange(-0.03, 0.0301, 0.003)
NEAR_OFFSET_MM, NEAR_ANGLE_DEG = 8.0, 10.0  # the criterion's plane tolerances (twin.tasks)
OVER_SHARE, SHADOWED_VIS, PLATEAU = 0.9, 0.6, 0.05


def parse_ids(text: str) -> list[int]:
    """``649-698`` or ``649,651,660-670`` as a sorted list of ids (``forceu atlas --subjects``'s reading)."""
    from scenarios.protocol.collection import parse_index_list

    return parse_index_list(text, what="subject")


def _renderer(subject_id: int, body: str, iq):
    """(a function of search parameters (dy, fan, yaw, dx, rock) about the atlas plane -> (pose, classes, quality,
    frame), the atlas plane, the subject)."""
    from twin.anatomy.subjects import make_subject
    from twin.views import atlas_plane

    return renderer_of(make_subject(subject_id, body), atlas_plane(TASK, body).T_torso_probe, iq)


def renderer_of(subject, T_atlas: np.ndarray, iq):
    """``_renderer`` of a subject and an atlas plane (the atlas subject's own: its locator's calibration)."""
    from controllers.base import local_pose
    from twin.breathing import Breathing
    from twin.probe import DEFAULT_PROBE
    from twin.spec import DEFAULT_US_SIZE
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views.planes import contact_onset, pose_at_force
    from twin.views.quality import plane_quality

    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))

    def render(p) -> tuple:
        T = T_atlas @ local_pose(dy=p[0], fan=p[1], yaw=p[2], dx=p[3], rock=p[4])
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        T = pose_at_force(subject, T, 5.0)
        frame = sim.render(T, 5.0)
        return T, iq.segmenter.segment(frame.bmode), plane_quality(frame.labels, subject, TASK, T), frame
    return render, T_atlas, subject


def _view(p, T, classes, q, iq, T_atlas, hilum) -> dict:
    from controllers.perception.hilum import plane_distance
    from controllers.perception.own_section import own_share
    from controllers.scanners.hilum_modes import learned_score

    share = float(iq.share(classes, TASK, T_atlas, T, hilum))
    distance = math.nan if hilum is None else plane_distance(T, hilum)
    return {"p": [round(float(x), 4) for x in p], "dy_mm": round(1e3 * float(p[0]), 1),
            "vis": round(float(q.visible_frac), 3), "ok": bool(q.ok), "off_mm": round(1e3 * float(q.offset_err_m), 1),
            "ang_deg": round(math.degrees(float(q.angle_err_rad)), 1), "share": round(share, 3),
            "score": round(float(learned_score(share, distance)), 3),
            "own": round(float(own_share(classes, TASK, T_atlas, T, hilum)), 3)}


def pair_views(subject_id: int, body: str, iq) -> tuple[list[dict], list[dict], bool]:
    """(the atlas window's sweep views, the start view's compass neighbours, whether the sweep's frames located the
    hilum), a dict a view: the module docstring."""
    from controllers.perception.hilum import HilumEstimate
    from controllers.scanners.search import INITIAL_STEP
    from controllers.scanners.survey import SURVEY_LIMITS
    from twin.views import atlas_plane

    render, T_atlas, _ = _renderer(subject_id, body, iq)
    est = HilumEstimate(atlas_plane(TASK, body).target_point)
    frames = []
    for dy in ELEVATIONS_M:
        p = np.array([dy, 0.0, 0.0, 0.0, 0.0])
        T, classes, q, _ = render(p)
        est.add(classes, T)
        frames.append((p, T, classes, q))
    hilum = est.point()
    views = [_view(*f, iq, T_atlas, hilum) for f in frames]
    start = max(views, key=lambda v: (v["score"], -abs(v["dy_mm"])))
    neighbours = []
    for axis in range(1, 5):  # the compass search's first steps from the start view (fan, yaw, dx, rock)
        for sign in (1.0, -1.0):
            p = np.array(start["p"], float)
            p[axis] = np.clip(p[axis] + sign * INITIAL_STEP[axis], -SURVEY_LIMITS[axis], SURVEY_LIMITS[axis])
            neighbours.append(_view(p, *render(p)[:3], iq, T_atlas, hilum))
    return views, neighbours, hilum is not None


def summary(views: list[dict], neighbours: list[dict], located: bool) -> dict:
    """The pair's screen figures (the module docstring)."""
    from controllers.scanners.survey import GOOD_WINDOW, LEARNED_GOOD_WINDOW

    best = max(views, key=lambda v: (v["score"], -abs(v["dy_mm"])))  # ties: nearest the atlas, as the sweep's bins
    near = [v for v in views + neighbours if v["off_mm"] <= NEAR_OFFSET_MM and v["ang_deg"] <= NEAR_ANGLE_DEG]
    return {"stops": bool(best["score"] >= LEARNED_GOOD_WINDOW and located), "best_score": best["score"],
            "start_dy_mm": best["dy_mm"], "start_vis": best["vis"], "start_ok": best["ok"],
            "window_ok": any(v["ok"] for v in views), "window_best_vis": max(v["vis"] for v in views),
            "over": sum(v["share"] >= OVER_SHARE and v["vis"] < SHADOWED_VIS for v in near),
            "climbs_bad": sum(v["score"] > best["score"] + 0.01 and not v["ok"] for v in neighbours),
            "climbs_shadowed": sum(v["score"] > best["score"] + 0.01 and v["vis"] < SHADOWED_VIS for v in neighbours),
            "plateau_bad": sum(v["score"] >= best["score"] - PLATEAU and not v["ok"] for v in views),
            "own_stop": bool(best["own"] >= GOOD_WINDOW), "located": located}


def main() -> None:
    from controllers.perception.segmenter import ImageQuality
    from scenarios.protocol.pools import refuse_protocol_subjects
    from twin.io import read_json_lines

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("subjects", help="ids, e.g. 549-648 (fresh or validation subjects)")
    ap.add_argument("--bodies", default="slim,normal,obese")
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, one a pair (resumed)")
    args = ap.parse_args()
    ids = parse_ids(args.subjects)
    refuse_protocol_subjects(ids, "scripts/task5_failure_screen.py")
    done = {(r["subject"], r["body"]) for r in read_json_lines(args.out)} if args.out.exists() else set()
    iq = ImageQuality()
    with args.out.open("a") as f:
        for sid in ids:
            for body in args.bodies.split(","):
                if (sid, body) in done:
                    continue
                cpu = time.process_time()
                views, neighbours, located = pair_views(sid, body, iq)
                line = {"subject": sid, "body": body, "summary": summary(views, neighbours, located), "views": views,
                        "neighbours": neighbours,
                        "cpu_s": round(time.process_time() - cpu, 2)}
                f.write(json.dumps(line) + "\n")
                f.flush()


if __name__ == "__main__":
    main()
