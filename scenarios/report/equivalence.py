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

Success: a classical arm's per-episode success agrees on at least ``success_agree_frac`` of its episodes (1.0, every
episode, by default: the quick protocol; ``--success-agree 0.97`` for the paper protocol's 450 classical episodes).
A learned arm (label ``vla:...``) is judged by its success alone, as a rate: the paired exact McNemar test finds no
difference (p > 0.2, or no discordant episode) and the rates are within 3 points; its force and timesteps are
reported, not judged. ``--common`` compares the episodes both sweeps hold (a subset re-run against a whole recorded
sweep) and says how many each side holds alone.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from scenarios.report.paired import mcnemar_exact
from twin.errors import ForceuError

TOLERANCES = {"force_mean_n": 0.05, "force_hold_rmse_n": 0.05, "timesteps_rel": 0.02, "timesteps_agree_frac": 0.95,
              "timesteps_shift_p": 0.05, "success_agree_frac": 1.0, "vla_mcnemar_p": 0.2, "vla_success_pts": 3.0}
LEARNED_PREFIX = "vla:"  # arms judged by their success rate (issue 33's rule for the VLA arms)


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


def _success_row(a: list[bool], b: list[bool], learned: bool, tolerances: dict[str, float]) -> dict:
    """The success figures of one arm's paired episodes and whether its rule holds: the per-episode agreement
    (classical) or the exact McNemar test and the rates' difference (learned)."""
    a_only = sum(x and not y for x, y in zip(a, b))
    b_only = sum(y and not x for x, y in zip(a, b))
    n = len(a)
    row = {"success_agree_frac": (n - a_only - b_only) / n if n else 1.0, "success_a_only": a_only,
           "success_b_only": b_only, "success_pts_diff": 100.0 * (b_only - a_only) / n if n else 0.0,
           "success_mcnemar_p": mcnemar_exact(a_only, b_only)}
    if learned:
        p = row["success_mcnemar_p"]
        row["success_hold"] = bool((p is None or p > tolerances["vla_mcnemar_p"])
                                   and abs(row["success_pts_diff"]) <= tolerances["vla_success_pts"])
    else:
        row["success_hold"] = bool(row["success_agree_frac"] >= tolerances["success_agree_frac"] - 1e-12)
    return row


def _paired_keys(a: dict[str, dict], b: dict[str, dict], common: bool) -> tuple[list[str], dict[str, int]]:
    keys = sorted(set(a) & set(b))
    only = {"only_a": len(set(a) - set(b)), "only_b": len(set(b) - set(a))}
    if (only["only_a"] or only["only_b"]) and not common:
        first = sorted(set(a) ^ set(b))[0]
        raise ForceuError(f"the sweeps hold different episodes ({only['only_a'] + only['only_b']} in one only, e.g. "
                          f"{first}); run the same protocol and arms in both, or compare the common ones (--common)")
    if not keys:
        raise ForceuError("the sweeps hold no episode in common")
    return keys, only


def compare_sweeps(dir_a: str | Path, dir_b: str | Path, tolerances: dict[str, float] = TOLERANCES,
                   common: bool = False) -> dict[str, Any]:
    """Per arm: episodes, successes on each side, episodes whose success differs, the success agreement and its
    McNemar test, the arm means of mean force, hold RMSE and timesteps on each side with their differences, the
    largest per-episode differences, and whether the rule holds (``holds``, also overall).

    Args:
        common: compare the episodes both sweeps hold (else they must hold the same ones).

    Raises:
        ForceuError: the two sweeps do not hold the same episodes (none in common with ``common``).
    """
    a, b = load_records(dir_a), load_records(dir_b)
    all_keys, only = _paired_keys(a, b, common)
    tolerances = {**TOLERANCES, **tolerances}
    arms: dict[str, Any] = {}
    for arm in sorted({a[k]["arm"] for k in all_keys}):
        keys = [k for k in all_keys if a[k]["arm"] == arm]
        learned = arm.startswith(LEARNED_PREFIX)
        row: dict[str, Any] = {"episodes": len(keys), "judged_as": "learned" if learned else "classical",
                               "success_a": sum(a[k]["success"] for k in keys),
                               "success_b": sum(b[k]["success"] for k in keys),
                               "success_differs": [k for k in keys if a[k]["success"] != b[k]["success"]]}
        row.update(_success_row([a[k]["success"] for k in keys], [b[k]["success"] for k in keys], learned,
                                tolerances))
        holds = row["success_hold"]
        for metric in ("force_mean_n", "force_hold_rmse_n"):
            va, vb = [a[k]["metrics"].get(metric) for k in keys], [b[k]["metrics"].get(metric) for k in keys]
            row[f"{metric}_a"], row[f"{metric}_b"] = _mean(va), _mean(vb)
            row[f"{metric}_diff"] = row[f"{metric}_b"] - row[f"{metric}_a"]
            pairs = [abs(y - x) for x, y in zip(va, vb) if x is not None and y is not None]
            row[f"{metric}_max_episode_diff"] = max(pairs) if pairs else 0.0
            holds &= learned or abs(row[f"{metric}_diff"]) <= tolerances[metric]  # a NaN mean fails
        row.update(_timesteps_row([_timesteps(a[k]) for k in keys], [_timesteps(b[k]) for k in keys],
                                  [a[k]["success"] and b[k]["success"] for k in keys], tolerances))
        row["holds"] = bool(holds and (learned or row["timesteps_hold"]))
        arms[arm] = row
    return {"tolerances": dict(tolerances), "episodes_only_a": only["only_a"], "episodes_only_b": only["only_b"],
            "arms": arms, "holds": all(r["holds"] for r in arms.values())}


