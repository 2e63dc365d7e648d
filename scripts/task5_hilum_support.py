"""Whether the learned task-5 scanner's sweeps locate the hilum, window by window, and which window its survey then
chooses, on still views of validation subjects:

    python scripts/task5_hilum_support.py 15:obese 10:slim 11:normal

For each subject, the sweeps an episode makes (the atlas window over ±``ATLAS_SWEEP_M``, then each of
``survey_windows`` over ±``survey.SURVEY_SWEEP_M``), still (end-expiration, 5 N, exact registration) at
``STEP_M`` apart (a sweep at 1.5 cm/s and 15 Hz moves 1 mm a frame). Per window (``windows``): the hilum points
counted (``HilumEstimate.add``: vessel pixels at the segmented kidney's contour within ``SEARCH_RADIUS_M`` of the
atlas hilum), the frames showing any and their elevations, the elevation [mm] where the window's plane passes the
subject's own hilum (``hilum_dy_mm``), the best 3-mm bin of the shipped learned share and of the oracle's, whether
any view passes, and the distance [mm] from the subject's hilum of the estimate from this window alone and from
every window so far (truth: for the measurement only).

Then the survey itself (``survey``), run by the scanner's own code (``PlaneSearchScanner._best_window``,
``_survey_ends``) on those frames, each sample scored as the episode scores it (with the estimate as it stands
when the frame arrives, rescored once a window is done), for ``hilum=atlas`` (shipped), ``plane`` with the rule of
before the fallback (``plane-before``: the survey ends at a good window, located or not) and ``plane`` as built:
the windows swept, the hilum points, the chosen window and elevation, and the oracle's verdict on the still view
there (``ok``, visible share, offset [mm] from the subject's hilum). Refuses protocol subjects.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from controllers.base import local_pose
from controllers.perception.hilum import MIN_POINTS, HilumEstimate
from controllers.perception.segmenter import ImageQuality
from controllers.scanners.search import PlaneSearchScanner
from controllers.scanners.survey import GOOD_WINDOW, SURVEY_SWEEP_M, survey_windows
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
STEP_M = 0.001
ATLAS_SWEEP_M = 0.02  # the scanners' default sweep_m (the atlas window's sweep)
BIN_M = 0.003  # search.SWEEP_BIN_M
RULES = ("atlas", "plane-before", "plane")


def best_bin(dys: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(centre [mm], mean) of the 3-mm bin with the highest mean (ties: nearest the window's centre)."""
    bins = np.round(dys / BIN_M).astype(int)
    means = {b: float(q[bins == b].mean()) for b in np.unique(bins)}
    b = max(means, key=lambda k: (means[k], -abs(k)))
    return 1e3 * b * BIN_M, means[b]


def sweep(subject, sim, iq: ImageQuality, window: np.ndarray, half_m: float) -> list[dict]:
    """One window's still sweep: each frame's elevation, class image, pose and the oracle's verdict."""
    out = []
    for dy in np.arange(-half_m, half_m + 1e-9, STEP_M):
        T = window @ local_pose(dy=dy)
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        T = pose_at_force(subject, T, 5.0)
        frame = sim.render(T, 5.0)
        q = plane_quality(frame.labels, subject, TASK, T)
        out.append(dict(dy=float(dy), classes=iq.segmenter.segment(frame.bmode), T=T, ok=bool(q.ok),
                        vis=float(q.visible_frac), off=1e3 * float(q.offset_err_m)))
    return out


