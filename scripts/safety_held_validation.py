"""Paired classical episodes with the held-force governor on and off, on validation-pool subjects (issue 35: is
there any loss before it is switched on by default?). Each (arm, task, subject) runs twice, governor off and on, at
the same seed, start direction and breathing; a JSON line per pair goes to ``--out`` as it finishes (``--resume``
skips the pairs there). The summary: successes on/off, the discordant pairs, steps, and the force figures.

    python scripts/safety_held_validation.py --out logs/held-validation.jsonl --tasks 3,5 \\
        --policies hybrid admittance --subjects 10-19

Subjects 10-19 and 160-199 are the validation pool (docs/design.md, "Subject ids"); protocol subjects are refused.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from result_lines import ResultLines
from scenarios.protocol.collection import parse_index_list
from scenarios.protocol.pools import SubjectPoolError, refuse_protocol_subjects


def one(policy_name: str, task: int, subject: int, held: bool) -> dict:
    """One episode's figures (seed = subject, start direction = subject mod 8, normal breathing, 40 s)."""
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    policy = make_policy(policy_name)
    t0 = time.process_time()
    m = run_episode(policy, EpisodeSpec(task=task, subject=subject, seed=subject, start_direction=subject % 8,
                                        held_force=held), controller=policy.controller).metrics
    keys = ("success", "timesteps", "stop_reason", "protective_stops", "force_mean_n", "force_in_band_frac",
            "force_hold_rmse_n", "force_hold_rmse_effective_n", "force_setpoint_effective_mean_n",
            "contact_force_peak_n")
    out = {k: m[k] for k in keys}
    out["held_force_events"] = m["interventions"].get("held_force", 0)
    out["cpu_s"] = round(time.process_time() - t0, 1)
    return out


def summary(rows: list[dict]) -> dict:
    """Per (policy, task): successes off / on, pairs where only one succeeded, and the mean figures."""
    out: dict = {}
    for key in sorted({(r["policy"], r["task"]) for r in rows}):
        cell = [r for r in rows if (r["policy"], r["task"]) == key]
        mean = lambda side, k: (sum(r[side][k] for r in cell if r[side][k] is not None)  # noqa: E731
                                / max(1, sum(r[side][k] is not None for r in cell)))
        out[f"{key[0]} task {key[1]}"] = {
            "pairs": len(cell), "success_off": sum(r["off"]["success"] for r in cell),
            "success_on": sum(r["on"]["success"] for r in cell),
            "only_off": [r["subject"] for r in cell if r["off"]["success"] and not r["on"]["success"]],
            "only_on": [r["subject"] for r in cell if r["on"]["success"] and not r["off"]["success"]],
            **{f"{k}_{side}": round(mean(side, k), 3) for k in ("timesteps", "force_mean_n", "contact_force_peak_n",
                                                                  "force_hold_rmse_effective_n")
               for side in ("off", "on")},
            "effective_setpoint_on": round(mean("on", "force_setpoint_effective_mean_n"), 3),
            "protective_stops": [sum(r[side]["protective_stops"] for r in cell) for side in ("off", "on")]}
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the pairs not yet in ``--out``, then print the summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--policies", nargs="+", default=["hybrid", "admittance"])
    ap.add_argument("--tasks", default="3,5")
    ap.add_argument("--subjects", default="10-19")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    subjects = parse_index_list(args.subjects)
    try:  # the shared rule (every built-in protocol's subjects), not a copy of its list
        refuse_protocol_subjects(subjects, "scripts/safety_held_validation.py --subjects")
    except SubjectPoolError as exc:
        ap.error(str(exc))
    lines = ResultLines(args.out, key=lambda r: (r["policy"], r["task"], r["subject"]), resume=args.resume)
    for task in parse_index_list(args.tasks):
        for subject in subjects:
            for name in args.policies:
                if (name, task, subject) in lines.done:
                    continue
                row = {"policy": name, "task": task, "subject": subject,
                       "off": one(name, task, subject, False), "on": one(name, task, subject, True)}
                lines.append(row)
                print(f"{name} task {task} subject {subject}: off {row['off']['success']} "
                      f"on {row['on']['success']}", flush=True)
    print(json.dumps(summary(lines.rows), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
