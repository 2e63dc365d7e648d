"""The equivalence of two sweeps of the same protocol and arms run on two stacks (issue 33's rule in place of bit
identity): per-episode success identical, per arm the means of mean force and hold RMSE within tolerances, and the
timesteps agreeing episode by episode without a shift.

    FORCEU_TICK=python   forceu compare --protocol quick --policies hybrid admittance --workers 1 --out A
    FORCEU_TICK=compiled forceu compare --protocol quick --policies hybrid admittance --workers 1 --out B
    python -m scenarios.report.equivalence A B          # the table; exit 1 when it does not hold

Tolerances (:data:`TOLERANCES`): per arm, the mean over its episodes of the mean contact force and of the hold
RMSE within ±0.05 N; the timesteps of ≥ 95 % of the episodes that succeed on both stacks within ±2 % of each other,
and no shift between the stacks (the exact two-sided sign test over the episodes whose timesteps differ, p > 0.05).
The mean timesteps are reported, not judged: a task-5 survey can take another successful branch when the last
bits change (546 against 384 steps in one quick-protocol episode), and one such flip moves an arm's mean by
several per cent while the other episodes agree to the step. The largest per-episode differences are reported.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from twin.errors import ForceuError

TOLERANCES = {"force_mean_n": 0.05, "force_hold_rmse_n": 0.05, "timesteps_rel": 0.02, "timesteps_agree_frac": 0.95,
              "timesteps_shift_p": 0.05}


def sign_test_p(differences: list[float]) -> float:
    """Exact two-sided sign test of paired differences (zeros dropped): the chance, with no shift, of a split at
    least as uneven as this one; 1.0 without non-zero differences."""
    signs = [d > 0 for d in differences if d != 0]
    n, k = len(signs), sum(signs)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(k, n - k) + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def _timesteps_row(ta: list[float], tb: list[float], both_ok: list[bool], tolerances: dict[str, float]) -> dict:
    """The timesteps' figures of one arm (means over every episode) and whether their rule holds (over the
    episodes that succeed on both sides, ``both_ok``)."""
    both = [(x, y) for x, y, ok in zip(ta, tb, both_ok) if ok and math.isfinite(x) and math.isfinite(y)]
    agree = [abs(y - x) <= tolerances["timesteps_rel"] * x for x, y in both]
    row = {"timesteps_a": _mean(ta), "timesteps_b": _mean(tb),
           "timesteps_max_episode_diff": max((abs(y - x) for x, y in zip(ta, tb) if math.isfinite(x - y)),
                                             default=0.0),
           "timesteps_identical": sum(x == y for x, y in zip(ta, tb)),
           "timesteps_agree_frac": sum(agree) / len(agree) if agree else 1.0,
           "timesteps_shift_p": sign_test_p([y - x for x, y in both])}
    row["timesteps_rel_diff"] = row["timesteps_b"] / row["timesteps_a"] - 1.0 if row["timesteps_a"] else 0.0
    row["timesteps_hold"] = bool(row["timesteps_agree_frac"] >= tolerances["timesteps_agree_frac"]
                                 and row["timesteps_shift_p"] > tolerances["timesteps_shift_p"])
    return row


def load_records(sweep_dir: str | Path) -> dict[str, dict]:
    """The episode records of a sweep directory, by key (``arm/episode_id``).

    Raises:
        ForceuError: the directory holds no ``episodes/*/*.json``.
    """
    records = {}
    for path in sorted(Path(sweep_dir).glob("episodes/*/*.json")):
        record = json.loads(path.read_text())
        records[record["key"]] = record
    if not records:
        raise ForceuError(f"{sweep_dir}: no episode records (episodes/*/*.json); is it a sweep's --out directory?")
    return records


