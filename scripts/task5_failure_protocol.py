"""Write the task-5 failure-type validation protocol (issue 31) from the atlas tables and the failure screen.

    PYTHONPATH=. python scripts/task5_failure_protocol.py --atlas logs/ft5/atlas-slim/atlas.csv \
        --atlas logs/ft5/atlas-normal/atlas.csv --atlas logs/ft5/atlas-obese/atlas.csv \
        --screen logs/ft5/screen.jsonl --out scripts/task5_failure_validation.json

A (subject, body type) pair is kept when either

* **standard** (subject 102's kind): the atlas says the task-5 standard plane is not acceptable while an acceptable
  pose exists (``standard_ok`` false, ``acceptable`` true); or
* **over-count** (the paper protocol's learned failures): ``scripts/task5_failure_screen.py`` says the atlas window
  ends the learned survey (best view >= ``survey.LEARNED_GOOD_WINDOW``, the hilum located) on a view the criterion
  rejects while the learned share over-counts near-plane views (``over`` > 0), and the atlas says an acceptable pose
  exists.

At most ``--pairs-per-body`` pairs a body type are chosen (``choose``: the two kinds in turn, ascending ids), and each
body type runs ``--trials`` task-5 episodes cycling over its pairs (the three lying positions in turn, normal
breathing, the 8 start directions cycled, 90 s as the paper protocol; ``scenarios.protocol.model``: trial ``i`` takes
pair ``i % n`` and condition ``i % 3``, so with ``n`` prime to 3 a pair's episodes take the three conditions). Pairs
without an acceptable pose (twin defects) are left out.
Refuses protocol subjects.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from scenarios.protocol.atlas import read_rows

BODIES = ("slim", "normal", "obese")
CONDITIONS = [{"name": "nominal", "lying_position": "nominal", "breathing": "normal", "patient_shift_m": None},
              {"name": "lying_higher", "lying_position": "higher", "breathing": "normal", "patient_shift_m": None},
              {"name": "lying_lower", "lying_position": "lower", "breathing": "normal", "patient_shift_m": None}]


def truth(value) -> bool:
    return value is True or value == "True"


def select(atlas: dict, screen: list[dict]) -> dict[tuple[int, str], str]:
    """(subject, body) -> why it is kept (``standard`` or ``over-count``; the module docstring)."""
    kept: dict[tuple[int, str], str] = {}
    for (sid, body, task), row in atlas.items():
        if task == 5 and not truth(row["standard_ok"]) and truth(row["acceptable"]):
            kept[(sid, body)] = "standard"
    for line in screen:
        s, key = line["summary"], (int(line["subject"]), line["body"])
        row = atlas.get((*key, 5))
        if row is not None and truth(row["acceptable"]) and s["stops"] and not s["start_ok"] and s["over"] > 0:
            kept.setdefault(key, "over-count")
    return kept


def choose(kept: dict[tuple[int, str], str], per_body: int) -> dict[tuple[int, str], str]:
    """At most ``per_body`` pairs a body type: the over-count and the standard kind in turn (the paper protocol's
    failure type first), each in ascending subject id; one fewer where the count is a multiple of 3 (trial ``i`` takes
    pair ``i % n`` and condition ``i % 3``: with ``n`` prime to 3 a pair's episodes take every condition)."""
    out = {}
    for body in BODIES:
        kinds = [[k for k in sorted(kept) if k[1] == body and kept[k] == kind] for kind in ("over-count", "standard")]
        order = [k for pair in zip(*kinds) for k in pair]
        order += [k for kind in kinds for k in kind[len(order) // 2:]]
        n = min(per_body, len(order))
        n -= 1 if n % len(CONDITIONS) == 0 else 0  # a count prime to 3: each pair meets every lying position
        out.update({k: kept[k] for k in order[:n]})
    return out


def protocol(chosen: dict[tuple[int, str], str], trials: int, base_seed: int) -> dict:
    """The protocol file's object (``scenarios.protocol.model.Scenario.from_dict``): ``trials`` episodes a body type,
    cycling over its pairs (``choose``: each pair meets the three lying positions where ``trials`` is 3 times the
    largest count)."""
    subjects = {b: [sid for sid, body in sorted(chosen) if body == b] for b in BODIES}
    subjects = {b: ids for b, ids in subjects.items() if ids}
    why = {f"{sid}-{body}": chosen[(sid, body)] for sid, body in sorted(chosen)}
    return {"name": "task5-failure-validation",
            "description": "Issue 31: fresh subjects (549-648, never used for anything else) whose task 5 is the kind "
                           "the learned scanners fail on the paper protocol: the standard plane not acceptable while an "
                           "acceptable pose exists (subject 102's kind, 'standard') or the learned survey stopping on an "
                           "over-counted, part-shadowed atlas window ('over-count', scripts/task5_failure_screen.py). "
                           f"{trials} episodes a body type cycling over its pairs, the lying positions in turn, normal "
                           f"breathing, 90 s; written by scripts/task5_failure_protocol.py. Pairs: {json.dumps(why)}",
            "tasks": [5], "subjects": subjects, "trials_per_body_type": trials, "start_directions": list(range(8)),
            "conditions": CONDITIONS, "held_out": True, "base_seed": base_seed, "max_duration_s": 90.0,
            "force_setpoint_n": None}


def main() -> None:
    from scenarios.protocol.pools import refuse_protocol_subjects

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--atlas", action="append", type=Path, required=True, help="an atlas.csv or rows.jsonl")
    ap.add_argument("--screen", type=Path, required=True, help="scripts/task5_failure_screen.py's lines")
    ap.add_argument("--pairs-per-body", type=int, default=4)
    ap.add_argument("--trials", type=int, default=12, help="episodes a body type (a multiple of 3)")
    ap.add_argument("--base-seed", type=int, default=549000)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    atlas: dict = {}
    for path in args.atlas:
        atlas.update(read_rows(path))
    screen = [json.loads(t) for t in args.screen.read_text().splitlines() if t.strip()]
    kept = select(atlas, screen)
    refuse_protocol_subjects([s for s, _ in kept], "scripts/task5_failure_protocol.py")
    chosen = choose(kept, args.pairs_per_body)
    print(json.dumps({"kept": {f"{s}-{b}": k for (s, b), k in sorted(kept.items())},
                      "chosen": sorted(f"{s}-{b}" for s, b in chosen)}))
    out = protocol(chosen, args.trials, args.base_seed)
    args.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
