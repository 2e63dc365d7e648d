"""The final fits against the shipped model's record per task, body type and lying position, tasks 1-4 included
(issue 32; docs/results/final-fit/, "Tasks 1-4").

Reads the shipped model's selection record (noise seed 0: outcomes, peak force, in-band share per layout index) and
each candidate's paired runs (``--candidate NAME=PATH,PATH``: lines of scripts/survey_finetune_paired.py, e.g. its
tasks 1-4 file and its task-5 file, merged; an index in two files is refused). On the layout indices every candidate
finished it prints, per group (all, tasks 1-4, each task, and within tasks 1-4 each body type and lying
position): episodes, each model's solved count, the candidate's gains and losses with the exact McNemar p, the peak
force and the mean share of contact time in 3-8 N of both, and the candidate's protective stops (a stop reason other
than ``success`` and ``time_limit``; the record keeps no stop reasons). Then the declared rule on tasks 1-4: a
candidate *loses* them with more losses than gains and p < ``--alpha``. Runs nothing (seconds of CPU).

    python scripts/final_fit_tasks.py --record REC \\
        --candidate plain=docs/results/final-fit/plain-t14-seed0-avx2.jsonl,docs/results/final-fit/plain-seed0-avx2.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [p for p in (str(ROOT), str(ROOT / "scripts")) if p not in sys.path]  # the packages, paired_redraws
import paired_redraws as redraws  # noqa: E402

ENDS = ("success", "time_limit")  # an episode's normal ends; any other stop reason is a protective stop


def merged(paths: list[Path]) -> dict[int, dict]:
    """One candidate's lines by layout index over its files (an index in two files refused)."""
    out: dict[int, dict] = {}
    for path in paths:
        for i, line in redraws.read_lines(path).items():
            if i in out:
                raise SystemExit(f"final_fit_tasks: layout index {i} is in two of {[str(p) for p in paths]}")
            out[i] = line
    return out


def groups(record: dict, common: list[int]) -> list[tuple[str, list[int]]]:
    """(name, layout indices) of the module docstring's groups, empty ones left out."""
    task = record["episode_tasks"]
    t14 = [i for i in common if task[i] != 5]
    out = [("all", common), ("tasks 1-4", t14)]
    out += [(f"task {t}", [i for i in common if task[i] == t]) for t in sorted({task[i] for i in common})]
    for key in ("episode_bodies", "episode_lying"):
        out += [(f"tasks 1-4, {v}", [i for i in t14 if record[key][i] == v]) for v in sorted({record[key][i] for i in t14})]
    return [(name, members) for name, members in out if members]


def row(record: dict, lines: dict[int, dict], members: list[int]) -> dict:
    """One group's figures for one candidate against the record."""
    shipped = [bool(record["outcomes"][i]) for i in members]
    got = [bool(lines[i]["success"]) for i in members]
    gains = sum(a and not b for a, b in zip(got, shipped))
    losses = sum(b and not a for a, b in zip(got, shipped))
    stops = [lines[i]["stop_reason"] for i in members if lines[i]["stop_reason"] not in ENDS]
    return {"episodes": len(members), "shipped": sum(shipped), "candidate": sum(got), "gains": gains,
            "losses": losses, "mcnemar_p": redraws.exact_mcnemar(gains, losses),
            "candidate_peak_n": max(lines[i]["force_peak_n"] for i in members),
            "shipped_peak_n": max(record["force_peak_n"][i] for i in members),
            "candidate_in_band": sum(lines[i]["force_in_band_frac"] for i in members) / len(members),
            "shipped_in_band": sum(record["force_in_band_frac"][i] for i in members) / len(members),
            "stops": len(stops), "stop_reasons": sorted(set(stops))}


def tabulate(record: dict, candidates: dict[str, dict[int, dict]], alpha: float) -> dict:
    """Every group's rows per candidate, and the rule on tasks 1-4 (losses > gains and p < alpha: loses)."""
    common = sorted(set.intersection(*(set(c) for c in candidates.values())))
    table = {name: {g: row(record, lines, members) for g, members in groups(record, common)}
             for name, lines in candidates.items()}
    rule = {}
    for name, rows in table.items():
        t14 = rows.get("tasks 1-4")
        rule[name] = None if t14 is None else t14["losses"] > t14["gains"] and t14["mcnemar_p"] < alpha
    return {"episodes": len(common), "alpha": alpha, "groups": table, "loses_tasks_1_4": rule}


def render(result: dict) -> str:
    """Markdown: one table per candidate, then the rule."""
    out = [f"{result['episodes']} layout episodes every candidate finished"]
    for name, rows in result["groups"].items():
        out += ["", f"**{name}** against the shipped record", "",
                "| episodes | n | shipped | candidate | gains / losses (exact McNemar p) | peak force, shipped / "
                "candidate [N] | contact time in 3-8 N, shipped / candidate | candidate's stops |",
                "|---|---|---|---|---|---|---|---|"]
        out += [f"| {g} | {r['episodes']} | {r['shipped']} | {r['candidate']} | {r['gains']} / {r['losses']} "
                f"({r['mcnemar_p']:.2g}) | {r['shipped_peak_n']:.1f} / {r['candidate_peak_n']:.1f} | "
                f"{r['shipped_in_band']:.3f} / {r['candidate_in_band']:.3f} | "
                f"{r['stops']}{' (' + ', '.join(r['stop_reasons']) + ')' if r['stops'] else ''} |"
                for g, r in rows.items()]
    out.append("")
    for name, loses in result["loses_tasks_1_4"].items():
        verdict = "no tasks 1-4 episode" if loses is None else ("loses" if loses else "does not lose")
        out.append(f"{name}: {verdict} tasks 1-4 (more losses than gains and exact McNemar p < {result['alpha']})")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Print the tables (``--json``: the numbers); returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--record", required=True, help="the shipped model's selection outcome file (noise seed 0)")
    p.add_argument("--candidate", action="append", required=True, metavar="NAME=PATH,PATH",
                   help="a candidate's paired runs of one noise seed, its files merged")
    p.add_argument("--alpha", type=float, default=0.05, help="the declared McNemar p")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    candidates = {}
    for item in args.candidate:
        name, paths = redraws.group(item)
        candidates[name] = merged([Path(path) for path in paths])
    result = tabulate(json.loads(Path(args.record).read_text()), candidates, args.alpha)
    print(json.dumps(result, indent=1) if args.json else render(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
