"""Why the learned task-5 share reads a part-shadowed section as full: its ratio to the oracle's, factored (truth, for the
diagnosis only; fresh or validation subjects only; issue 31).

    PYTHONPATH=.:scripts python scripts/task5_overcount_cause.py logs/ft5/screen.jsonl 549:normal 552:slim

For each (subject, body type) of a ``scripts/task5_failure_screen.py`` line: the same still atlas-window sweep and the
start view's compass neighbours re-rendered, the hilum located from the sweep's frames as the scanner has it, and per
view near the plane (offset <= 8 mm, angle <= 10°) the pixel counts behind both shares:

    learned share = seg_L / atlas_px        oracle visible = vis_O / own_px
    share / visible = (seg_L / vis_L) * (vis_L / vis_O) * (own_px / atlas_px)

``seg`` the segmented target classes, ``vis`` the simulator's visible target labels, ``_L`` within the task's ROI round
the located hilum (the learned ROI), ``_O`` round the subject's own target point (the oracle's); ``atlas_px`` /
``own_px`` the atlas's and the subject's expected section at their standard planes; the three factors are the
segmentation's over-count (pixels it calls kidney that the simulator shows shadowed or absent), the ROI's centre and the
denominator. ``anat_O`` (the unshadowed anatomy round the own target) gives the section's lit share ``vis_O / anat_O``
and its size at this pose ``anat_O / own_px``. Both shares capped at 1 as the scanner's and the oracle's are. A JSON line
a view, then a line per pair with the factors' medians over its over-counted views (learned share >= 0.9, visible < 0.6).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from task5_failure_screen import NEAR_ANGLE_DEG, NEAR_OFFSET_MM, OVER_SHARE, SHADOWED_VIS, TASK, _renderer, renderer_of


def pair_counts(subject_id: int, body: str, params: list, iq, calibration: tuple) -> list[dict]:
    """The counts of the views ``params`` (search parameters) of one pair, the hilum located from the sweep's."""
    from controllers.perception.classes import task_classes
    from controllers.perception.hilum import HilumEstimate
    from controllers.perception.segmenter import atlas_for
    from task5_failure_screen import ELEVATIONS_M
    from twin.views import atlas_plane
    from twin.views.planes import standard_plane, target_labels, target_section_mask
    from twin.views.quality import expected_section_px

    render, T_atlas, subject = _renderer(subject_id, body, iq)
    atlas = atlas_plane(TASK, body)
    est = HilumEstimate(atlas.target_point)
    for dy in ELEVATIONS_M:
        T, classes, _, _ = render(np.array([dy, 0.0, 0.0, 0.0, 0.0]))
        est.add(classes, T)
    hilum = est.point()
    centre_L = atlas.target_point if hilum is None else hilum
    plane = standard_plane(subject, TASK)
    seg_classes, labels, roi = np.array(task_classes(target_labels(TASK))), np.array(plane.target_labels), \
        plane.tolerance.roi_m
    _, atlas_subject = atlas_for(TASK, T_atlas)
    own_px, atlas_px = expected_section_px(subject, TASK, (128, 128)), expected_section_px(atlas_subject, TASK,
                                                                                           (128, 128))
    rows = []
    for p in params:
        T, classes, q, frame = render(np.asarray(p, float))
        geo = frame_geometry(classes)
        n = {name: int(np.count_nonzero(target_section_mask(img, lab, geo, T, c, roi)))
             for name, img, lab, c in (("seg_L", classes, seg_classes, centre_L),
                                       ("seg_O", classes, seg_classes, plane.target_point),
                                       ("seg_S", classes, seg_classes, centre_L + calibration[0]),
                                       ("vis_L", frame.labels, labels, centre_L),
                                       ("vis_O", frame.labels, labels, plane.target_point),
                                       ("anat_O", frame.anatomy, labels, plane.target_point))}
        rows.append({"pair": f"{subject_id}-{body}", "p": list(p), "vis": round(float(q.visible_frac), 3),
                     "off_mm": round(1e3 * float(q.offset_err_m), 1),
                     "ang_deg": round(math.degrees(float(q.angle_err_rad)), 1),
                     "share": round(min(1.0, n["seg_L"] / atlas_px), 3),
                     "share_shift": round(min(1.0, n["seg_S"] / atlas_px), 3),
                     "share_located_section": round(min(1.0, n["seg_L"] / calibration[1]), 3), **n, "own_px": own_px, "atlas_px": atlas_px,
                     "hilum_to_target_mm": round(1e3 * float(np.linalg.norm(centre_L - plane.target_point)), 1)})
    return rows