def _mean(values: list[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _timesteps(record: dict) -> float:
    m = record["metrics"]
    return float(m["timesteps"] if m.get("timesteps") is not None else m.get("timesteps_run", math.nan))


def compare_sweeps(dir_a: str | Path, dir_b: str | Path, tolerances: dict[str, float] = TOLERANCES) -> dict[str, Any]:
    """Per arm: episodes, successes on each side, episodes whose success differs, the arm means of mean force,
    hold RMSE and timesteps on each side with their differences, the largest per-episode differences, and
    whether the rule holds (``holds``, also overall).

    Raises:
        ForceuError: the two sweeps do not hold the same episodes.
    """
    a, b = load_records(dir_a), load_records(dir_b)
    if set(a) != set(b):
        only = sorted(set(a) ^ set(b))
        raise ForceuError(f"the sweeps hold different episodes ({len(only)} in one only, e.g. {only[0]}); "
                          "run the same protocol and arms in both")
    arms: dict[str, Any] = {}
    for arm in sorted({r["arm"] for r in a.values()}):
        keys = sorted(k for k, r in a.items() if r["arm"] == arm)
        row: dict[str, Any] = {"episodes": len(keys), "success_a": sum(a[k]["success"] for k in keys),
                               "success_b": sum(b[k]["success"] for k in keys),
                               "success_differs": [k for k in keys if a[k]["success"] != b[k]["success"]]}
        holds = not row["success_differs"]
        for metric in ("force_mean_n", "force_hold_rmse_n"):
            va, vb = [a[k]["metrics"].get(metric) for k in keys], [b[k]["metrics"].get(metric) for k in keys]
            row[f"{metric}_a"], row[f"{metric}_b"] = _mean(va), _mean(vb)
            row[f"{metric}_diff"] = row[f"{metric}_b"] - row[f"{metric}_a"]
            pairs = [abs(y - x) for x, y in zip(va, vb) if x is not None and y is not None]
            row[f"{metric}_max_episode_diff"] = max(pairs) if pairs else 0.0
            holds &= abs(row[f"{metric}_diff"]) <= tolerances[metric]
        row.update(_timesteps_row([_timesteps(a[k]) for k in keys], [_timesteps(b[k]) for k in keys],
                                  [a[k]["success"] and b[k]["success"] for k in keys], tolerances))
        row["holds"] = bool(holds and row["timesteps_hold"])
        arms[arm] = row
    return {"tolerances": dict(tolerances), "arms": arms, "holds": all(r["holds"] for r in arms.values())}


def markdown(result: dict[str, Any]) -> str:
    """The comparison as a Markdown table (A = the first sweep, B = the second)."""
    lines = ["| arm | episodes | success A / B | success differs | mean force A / B [N] | hold RMSE A / B [N] | "
             "timesteps A / B (identical) | steps within ±2 % | shift p | largest episode diff: force, hold, steps | "
             "holds |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for arm, r in result["arms"].items():
        lines.append(
            f"| {arm} | {r['episodes']} | {r['success_a']} / {r['success_b']} | {len(r['success_differs'])} | "
            f"{r['force_mean_n_a']:.3f} / {r['force_mean_n_b']:.3f} | "
            f"{r['force_hold_rmse_n_a']:.3f} / {r['force_hold_rmse_n_b']:.3f} | "
            f"{r['timesteps_a']:.1f} / {r['timesteps_b']:.1f} ({r['timesteps_identical']}) | "
            f"{100 * r['timesteps_agree_frac']:.1f} % | {r['timesteps_shift_p']:.2g} | "
            f"{r['force_mean_n_max_episode_diff']:.3f} N, {r['force_hold_rmse_n_max_episode_diff']:.3f} N, "
            f"{r['timesteps_max_episode_diff']:.0f} | {'yes' if r['holds'] else 'no'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m scenarios.report.equivalence A B [--json]``: print the table; exit 1 when the rule fails."""
    parser = argparse.ArgumentParser(prog="python -m scenarios.report.equivalence", description=__doc__.split("\n")[0])
    parser.add_argument("sweep_a")
    parser.add_argument("sweep_b")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        result = compare_sweeps(args.sweep_a, args.sweep_b)
    except ForceuError as exc:
        print(f"equivalence: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=1) if args.json else markdown(result))
    return 0 if result["holds"] else 1


if __name__ == "__main__":
    sys.exit(main())