def _p(value: float | None) -> str:
    return "–" if value is None else f"{value:.2g}"


def markdown(result: dict[str, Any]) -> str:
    """The comparison as a Markdown table (A = the first sweep, B = the second; a learned arm's force and
    timesteps in parentheses: reported, not judged)."""
    lines = ["| arm | episodes | success A / B | success differs (A only, B only) | agree | McNemar p | "
             "mean force A / B [N] | hold RMSE A / B [N] | timesteps A / B (identical) | steps within ±2 % | shift p | "
             "largest episode diff: force, hold, steps | holds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for arm, r in result["arms"].items():
        lines.append(
            f"| {arm} | {r['episodes']} | {r['success_a']} / {r['success_b']} | {len(r['success_differs'])} "
            f"({r['success_a_only']}, {r['success_b_only']}) | {100 * r['success_agree_frac']:.1f} % | "
            f"{_p(r['success_mcnemar_p'])} | "
            f"{r['force_mean_n_a']:.3f} / {r['force_mean_n_b']:.3f} | "
            f"{r['force_hold_rmse_n_a']:.3f} / {r['force_hold_rmse_n_b']:.3f} | "
            f"{r['timesteps_a']:.1f} / {r['timesteps_b']:.1f} ({r['timesteps_identical']}) | "
            f"{100 * r['timesteps_agree_frac']:.1f} % | {r['timesteps_shift_p']:.2g} | "
            f"{r['force_mean_n_max_episode_diff']:.3f} N, {r['force_hold_rmse_n_max_episode_diff']:.3f} N, "
            f"{r['timesteps_max_episode_diff']:.0f} | {'yes' if r['holds'] else 'no'} |")
    if result.get("episodes_only_a") or result.get("episodes_only_b"):
        lines.append(f"\nCompared the episodes both hold; A alone holds {result['episodes_only_a']}, "
                     f"B alone {result['episodes_only_b']}.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m scenarios.report.equivalence A B [--common] [--success-agree F] [--json]``: print the table;
    exit 1 when the rule fails, 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m scenarios.report.equivalence", description=__doc__.split("\n")[0])
    parser.add_argument("sweep_a")
    parser.add_argument("sweep_b")
    parser.add_argument("--common", action="store_true", help="compare the episodes both sweeps hold")
    parser.add_argument("--success-agree", type=float, default=TOLERANCES["success_agree_frac"], metavar="F",
                        help="share of a classical arm's episodes whose success must agree (default 1.0; the paper "
                             "protocol's rule: 0.97)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        if not 0.0 <= args.success_agree <= 1.0:  # NaN fails too
            raise ForceuError(f"--success-agree {args.success_agree} is not a share; valid: 0.0 to 1.0")
        result = compare_sweeps(args.sweep_a, args.sweep_b, {"success_agree_frac": args.success_agree},
                                common=args.common)
    except ForceuError as exc:
        print(f"equivalence: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=1) if args.json else markdown(result))
    return 0 if result["holds"] else 1


if __name__ == "__main__":
    sys.exit(main())
