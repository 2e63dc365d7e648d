"""Pair two arms' task-5 validation lines (``scripts/task5_validation_pair.py``) episode by episode, exact McNemar.

    python scripts/task5_pair_lines.py BASE.jsonl "hybrid?perception=learned" NEW.jsonl \
        "hybrid?perception=learned&share=own_stop"

Lines pair by layout index; a pair whose episodes differ (subject, body type, lying position, start direction, seed)
is an error. Prints both counts, the indices only one solved, the exact two-sided McNemar p, how many end at the same
step with the same windows swept, and those that do not.
"""

from __future__ import annotations

import json
import sys

from task5_pair_records import mcnemar_exact

EPISODE_KEYS = ("s", "body", "lying", "d", "seed")


def lines(path: str, arm: str) -> dict[int, dict]:
    out = {}
    for text in open(path):
        line = json.loads(text)
        if line["arm"] == arm:
            out[line["i"]] = line
    return out


def main(base_path: str, base_arm: str, new_path: str, new_arm: str) -> None:
    a, b = lines(base_path, base_arm), lines(new_path, new_arm)
    keys = sorted(set(a) & set(b))
    for i in keys:
        if any(a[i][k] != b[i][k] for k in EPISODE_KEYS):
            raise SystemExit(f"layout index {i}: the episodes differ")
    only_a = [i for i in keys if a[i]["succ"] and not b[i]["succ"]]
    only_b = [i for i in keys if b[i]["succ"] and not a[i]["succ"]]
    def end(x: dict) -> tuple:
        return x["succ"], x["steps"], x["windows_swept"]

    moved = [(i, a[i]["s"], a[i]["steps"], b[i]["steps"], a[i]["windows_swept"], b[i]["windows_swept"]) for i in keys
             if end(a[i]) != end(b[i])]
    print(json.dumps({"base": base_arm, "new": new_arm, "episodes": len(keys),
                      "base_succ": sum(a[i]["succ"] for i in keys),
                      "new_succ": sum(b[i]["succ"] for i in keys), "base_only": only_a, "new_only": only_b,
                      "mcnemar_p": round(mcnemar_exact(len(only_a), len(only_b)), 4), "same": len(keys) - len(moved),
                      "differ (i, subject, steps base/new, windows base/new)": moved}))


if __name__ == "__main__":
    main(*sys.argv[1:5])