def window_row(frames: list[dict], T_window: np.ndarray, so_far: HilumEstimate, iq: ImageQuality,
               T_atlas: np.ndarray, truth: np.ndarray) -> dict:
    """The support table's line for one window (``so_far`` gains its frames)."""
    own = HilumEstimate(so_far.atlas_hilum)
    counts = np.array([own.add(f["classes"], f["T"]) for f in frames])
    for f in frames:
        so_far.add(f["classes"], f["T"])
    dys = np.array([f["dy"] for f in frames])
    seen = dys[counts > 0]
    row = dict(points=int(counts.sum()), frames=int((counts > 0).sum()),
               span_mm=[round(1e3 * seen.min()), round(1e3 * seen.max())] if seen.size else None,
               hilum_dy_mm=round(1e3 * float(T_window[:3, 1] @ (truth - T_window[:3, 3])), 1),
               atlas_bin=[round(v, 2) for v in best_bin(dys, np.array([iq.share(f["classes"], TASK, T_atlas, f["T"])
                                                                       for f in frames]))],
               oracle_bin=[round(v, 2) for v in best_bin(dys, np.array([f["vis"] for f in frames]))],
               any_ok=any(f["ok"] for f in frames))
    for key, est in (("own", own), ("so_far", so_far)):
        p = est.point()
        row[f"{key}_off_mm"] = None if p is None else round(1e3 * float(np.linalg.norm(p - truth)), 1)
    return row


def survey(rule: str, swept: list[tuple[np.ndarray, list[dict]]], iq: ImageQuality, T_atlas: np.ndarray,
           atlas_hilum: np.ndarray, truth: np.ndarray) -> dict:
    """The survey's choice under ``rule`` (``RULES``), by the scanner's own code, on the still frames."""
    scanner = PlaneSearchScanner(perception="learned", hilum="atlas" if rule == "atlas" else "plane")
    scanner._image_quality, scanner._task_atlas = iq, (TASK, T_atlas)
    scanner.hilum = None if rule == "atlas" else HilumEstimate(atlas_hilum)  # as the scanner seeds it
    for k, (base, frames) in enumerate(swept):
        samples = []
        for f in frames:  # scored as the frame arrives, then it adds its hilum pixels (search._sweep_chunk)
            samples.append((f["dy"], scanner._learned_share(f["classes"], f["T"])))
            if scanner.hilum is not None:
                scanner.hilum.add(f["classes"], f["T"])
        scanner.swept.append((base, samples, [(f["classes"], f["T"]) for f in frames]))
        scanner.surveyed = scanner._best_window()
        more = k + 1 < len(swept)
        ends = scanner.surveyed[0] >= GOOD_WINDOW if rule == "plane-before" else scanner._survey_ends()
        if not more or ends:
            break
    score, offset, base = scanner.surveyed
    w = next(i for i, (b, _) in enumerate(swept) if b is base)
    view = min(swept[w][1], key=lambda f: abs(f["dy"] - offset))
    point = scanner.hilum.point() if scanner.hilum is not None else None
    return dict(swept=len(scanner.swept), points=scanner.hilum.n_points if scanner.hilum is not None else None,
                located_off_mm=None if point is None else round(1e3 * float(np.linalg.norm(point - truth)), 1),
                w=w, dy_mm=round(1e3 * offset), score=round(score, 2), ok=view["ok"], vis=round(view["vis"], 2),
                off_mm=round(view["off"], 1))


def main(argv: list[str]) -> None:
    pairs = [(int(a.split(":")[0]), a.split(":")[1]) for a in argv]
    refuse_protocol_subjects([s for s, _ in pairs], "scripts/task5_hilum_support.py")
    iq = ImageQuality()
    for sid, body in pairs:
        subject = make_subject(sid, body)
        plane = atlas_plane(TASK, body)
        T_atlas = plane.T_torso_probe
        truth = standard_plane(subject, TASK).target_point
        sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
        windows = [(T_atlas, ATLAS_SWEEP_M)] + [(w, SURVEY_SWEEP_M) for w in survey_windows(TASK, T_atlas)]
        swept = [(T_window, sweep(subject, sim, iq, T_window, half)) for T_window, half in windows]
        so_far = HilumEstimate(plane.target_point)
        line = {"s": sid, "body": body, "min_points": MIN_POINTS, "good_window": GOOD_WINDOW,
                "atlas_hilum_off_mm": round(1e3 * float(np.linalg.norm(plane.target_point - truth)), 1),
                "windows": [window_row(frames, T_window, so_far, iq, T_atlas, truth) for T_window, frames in swept],
                "survey": {rule: survey(rule, swept, iq, T_atlas, plane.target_point, truth) for rule in RULES}}
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
