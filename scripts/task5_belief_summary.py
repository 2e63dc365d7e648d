"""What the learned task-5 scanner believed against what the oracle saw, phase by phase, from saved 15 Hz series.

    python scripts/task5_belief_summary.py out/s31-diag/*.npz

Reads the ``.npz`` series ``scripts/task5_validation_pair.py --series`` writes (the oracle's view terms and the
scanner's own, ``scenarios.runner.belief``) and prints, for each run of steps in one search phase (sweep, search,
dwell) in contact: its steps, the scanner's mean score and share, the located hilum's mean distance from the
plane [mm], and the oracle's mean visible share, mean plane offset [mm] and the share of acceptable steps.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from controllers.scanners.search import BELIEF_PHASES
from scenarios.report.failures import runs


def phase_runs(series: dict[str, np.ndarray]) -> list[dict]:
    """One summary per run of consecutive steps in one phase (from the sweep on)."""
    phase = series["scanner_phase"]
    out = []
    for code in range(BELIEF_PHASES.index("sweep"), len(BELIEF_PHASES)):
        for start, stop in runs(phase == code):
            s = slice(start, stop)
            mean = lambda k: float(np.nanmean(series[k][s])) if np.isfinite(series[k][s]).any() else None  # noqa
            out.append({"phase": BELIEF_PHASES[code], "from": start, "steps": stop - start,
                        "score": mean("scanner_score"), "share": mean("scanner_share"),
                        "hilum_mm": None if mean("scanner_hilum_distance_m") is None
                        else 1e3 * mean("scanner_hilum_distance_m"),
                        "survey_best": mean("scanner_survey_best"), "best": mean("scanner_best"),
                        "oracle_vis": mean("visible_frac"), "oracle_off_mm": 1e3 * mean("offset_err_m"),
                        "ok_frac": mean("plane_ok")})
    return sorted(out, key=lambda r: r["from"])


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.2f}" if isinstance(v, float) else str(v))


def main(paths: list[str]) -> None:
    for path in paths:
        series = dict(np.load(path))
        print(Path(path).name)
        for r in phase_runs(series):
            print("  " + "  ".join(f"{k}={_fmt(v)}" for k, v in r.items()))


if __name__ == "__main__":
    main(sys.argv[1:])
