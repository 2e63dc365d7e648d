"""Several runs of a selection layout's episodes against one recorded model: how many outcomes each run changes.

A paired run (scripts/survey_finetune_paired.py) compares one candidate with a recorded model. Whether a candidate's
discordant episodes say more than chance needs the same count for runs that change nothing but the draw: the recorded
model again with another noise seed (``vla:PATH?seed=1``). This reads the record (a selection's ``<model>.json``) and
any number of paired runs' JSON lines (``NAME=PATH``), keeps the layout indices every run finished, and prints, per
run, its successes, its gains and losses against the record with the exact McNemar p, then the runs' discordance
with each other and how many episodes the record and the runs named with ``--redraws`` all solve, none solves, or
split, and how many exactly k of those draws solve. Runs nothing (seconds of CPU).

    python scripts/paired_redraws.py \\
        --record docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json \\
        seed1=docs/results/noise-seed/shipped-seed1.jsonl seed2=docs/results/noise-seed/shipped-seed2.jsonl \\
        view-input=docs/results/view-input/paired-avx2.jsonl --redraws seed1 seed2
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import combinations
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def exact_mcnemar(gains: int, losses: int) -> float:
    """Two-sided exact McNemar p of ``gains`` against ``losses`` discordant pairs
    (``scenarios.report.paired.mcnemar_exact``; 1.0 with none, where it says None)."""
    from scenarios.report.paired import mcnemar_exact

    p = mcnemar_exact(gains, losses)
    return 1.0 if p is None else p


def read_run(path: Path) -> dict[int, bool]:
    """A paired run's {layout index: success}; a line cut by a kill is skipped, a repeated index refused."""
    out: dict[int, bool] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue
        if item["index"] in out:
            raise SystemExit(f"paired_redraws: {path} line {number} repeats layout index {item['index']}")
        out[int(item["index"])] = bool(item["success"])
    return out


def compare(record: list, runs: dict[str, dict[int, bool]], redraws: list[str]) -> dict:
    """The table's numbers on the indices every run finished (``record``: the record's outcomes by index)."""
    unknown = [name for name in redraws if name not in runs]
    if unknown:
        raise SystemExit(f"paired_redraws: --redraws names {unknown}, not among the runs {sorted(runs)}")
    common = sorted(set.intersection(*(set(r) for r in runs.values()))) if runs else []
    if not common:
        raise SystemExit("paired_redraws: the runs have no finished episode in common")
    base = {i: bool(record[i]) for i in common}
    rows = {"record": {"solved": sum(base.values())}}
    for name, run in runs.items():
        gains = sum(run[i] and not base[i] for i in common)
        losses = sum(base[i] and not run[i] for i in common)
        rows[name] = {"solved": sum(run[i] for i in common), "gains": gains, "losses": losses,
                      "mcnemar_p": exact_mcnemar(gains, losses)}
    pairs = {f"{a} / {b}": sum(runs[a][i] != runs[b][i] for i in common) for a, b in combinations(runs, 2)}
    draws = [base] + [runs[name] for name in redraws]
    counts = [sum(d[i] for d in draws) for i in common]
    split = {"all": counts.count(len(draws)), "none": counts.count(0),
             "split": sum(0 < c < len(draws) for c in counts)}
    solved_by = {k: counts.count(k) for k in range(len(draws) + 1)}  # episodes solved by exactly k of the draws
    return {"episodes": len(common), "rows": rows, "discordant_pairs": pairs, "record_and_redraws": split,
            "solved_by_k_draws": solved_by}


def render(result: dict) -> str:
    """The result as a markdown table and two lines."""
    lines = [f"{result['episodes']} episodes every run finished", "",
             "| run | solved | gains | losses | exact McNemar p |", "|---|---|---|---|---|"]
    for name, row in result["rows"].items():
        if name == "record":
            lines.append(f"| the record | {row['solved']} | | | |")
        else:
            lines.append(f"| {name} | {row['solved']} | {row['gains']} | {row['losses']} | {row['mcnemar_p']:.2f} |")
    lines += ["", "discordant between runs: " + ", ".join(f"{k} {v}" for k, v in result["discordant_pairs"].items()),
              "the record and the redraws: solved by all {all}, by none {none}, split {split}".format(
                  **result["record_and_redraws"]),
              "episodes solved by k of the draws: " + ", ".join(f"k={k} {n}"
                                                                for k, n in result["solved_by_k_draws"].items())]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the table (``--json``: the numbers); returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--record", required=True, help="the recorded model's selection outcome file (<model>.json)")
    p.add_argument("runs", nargs="+", metavar="NAME=PATH", help="paired runs' JSON lines")
    p.add_argument("--redraws", nargs="*", default=[], help="the runs that are the recorded model redrawn")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    runs = {}
    for item in args.runs:
        name, sep, path = item.partition("=")
        if not sep or not name or not Path(path).is_file():
            raise SystemExit(f"paired_redraws: {item!r} is not NAME=PATH of an existing file")
        runs[name] = read_run(Path(path))
    record = json.loads(Path(args.record).read_text())["outcomes"]
    result = compare(record, runs, args.redraws)
    print(json.dumps(result, indent=1) if args.json else render(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
