"""Score the saved still task-5 views (``scripts/task5_shadow_views.py``) with the learned share and its shadow check.

    python scripts/task5_shadow_design.py logs/t5s/views/*.npz

Per view: the oracle's visible share (``vis``), the learned share round the located hilum (``share``, as
``hilum=plane`` counts it), the true share of the section in view that the frame shows (``true_ratio``: the
simulator's visible / anatomical kidney round the subject's hilum) and its estimate from the B-mode frame and the
segmentation (``ratio``, ``controllers.perception.shadow.visible_ratio``). Printed: the calibration of ``share`` and
``min(share, ratio)`` against ``vis`` on the views near the plane (offset <= 8 mm, angle <= 10°: there the visible
share decides the criterion), and per pair the view each score ranks first (the share less the located hilum's
distance / 3 cm) with the oracle's verdict there. Last, the survey's stop after the atlas window as the scanner decides
it (``survey_stop``): for each level of ``good_window`` and of the shadow gate, in how many pairs the window the search
starts in has an acceptable best-scored view (``settle_ok``), and how many pairs survey past the atlas window.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from controllers.perception import shadow
from controllers.perception.hilum import plane_distance
from controllers.perception.segmenter import ImageQuality, atlas_for
from controllers.scanners.hilum_modes import learned_score
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.views.planes import target_section_mask

TASK = 5
KIDNEY = np.array([3, 4])


def view_terms(d, i: int, iq: ImageQuality, geometry) -> dict:
    """The scores of view ``i`` of one pair's arrays."""
    hilum = d["hilum"]
    centre = None if np.isnan(hilum).any() else hilum
    classes, T = d["classes"][i], d["T"][i]
    share = float(iq.share(classes, TASK, d["T_atlas"], T, centre))
    plane, _ = atlas_for(TASK, d["T_atlas"])
    c = plane.target_point if centre is None else centre
    roi = plane.tolerance.roi_m
    seen = target_section_mask(classes, KIDNEY, geometry, T, c, roi)
    hidden = shadow.hidden_pixels(np.isin(classes, KIDNEY), shadow.dark_mask(d["bmode"][i]))
    hidden = target_section_mask(hidden.astype(np.uint8), np.array([1]), geometry, T, c, roi)
    ratio = shadow.visible_ratio(seen, hidden)
    n_true = np.count_nonzero(d["section_true"][i])
    distance = plane_distance(T, centre) if centre is not None else math.nan
    return dict(share=share, ratio=ratio, new=min(share, ratio),
                true_ratio=1.0 if n_true == 0 else np.count_nonzero(d["seen_true"][i]) / n_true,
                vis=float(d["vis"][i]), ok=bool(d["ok"][i]), off=float(d["off"][i]), ang=float(d["ang"][i]),
                w=int(d["w"][i]), dy=float(d["dy"][i]), distance=distance)


def confusion(rows: list[dict], key: str) -> dict:
    """Near-plane views: (score >= 0.6, vis >= 0.6) counts, and the mean |score - vis|."""
    near = [r for r in rows if r["off"] <= 8.0 and r["ang"] <= 10.0]
    out = {"n": len(near)}
    for a in (True, False):
        for b in (True, False):
            out[f"{'hi' if a else 'lo'}_{'vis_ok' if b else 'vis_low'}"] = sum(
                (r[key] >= 0.6) == a and (r["vis"] >= 0.6) == b for r in near)
    out["mae"] = round(float(np.mean([abs(r[key] - r["vis"]) for r in near])), 3) if near else None
    return out


def survey_stop(pairs: dict[str, list[dict]], good_window: float, gate: float) -> tuple[int, int, list[str]]:
    """(pairs whose search window's best view is acceptable, pairs that survey, the pairs where it is not): the atlas
    window (w = 0) ends the survey where its best score reaches ``good_window`` and that view's ``ratio`` reaches
    ``gate``; else the best-scored window is taken (ties: the earlier)."""
    ok, surveys, bad = 0, 0, []
    for name, rows in pairs.items():
        score = [learned_score(r["share"], r["distance"]) for r in rows]
        atlas = max((i for i, r in enumerate(rows) if r["w"] == 0), key=lambda i: score[i])
        stop = score[atlas] >= good_window and rows[atlas]["ratio"] >= gate
        windows = sorted({r["w"] for r in rows})
        best = {w: max(score[i] for i, r in enumerate(rows) if r["w"] == w) for w in windows}
        chosen = 0 if stop else max(windows, key=lambda w: (best[w], -w))
        views = [i for i, r in enumerate(rows) if r["w"] == chosen]
        first = max(views, key=lambda i: (round(score[i], 6), -abs(rows[i]["dy"])))
        surveys += not stop
        ok += rows[first]["ok"]
        if not rows[first]["ok"]:
            bad.append(name)
    return ok, surveys, bad


def main(paths: list[str]) -> None:
    iq = ImageQuality()
    geometry = ImageGeometry(DEFAULT_PROBE, (128, 128))
    every, firsts, pairs = [], {"share": 0, "new": 0, "any_ok": 0}, {}
    for path in paths:
        d = np.load(path)
        rows = [view_terms(d, i, iq, geometry) for i in range(len(d["vis"]))]
        every += rows
        pairs[path.rsplit("/", 1)[-1][6:-4]] = rows
        line = {"pair": path.rsplit("/", 1)[-1][6:-4], "any_ok": any(r["ok"] for r in rows)}
        firsts["any_ok"] += line["any_ok"]
        for key in ("share", "new"):
            best = max(rows, key=lambda r: (round(learned_score(r[key], r["distance"]), 6), -r["w"], -abs(r["dy"])))
            firsts[key] += best["ok"]
            line[key] = {k: round(best[k], 2) if isinstance(best[k], float) else best[k]
                         for k in ("ok", "w", "dy", key, "vis", "off", "ang", "ratio", "true_ratio")}
        print(json.dumps(line), flush=True)
    near = [r for r in every if r["off"] <= 8.0 and r["ang"] <= 10.0]
    print(json.dumps({"views": len(every), "near": len(near), "first-ranked acceptable": firsts,
                      "share": confusion(every, "share"), "min(share, ratio)": confusion(every, "new"),
                      "ratio_vs_true_mae": round(float(np.mean([abs(r["ratio"] - r["true_ratio"]) for r in near])),
                                                 3)}))
    for good_window in (0.75, 0.8, 0.85, 0.9):
        for gate in (0.0, 0.8):
            ok, surveys, bad = survey_stop(pairs, good_window, gate)
            print(json.dumps({"good_window": good_window, "gate": gate, "settle_ok": ok, "surveys": surveys,
                              "pairs": len(pairs), "not_ok": bad}))


if __name__ == "__main__":
    main(sys.argv[1:])
