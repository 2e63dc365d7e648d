"""Pair two sweeps' task-5 episode records arm by arm: successes, discordant episodes, exact McNemar, the steps.

    python scripts/task5_pair_records.py docs/results/population-task5-learned-v2 out/population-task5-learned-v3

Each folder is a ``forceu compare --out`` folder (its ``episodes/<arm>/<episode>.json`` records). Episodes pair by arm
and episode id; a pair whose plans differ (seed, start direction, lying position, subject) is an error. Prints, per
arm, both counts, the episodes only one solved, the exact two-sided McNemar p of the discordant pairs, how many
episodes end at the same step, and the failures of the second folder.
"""

from __future__ import annotations

import json
import sys
from math import comb
from pathlib import Path

PLAN_KEYS = ("subject", "body_type", "seed", "start_direction", "lying_position", "breathing", "task")


def records(folder: Path) -> dict[tuple[str, str], dict]:
    out = {}
    for path in sorted((folder / "episodes").glob("*/*.json")):
        rec = json.loads(path.read_text())
        out[(rec["arm"], rec["episode_id"])] = rec
    return out


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p of b and c discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(b, c) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def main(a: str, b: str) -> None:
    ra, rb = records(Path(a)), records(Path(b))
    for arm in sorted({k[0] for k in rb}):
        keys = sorted(k for k in rb if k[0] == arm and k in ra)
        for k in keys:
            pa, pb = ra[k]["plan"], rb[k]["plan"]
            if any(pa.get(x) != pb.get(x) for x in PLAN_KEYS):
                raise SystemExit(f"{k}: the plans differ")
        only_a = [k[1] for k in keys if ra[k]["success"] and not rb[k]["success"]]
        only_b = [k[1] for k in keys if rb[k]["success"] and not ra[k]["success"]]
        same = sum(ra[k]["success"] == rb[k]["success"] and ra[k]["metrics"].get("timesteps") ==
                   rb[k]["metrics"].get("timesteps") for k in keys)
        print(json.dumps({"arm": arm, "episodes": len(keys), "first": sum(ra[k]["success"] for k in keys),
                          "second": sum(rb[k]["success"] for k in keys), "first_only": only_a, "second_only": only_b,
                          "mcnemar_p": round(mcnemar_exact(len(only_a), len(only_b)), 4), "same_step": same,
                          "second_failures": [k[1] for k in keys if not rb[k]["success"]],
                          "code": sorted({rb[k]["code_version"] for k in keys})}))


if __name__ == "__main__":
    main(*sys.argv[1:3])
