"""Write a task-5 validation protocol of the tilt kind (issue 31): fresh (subject, body type) pairs whose left kidney's
axis lies farthest from the atlas's (the atlas plane's normal), where the learned scanners' search, bounded to 3° of
the atlas's tilt, ends past the criterion's 10° (validation subject 194 as obese: 9.8° between the axes, 11.7° at the
end).

    PYTHONPATH=. python scripts/task5_tilt_protocol.py 649-698 --pairs-per-body 4 --out scripts/task5_tilt_validation.json

Per body type the ``--pairs-per-body`` pairs with the largest angle (truth, read to choose the set only), one task-5
episode each (trial ``i`` takes pair ``i`` and the lying position ``i % 3``, the 8 start directions cycled), normal
breathing, 90 s as the paper protocol. Refuses protocol subjects.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

BODIES = ("slim", "normal", "obese")
PROTOCOL_SUBJECTS = set(range(101, 104)) | set(range(200, 245))
CONDITIONS = [{"name": "nominal", "lying_position": "nominal", "breathing": "normal", "patient_shift_m": None},
              {"name": "lying_higher", "lying_position": "higher", "breathing": "normal", "patient_shift_m": None},
              {"name": "lying_lower", "lying_position": "lower", "breathing": "normal", "patient_shift_m": None}]


def parse_ids(text: str) -> list[int]:
    """``649-698`` or ``649,651,660-670`` as a sorted list of ids (``forceu atlas --subjects``'s reading)."""
    from scenarios.protocol.collection import parse_index_list

    return parse_index_list(text, what="subject")


def axis_angles(ids: list[int], body: str) -> list[tuple[float, int]]:
    """(angle [deg] between the subject's kidney axis and the atlas plane's normal, id), largest first."""
    from twin.anatomy.subjects import make_subject
    from twin.views import atlas_plane

    n = atlas_plane(5, body).T_torso_probe[:3, 1]
    out = []
    for sid in ids:
        e = make_subject(sid, body).anatomy.landmarks["left_kidney_axis"]
        out.append((math.degrees(math.acos(min(1.0, abs(float(e @ n))))), sid))
    return sorted(out, reverse=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ids", help="fresh subject ids, e.g. 649-698")
    parser.add_argument("--pairs-per-body", type=int, default=4)
    parser.add_argument("--base-seed", type=int, default=649000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    ids = parse_ids(args.ids)
    if PROTOCOL_SUBJECTS & set(ids):
        raise SystemExit(f"protocol subjects among the ids: {sorted(PROTOCOL_SUBJECTS & set(ids))}")
    chosen = {body: axis_angles(ids, body)[:args.pairs_per_body] for body in BODIES}
    pairs = {f"{sid}-{body}": round(angle, 1) for body in BODIES for angle, sid in chosen[body]}
    protocol = {
        "name": "task5-tilt-validation",
        "description": "Issue 31: fresh subjects whose left kidney's axis lies farthest from the atlas plane's normal "
                       "(the tilt kind of the learned scanners' task-5 failures), one episode a pair, the lying "
                       "positions in turn, normal breathing, 90 s; written by scripts/task5_tilt_protocol.py. Pairs "
                       f"(angle to the atlas, deg): {json.dumps(pairs)}",
        "tasks": [5],
        "subjects": {body: [sid for _, sid in chosen[body]] for body in BODIES},
        "trials_per_body_type": args.pairs_per_body,
        "start_directions": list(range(8)),
        "conditions": CONDITIONS,
        "held_out": True,
        "base_seed": args.base_seed,
        "max_duration_s": 90.0,
        "force_setpoint_n": None,
    }
    Path(args.out).write_text(json.dumps(protocol, indent=2) + "\n")
    print(json.dumps(pairs))


if __name__ == "__main__":
    main()
