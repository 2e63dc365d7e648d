"""Still check of ``tilt=bound``'s estimate (issue 31; controllers.scanners.tilt): on the sweeps
``scripts/task5_tilt_frames.py`` saved, each window's tilt about its array, the plane's (fan, yaw) tilt in each window
taken as the chosen one from all the windows swept (``plane_tilt``) and from that window alone, against the truth, and
what the bound does: ``blocks away`` (it keeps the search from the side that tilts further: right) or ``blocks toward``
(it keeps it from the axis: wrong; ``harmful`` where that part's true tilt is at least 3°).

    PYTHONPATH=.:scripts python scripts/task5_tilt_bound_still.py out/a31t/frames --out still-bound.jsonl

Truth (saved by the frames script) is read to score the estimate only.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
from pathlib import Path

import numpy as np

TASK = 5
HARMFUL_DEG = 3.0


def effect(truth_deg: float, estimate: float) -> str:
    """What the bound on one part does, given that part's true tilt [deg] and its estimate [rad]."""
    from controllers.scanners.tilt import MIN_TILT_RAD

    if math.isnan(estimate) or abs(estimate) < MIN_TILT_RAD:
        return "none"
    if np.sign(estimate) == np.sign(truth_deg):
        return "blocks away"
    return "blocks toward (harmful)" if abs(truth_deg) >= HARMFUL_DEG else "blocks toward"


def pair_lines(path: str, segmenter) -> list[dict]:
    """One line per window of a pair's saved sweeps, that window taken as the chosen one."""
    from controllers.scanners.survey import SURVEY_SWEEP_M
    from controllers.scanners.tilt import plane_tilt, window_tilts

    d = np.load(path)
    windows, truth = d["windows"], d["truth"]
    swept = []
    for w, T in enumerate(windows):
        frames = [(c, P) for c, P, y in zip(d["classes"][w], d["poses"][w], d["elevations"][w]) if not np.isnan(y)]
        swept.append((None if w == 0 else T, [], frames))
    tilts = window_tilts(TASK, windows[0], swept, 0.02, SURVEY_SWEEP_M, segmenter)
    name = Path(path).stem
    out = []
    for w, T in enumerate(windows):
        fan, yaw = plane_tilt(T, tilts)
        alone = plane_tilt(T, [t for t in tilts if np.allclose(t[0], T)])[0]
        out.append({"pair": name, "window": w, "windows_with_estimate": len(tilts),
                    "fan_truth_deg": round(float(truth[w][0]), 2), "yaw_truth_deg": round(float(truth[w][1]), 2),
                    "fan_deg": round(math.degrees(fan), 2), "yaw_deg": round(math.degrees(yaw), 2),
                    "fan_alone_deg": round(math.degrees(alone), 2),
                    "fan_bound": effect(truth[w][0], fan), "yaw_bound": effect(truth[w][1], yaw)})
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="the frames script's --out")
    parser.add_argument("--out", required=True, help="JSON lines, one per (pair, window)")
    args = parser.parse_args(argv)
    from controllers.perception.segmenter import Segmenter

    segmenter = Segmenter()
    lines = [line for path in sorted(glob.glob(str(Path(args.folder) / "[0-9]*.npz")))
             for line in pair_lines(path, segmenter)]
    Path(args.out).write_text("".join(json.dumps(line) + "\n" for line in lines))
    for key in ("fan_bound", "yaw_bound"):
        counts: dict[str, int] = {}
        for line in lines:
            counts[line[key]] = counts.get(line[key], 0) + 1
        print(key, json.dumps(counts, sort_keys=True))
    for line in lines:
        if "harmful" in line["fan_bound"] + line["yaw_bound"]:
            print("harmful:", json.dumps(line))


if __name__ == "__main__":
    main()
