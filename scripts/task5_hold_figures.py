"""The figures of docs/results/task5-hold from ``scripts/task5_hold_trace.py``'s per-step traces (issue 31): what ended
each acceptable run shorter than the hold, how still the pose is at a fixed goal, and how much of a broken run was
transit.

    python scripts/task5_hold_figures.py logs/b31/strat40        # the folder of .npz traces a trace run wrote

Per arm (the trace's file names: ``LABEL-ARM.npz``): the acceptable runs (view acceptable, force in band) by the phase
that ended them and, in the search and the dwell, whether the probe was at rest at one goal for the whole run (rotation
off the goal under 0.02 rad and across-axis offset under 1.5 mm, the scanner's own ``at_goal``) or moving; the spread
of the plane's angle and distance over each stretch of at least 3 steps at rest at one goal; the steps of the runs the
search broke that were transit; and over the episodes where every arm had an acceptable step in the search or the
dwell, each episode's largest angle spread at a fixed goal. Reads files only.
"""

from __future__ import annotations

import argparse
import collections
import math
import re
from pathlib import Path

import numpy as np

from task5_hold_trace import HOLD_STEPS, PHASES

AT_GOAL_ROT_DEG, AT_GOAL_LAT_MM = math.degrees(0.02), 1.5  # search._search_chunk's at_goal
NAME = re.compile(r"^(.*?)-((?:hybrid|admittance).*)\.npz$")


def load(folder: Path) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """{(arm slug, episode label): trace} of a trace folder."""
    out = {}
    for path in sorted(Path(folder).glob("*.npz")):
        m = NAME.match(path.name)
        if m:
            with np.load(path) as d:
                out[(m.group(2), m.group(1))] = {k: d[k] for k in d.files}
    return out


def at_goal(tr: dict) -> np.ndarray:
    return (tr["dev_rot_deg"] < AT_GOAL_ROT_DEG) & (tr["dev_lat_mm"] < AT_GOAL_LAT_MM)


def broken_runs(tr: dict) -> list[tuple[str, int, int]]:
    """(class, length, transit steps) of each acceptable run that ended short of the hold; the class names the phase
    that ended it, and in the search or dwell whether the probe was at rest and which view terms failed."""
    ok = (tr["ok"] > 0.5) & (tr["in_band"] > 0.5)
    rest, goal, out, n, i = at_goal(tr), tr["goal"], [], ok.size, 0
    while i < n:
        if not ok[i]:
            i += 1
            continue
        a = i
        while i < n and ok[i]:
            i += 1
        if i - a >= HOLD_STEPS or i >= n:
            continue
        b, phase = i, PHASES[int(tr["phase"][i])]
        if phase not in ("search", "dwell"):
            out.append((phase, b - a, 0))
            continue
        fails = "+".join(name for name, bad in (("visible", tr["visible"][b] < 0.6),
                                                ("angle", tr["angle_rad"][b] > math.radians(10.0)),
                                                ("offset", tr["offset_m"][b] > 0.008),
                                                ("force", tr["in_band"][b] < 0.5)) if bad)
        still = bool(np.all(rest[a:b + 1]) and np.all(goal[a:b + 1] == goal[b]))
        out.append((f"{phase}: probe {'at rest at one goal' if still else 'moving'} -> {fails}", b - a,
                    int(np.count_nonzero(~rest[a:b])) if phase == "search" else 0))
    return out


def still_stretches(tr: dict) -> list[dict]:
    """Each stretch of at least 3 steps at rest at one goal: the angle's spread [deg], the median rotation [deg] and
    across-axis offset [mm] off the goal, the plane distance's spread [mm], the in-plane torque [N m] and lateral force
    [N] at the sensor, and whether it is the dwell's."""
    rest, goal, ang = at_goal(tr), tr["goal"], np.degrees(tr["angle_rad"])
    out = []
    for g in np.unique(goal[~np.isnan(goal)]):
        idx = np.flatnonzero((goal == g) & rest)
        if idx.size >= 3:
            out.append({"angle_spread": float(np.ptp(ang[idx])), "rot": float(np.median(tr["dev_rot_deg"][idx])),
                        "lat": float(np.median(tr["dev_lat_mm"][idx])),
                        "offset_spread": float(np.ptp(1e3 * tr["offset_m"][idx])),
                        "torque": float(np.median(np.hypot(tr["tx"][idx], tr["ty"][idx]))),
                        "lateral_force": float(np.median(np.hypot(tr["fx"][idx], tr["fy"][idx]))),
                        "dwell": bool(tr["phase"][idx[0]] == PHASES.index("dwell")), "steps": int(idx.size)})
    return out


def _stats(values: list[float]) -> str:
    v = np.asarray(values, float)
    return f"{np.median(v):.3f} / {np.percentile(v, 90):.3f} / {v.max():.3f}" if v.size else "–"


def report(traces: dict) -> str:
    """The three tables and the paired figure, as text."""
    arms = sorted({arm for arm, _ in traces})
    lines = []
    for arm in arms:
        mine = [tr for (a, _), tr in traces.items() if a == arm]
        runs = [r for tr in mine for r in broken_runs(tr)]
        lines.append(f"## {arm}: {len(mine)} episodes, {len(runs)} acceptable runs ended short of the hold")
        kinds = collections.Counter(r[0] for r in runs)
        for kind, count in kinds.most_common():
            lengths = [r[1] for r in runs if r[0] == kind]
            lines.append(f"  {count:4d}  {kind}  (length median {np.median(lengths):.0f}, max {max(lengths)})")
        search = [r for r in runs if r[0].startswith("search")]
        lines.append(f"  search-broken runs: {sum(r[1] for r in search)} steps, {sum(r[2] for r in search)} of them "
                     "transit")
        st = [s for tr in mine for s in still_stretches(tr)]
        lines.append(f"  at rest at a goal: {len(st)} stretches, {sum(s['steps'] for s in st)} steps "
                     "(median / 90th pct / max)")
        for key in ("angle_spread", "rot", "lat", "offset_spread", "torque", "lateral_force"):
            lines.append(f"    {key:14s} {_stats([s[key] for s in st])}")
        lines.append(f"    dwell angle_spread {_stats([s['angle_spread'] for s in st if s['dwell']])}")
    lines.append(paired(traces, arms))
    return "\n".join(lines)


def paired(traces: dict, arms: list[str]) -> str:
    """Over the episodes where every arm had an acceptable step in the search or the dwell: per arm the median and
    largest of each episode's largest angle spread at a fixed goal [deg]."""
    episodes = sorted({e for _, e in traces})
    both = [e for e in episodes if all((a, e) in traces and _searched_ok(traces[(a, e)]) for a in arms)]
    parts = []
    for arm in arms:
        largest = [max(s["angle_spread"] for s in st) for e in both if (st := still_stretches(traces[(arm, e)]))]
        parts.append(f"{arm} median {np.median(largest):.3f}, max {max(largest):.3f}" if largest else f"{arm} –")
    return f"paired over {len(both)} episodes, the largest angle spread at a fixed goal per episode [deg]: " + \
        "; ".join(parts)


def _searched_ok(tr: dict) -> bool:
    in_search = np.isin(tr["phase"], [PHASES.index("search"), PHASES.index("dwell")])
    return bool(np.any((tr["ok"] > 0.5) & (tr["in_band"] > 0.5) & in_search))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, help="a trace run's folder of .npz files")
    print(report(load(ap.parse_args().folder)))


if __name__ == "__main__":
    main()
