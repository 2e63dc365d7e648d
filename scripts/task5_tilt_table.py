"""Per episode of one or more ``forceu compare --out`` folders: success, step, failure, and the criterion's angle at the
end, for every arm (issue 31, ``tilt=``; a diagnosis table of the episode records, truth read from the series).

    python scripts/task5_tilt_table.py out/a31-tilt-set
"""

from __future__ import annotations

import glob
import json
import math
import sys
from pathlib import Path


def longest_run(flags) -> int:
    """The longest run of acceptable steps."""
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def rows(folder: str) -> list[dict]:
    """A row per (arm, episode) of a compare folder."""
    out = []
    for path in sorted(glob.glob(str(Path(folder) / "episodes" / "*" / "*.json"))):
        rec = json.loads(Path(path).read_text())
        series = rec.get("series") or {}
        angles = [a for a in series.get("angle_err_rad", []) if a is not None]
        out.append({"arm": rec["arm"], "episode": rec["episode_id"], "subject": rec["plan"]["subject"],
                    "body": rec["plan"]["body_type"], "success": rec["success"],
                    "steps": rec["metrics"].get("timesteps"),
                    "angle_end_deg": round(math.degrees(angles[-1]), 1) if angles else None,
                    "run": longest_run(series.get("plane_ok", []))})
    return out


def main() -> None:
    table = [r for folder in sys.argv[1:] for r in rows(folder)]
    arms = sorted({r["arm"] for r in table})
    by = {(r["arm"], r["episode"]): r for r in table}
    episodes = sorted({r["episode"] for r in table})
    print("episode subject " + " | ".join(arms))
    for e in episodes:
        first = next(by[(a, e)] for a in arms if (a, e) in by)
        cells = []
        for a in arms:
            r = by.get((a, e))
            cells.append("-" if r is None else f"{'ok' if r['success'] else 'FAIL'} {r['steps']} {r['angle_end_deg']}° run{r['run']}")
        print(f"{e} {first['subject']}{first['body'][0]} " + " | ".join(cells))
    for a in arms:
        mine = [r for r in table if r["arm"] == a]
        print(a, sum(r["success"] for r in mine), "/", len(mine))


if __name__ == "__main__":
    main()
