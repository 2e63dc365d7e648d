"""Pair arms of one sweep against a base arm episode by episode: successes, discordant episodes, exact McNemar, steps.

    python scripts/task5_pair_arms.py out/failure-type-task5 "hybrid?perception=learned"
    python scripts/task5_pair_arms.py out/paper-task5-roi "hybrid?perception=learned" docs/results/paper-task5-learned-v4

The folder is a ``forceu compare --out`` folder (``episodes/<arm>/<episode>.json``). Every other arm is paired with the
base on the episodes both ran (same episode id; plans that differ are an error, ``task5_pair_records.PLAN_KEYS``) and
only with the base arm of the same scanner (``hybrid…`` with ``hybrid…``, ``admittance…`` with ``admittance…``): the
base is named by its scanner's arm, and the other scanner's base is the same query on it. A line per arm: both counts,
the episodes only one solved, the exact two-sided McNemar p, how many end at the same step, the failures, per body
type and per (subject, body type) the successes.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from task5_pair_records import PLAN_KEYS, mcnemar_exact, records


def base_of(arm: str, base: str) -> str:
    """The base arm an arm pairs with: ``base`` with its scanner (the text before ``?``) replaced by the arm's."""
    return arm.split("?")[0] + "?" + base.split("?", 1)[1] if "?" in base else arm.split("?")[0]


def pair(recs: dict, arm: str, base: str) -> dict:
    """The pairing line of ``arm`` against ``base`` (the module docstring)."""
    keys = sorted(k for k in recs if k[0] == arm and (base, k[1]) in recs)
    for k in keys:
        pa, pb = recs[(base, k[1])]["plan"], recs[k]["plan"]
        if any(pa.get(x) != pb.get(x) for x in PLAN_KEYS):
            raise SystemExit(f"{k}: the plans differ from {base}'s")
    b = {k[1]: recs[(base, k[1])] for k in keys}
    a = {k[1]: recs[k] for k in keys}
    only_base = [e for e in a if b[e]["success"] and not a[e]["success"]]
    only_arm = [e for e in a if a[e]["success"] and not b[e]["success"]]
    same = sum(a[e]["success"] == b[e]["success"] and a[e]["metrics"].get("timesteps") ==
               b[e]["metrics"].get("timesteps") for e in a)
    per_pair = Counter(f"{r['plan']['subject']}-{r['plan']['body_type']}" for r in a.values() if r["success"])
    return {"arm": arm, "base": base, "episodes": len(keys), "base_successes": sum(r["success"] for r in b.values()),
            "successes": sum(r["success"] for r in a.values()), "base_only": only_base, "arm_only": only_arm,
            "mcnemar_p": round(mcnemar_exact(len(only_base), len(only_arm)), 4), "same_step": same,
            "failures": [e for e in a if not a[e]["success"]], "successes_by_pair": dict(sorted(per_pair.items()))}


def main(folder: str, base: str, base_folder: str | None = None) -> None:
    recs = records(Path(folder))
    arms = sorted({k[0] for k in recs})
    if base_folder:
        recs = records(Path(base_folder)) | recs
    for arm in arms:
        print(json.dumps(pair(recs, arm, base_of(arm, base))))


if __name__ == "__main__":
    main(*sys.argv[1:4])