def frame_geometry(classes):
    """The image geometry of a (H, W) frame of the default probe."""
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.geometry import ImageGeometry

    return ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes)))


def atlas_calibration(body: str, iq) -> tuple[np.ndarray, int]:
    """(the atlas's target point less the hilum the locator finds on the atlas subject's own sweep, the atlas's
    expected section counted round that located hilum): the candidate corrections ``share_shift`` and
    ``share_located_section`` (the located hilum and the section counted the same way on the atlas)."""
    from controllers.perception.hilum import HilumEstimate
    from twin.anatomy.subjects import mean_subject
    from twin.views import atlas_plane
    from twin.views.planes import WINDOW_FORCE_N, pose_at_force, target_section_mask

    from task5_failure_screen import ELEVATIONS_M

    atlas, subject = atlas_plane(TASK, body), mean_subject(body)
    render, _, _ = renderer_of(subject, atlas.T_torso_probe, iq)
    est = HilumEstimate(atlas.target_point)
    for dy in ELEVATIONS_M:
        T, classes, _, _ = render(np.array([dy, 0.0, 0.0, 0.0, 0.0]))
        est.add(classes, T)
    located = est.point()
    from twin.breathing import Breathing
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.simulator import UltrasoundSimulator

    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, (128, 128), Breathing("none"))
    T = pose_at_force(subject, atlas.T_torso_probe, WINDOW_FORCE_N)
    mask = target_section_mask(sim.render(T, WINDOW_FORCE_N).anatomy, np.array(atlas.target_labels), sim.geometry, T,
                               located, atlas.tolerance.roi_m)
    return atlas.target_point - located, int(np.count_nonzero(mask))


def factors(row: dict) -> dict:
    """The three factors of share / visible (the module docstring); NaN where a count is 0."""
    def ratio(a, b):
        return round(a / b, 3) if b else math.nan
    return {"segmentation": ratio(row["seg_L"], row["vis_L"]), "roi_centre": ratio(row["vis_L"], row["vis_O"]),
            "denominator": ratio(row["own_px"], row["atlas_px"]), "lit": ratio(row["vis_O"], row["anat_O"]),
            "section_here": ratio(row["anat_O"], row["own_px"])}


def main(screen_path: str, pairs: list[str]) -> None:
    from controllers.perception.segmenter import ImageQuality
    from scenarios.protocol.pools import refuse_protocol_subjects

    wanted = [(int(a.split(":")[0]), a.split(":")[1]) for a in pairs]
    refuse_protocol_subjects([s for s, _ in wanted], "scripts/task5_overcount_cause.py")
    lines = {(r["subject"], r["body"]): r for r in map(json.loads, open(screen_path))}
    iq = ImageQuality()
    calibrations = {}
    for sid, body in wanted:
        if body not in calibrations:
            calibrations[body] = atlas_calibration(body, iq)
            print(json.dumps({"atlas": body, "target_less_located_mm": [round(1e3 * x, 1) for x in calibrations[body][0]],
                              "section_px_round_located": calibrations[body][1]}))
        line = lines[(sid, body)]
        views = [v for v in line["views"] + line["neighbours"]
                 if v["off_mm"] <= NEAR_OFFSET_MM and v["ang_deg"] <= NEAR_ANGLE_DEG]
        rows = pair_counts(sid, body, [v["p"] for v in views], iq, calibrations[body])
        for row in rows:
            print(json.dumps(row | factors(row)))
        over = [factors(r) for r in rows if r["share"] >= OVER_SHARE and r["vis"] < SHADOWED_VIS]
        med = {k: round(float(np.nanmedian([f[k] for f in over])), 3) for k in over[0]} if over else {}
        print(json.dumps({"pair": f"{sid}-{body}", "near_views": len(rows), "over_counted": len(over),
                          "median_factors": med, **{f"{k}_mae": round(float(np.mean([abs(r[k] - r["vis"]) for r in rows])), 3)
                                                   for k in ("share", "share_shift", "share_located_section")},
                          **{f"{k}_over": sum(r[k] >= 0.6 > r["vis"] for r in rows)
                             for k in ("share", "share_shift", "share_located_section")}}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
