"""Size the learned task-5 share of the subject's own section on the saved still views (validation pool only).

    PYTHONPATH=. python scripts/task5_own_section_design.py logs/t5s/views/*.npz

The views are ``scripts/task5_shadow_views.py``'s (the atlas window and the survey's ±40° windows, elevations ±3 cm
3 mm apart, still, end-expiration, 5 N, exact registration). Per pair: the subject's own expected section over the
atlas's in pixels, in area, and the atlas/subject radius of the section (truth: why the atlas share over-counts).
Per view: the oracle's visible share (``vis``), the atlas share (``segmenter.ImageQuality.share``, round the located
hilum), the own share (``controllers.perception.own_section.own_share``) at several ``scale``s and, as the ceiling, the
segmented section over the subject's true expected section. Printed: on the views near the plane (offset <= 8 mm,
angle <= 10°) how many each share puts >= 0.6 with the oracle < 0.6 (over) and the reverse (under), the mean error;
then the survey's stop as the scanner decides it (``survey_stop``: the atlas window ends the survey where its best
view, scored less the located hilum's distance / 3 cm, reaches the level, else the best-scored window is taken; is
the best-scored view of the window the search starts in acceptable?), the stop with the hilum located from the atlas
window's frames alone, as the scanner has it then. Refuses protocol subjects.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from controllers.perception.hilum import HilumEstimate, plane_distance
from controllers.perception.own_section import own_share, section_area_m2
from controllers.perception.segmenter import ImageQuality, atlas_for
from controllers.scanners.hilum_modes import learned_score
from scenarios.protocol.pools import refuse_protocol_subjects
from twin.anatomy.subjects import make_subject
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.views.planes import target_section_mask
from twin.views.quality import expected_section_px

TASK = 5
KIDNEY = np.array([3, 4])
SCALES = (1.0, 1.1, 1.2, 1.3)
GEOMETRY = ImageGeometry(DEFAULT_PROBE, (128, 128))


def _radius(mask: np.ndarray) -> float:
    rows, _ = np.nonzero(mask)
    return float(np.mean(DEFAULT_PROBE.radius_m + GEOMETRY.depths[rows])) if rows.size else math.nan


def pair_rows(path: str, iq: ImageQuality) -> tuple[dict, list[dict]]:
    """(the pair's section ratios, one dict a view) of one ``views-SUBJECT-BODY.npz``."""
    d = np.load(path)
    sid, body = Path(path).stem[6:].split("-")
    subject = make_subject(int(sid), body)
    plane, atlas_subject = atlas_for(TASK, d["T_atlas"])
    own_px = expected_section_px(subject, TASK, (128, 128))
    atlas_px = expected_section_px(atlas_subject, TASK, (128, 128))
    hilum = None if np.isnan(d["hilum"]).any() else d["hilum"]
    centre = plane.target_point if hilum is None else hilum
    first = HilumEstimate(plane.target_point)  # located from the atlas window's frames alone: the survey's stop
    for i in np.nonzero(d["w"] == 0)[0]:
        first.add(d["classes"][i], d["T"][i])
    hilum0 = first.point()
    rows = []
    for i in range(len(d["vis"])):
        classes, T = d["classes"][i], d["T"][i]
        seg = target_section_mask(classes, KIDNEY, GEOMETRY, T, centre, plane.tolerance.roi_m)
        row = {"w": int(d["w"][i]), "dy": float(d["dy"][i]), "vis": float(d["vis"][i]), "ok": bool(d["ok"][i]),
               "off": float(d["off"][i]), "ang": float(d["ang"][i]),
               "distance": math.nan if hilum is None else plane_distance(T, hilum),
               "atlas": float(iq.share(classes, TASK, d["T_atlas"], T, hilum)),
               "true_own": min(1.0, np.count_nonzero(seg) / own_px)}
        for scale in SCALES:
            row[f"own{scale}"] = own_share(classes, TASK, d["T_atlas"], T, hilum, scale)
        if row["w"] == 0:  # as the scanner scores them when it decides whether the survey stops
            row["located_w0"] = hilum0 is not None  # the survey ends only once the hilum is located (search.py)
            row["distance_w0"] = math.nan if hilum0 is None else plane_distance(T, hilum0)
            row["atlas_w0"] = float(iq.share(classes, TASK, d["T_atlas"], T, hilum0))
            row["true_own_w0"] = row["true_own"]
            for scale in SCALES:
                row[f"own{scale}_w0"] = own_share(classes, TASK, d["T_atlas"], T, hilum0, scale)
        rows.append(row)
    info = {"pair": f"{sid}-{body}", "px_ratio": own_px / atlas_px, "section": _section_ratios(subject, atlas_subject)}
    return info, rows


def _section_ratios(subject, atlas_subject) -> dict:
    """The subject's expected section / the atlas's: in area, and the atlas/subject mean radius (truth)."""
    from twin.breathing import Breathing
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views.planes import WINDOW_FORCE_N, pose_at_force, standard_plane

    out = []
    for s in (subject, atlas_subject):
        plane = standard_plane(s, TASK)
        sim = UltrasoundSimulator(s, DEFAULT_PROBE, (128, 128), Breathing("none"))
        T = pose_at_force(s, plane.T_torso_probe, WINDOW_FORCE_N)
        mask = target_section_mask(sim.render(T, WINDOW_FORCE_N).anatomy, np.array(plane.target_labels), sim.geometry,
                                   T, plane.target_point, plane.tolerance.roi_m)
        out.append((section_area_m2(mask, sim.geometry), _radius(mask)))
    return {"area": out[0][0] / out[1][0], "radius_atlas_over_own": out[1][1] / out[0][1]}


def calibration(rows: list[dict], key: str) -> dict:
    """Near-plane views: the share >= 0.6 with the oracle < 0.6 (over), the reverse (under), the mean |error|."""
    near = [r for r in rows if r["off"] <= 8.0 and r["ang"] <= 10.0]
    return {"near": len(near), "over": int(sum(r[key] >= 0.6 > r["vis"] for r in near)),
            "under": int(sum(r[key] < 0.6 <= r["vis"] for r in near)),
            "mae": round(float(np.mean([abs(r[key] - r["vis"]) for r in near])), 3)}


def survey_stop(pairs: dict[str, list[dict]], key: str, level: float) -> tuple[int, int, list[str]]:
    """(pairs whose search window's best-scored view is acceptable, pairs that survey, the pairs where it is not); the
    stop after the atlas window is decided with the hilum located from its frames alone, the choice among the windows
    with the hilum located from all of them."""
    ok, surveys, bad = 0, 0, []
    for name, rows in pairs.items():
        atlas = max(learned_score(r[f"{key}_w0"], r["distance_w0"]) for r in rows if r["w"] == 0)
        score = [learned_score(r[key], r["distance"]) for r in rows]
        windows = sorted({r["w"] for r in rows})
        best = {w: max(score[i] for i, r in enumerate(rows) if r["w"] == w) for w in windows}
        stops = atlas >= level and rows[0]["located_w0"]
        chosen = 0 if stops else max(windows, key=lambda w: (best[w], -w))
        if stops:  # the search starts from the atlas window's best view as scored then
            score = [learned_score(r[f"{key}_w0"], r["distance_w0"]) if r["w"] == 0 else -1.0 for r in rows]
        views = [i for i, r in enumerate(rows) if r["w"] == chosen]
        first = max(views, key=lambda i: (round(score[i], 6), -abs(rows[i]["dy"])))
        surveys += int(not stops)
        ok += int(rows[first]["ok"])
        bad += [] if rows[first]["ok"] else [name]
    return ok, surveys, bad


def main(paths: list[str]) -> None:
    subjects = [int(Path(p).stem[6:].split("-")[0]) for p in paths]
    refuse_protocol_subjects(subjects, "scripts/task5_own_section_design.py")
    iq = ImageQuality()
    every, pairs = [], {}
    for path in paths:
        info, rows = pair_rows(path, iq)
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in info.items()}
                         | {"section": {k: round(v, 3) for k, v in info["section"].items()}}), flush=True)
        every += rows
        pairs[info["pair"]] = rows
    keys = ["atlas", "true_own"] + [f"own{s}" for s in SCALES]
    print(json.dumps({"views": len(every), **{k: calibration(every, k) for k in keys}}))
    for key in keys:
        for level in (0.7, 0.75, 0.8):
            ok, surveys, bad = survey_stop(pairs, key, level)
            print(json.dumps({"share": key, "level": level, "settle_ok": ok, "surveys": surveys, "pairs": len(pairs),
                              "not_ok": bad}))


if __name__ == "__main__":
    main(sys.argv[1:])
