"""Several runs of a selection layout's episodes against one recorded model: how many outcomes each run changes.

A paired run (scripts/survey_finetune_paired.py) compares one candidate with a recorded model. Whether a candidate's
discordant episodes say more than chance needs the same count for runs that change nothing but the draw: the recorded
model again with another noise seed (``vla:PATH?seed=1``). This reads the record (a selection's ``<model>.json``) and
any number of paired runs' JSON lines (``NAME=PATH``), keeps the layout indices every run finished, and prints, per
run, its successes, its gains and losses against the record with the exact McNemar p, then the runs' discordance
with each other and how many episodes the record and the runs named with ``--redraws`` all solve, none solves, or
split, and how many exactly k of those draws solve. Runs nothing (seconds of CPU).

``--mean-vs-mean NAME=RUN,RUN,...`` (repeatable) compares a candidate's draws with the recorded model's, per episode:
the candidate's success rate over the runs it names (e.g. its noise seeds 0 and 1) against the record's and the
``--redraws``' rate (e.g. five draws), their sums over the episodes (the mean solved), the episodes each does better
on, the episode-level sign-flip p of the differences (``scenarios.report.clustered.sign_flip_p``: an episode is one
cluster, however many draws it has) and the exact within-episode permutation p (each episode's draws exchanged
between the two models at random, the counts per model kept: no assumption that a difference of rates over unequal
numbers of draws is symmetric).

    python scripts/paired_redraws.py \\
        --record docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json \\
        seed1=docs/results/noise-seed/shipped-seed1.jsonl seed2=docs/results/noise-seed/shipped-seed2.jsonl \\
        view-input=docs/results/view-input/paired-avx2.jsonl --redraws seed1 seed2
    python scripts/paired_redraws.py --record REC seed1=... seed2=... seed3=... seed4=... \
        plain0=docs/results/final-fit/plain-seed0-avx2.jsonl plain1=docs/results/final-fit/plain-seed1-avx2.jsonl \
        --redraws seed1 seed2 seed3 seed4 --mean-vs-mean plain=plain0,plain1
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


def read_lines(path: Path) -> dict[int, dict]:
    """A paired run's lines by layout index; a line cut by a kill is skipped, a repeated index refused."""
    out: dict[int, dict] = {}
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue
        if item["index"] in out:
            raise SystemExit(f"paired_redraws: {path} line {number} repeats layout index {item['index']}")
        out[int(item["index"])] = item
    return out


def read_run(path: Path) -> dict[int, bool]:
    """A paired run's {layout index: success} (:func:`read_lines`)."""
    return {i: bool(item["success"]) for i, item in read_lines(path).items()}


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


def permutation_p(wins: list[int], draws: int, old_wins: list[int], old_draws: int) -> float:
    """Exact two-sided p of T = sum over episodes of (wins/draws - old_wins/old_draws) when each episode's
    draws + old_draws outcomes are dealt to the two models at random (the candidate's successes hypergeometric,
    given the episode's total): P(|T| >= |T observed|), by convolving the episodes' distributions."""
    from math import comb

    n = draws + old_draws
    dist = {0: 1.0}  # the candidate's total successes over the episodes
    for a, b in zip(wins, old_wins):
        k = a + b
        pmf = {x: comb(k, x) * comb(n - k, draws - x) / comb(n, draws) for x in range(max(0, k - old_draws),
                                                                                   min(k, draws) + 1)}
        grown: dict[int, float] = {}
        for s, ps in dist.items():
            for x, px in pmf.items():
                grown[s + x] = grown.get(s + x, 0.0) + ps * px
        dist = grown
    total = sum(a + b for a, b in zip(wins, old_wins))

    def scaled(s):  # T * draws * old_draws, an integer
        return n * s - draws * total

    observed = abs(scaled(sum(wins)))
    return min(1.0, sum(q for s, q in dist.items() if abs(scaled(s)) >= observed))


def mean_vs_mean(record: list, runs: dict[str, dict[int, bool]], redraws: list[str],
                 groups: dict[str, list[str]]) -> dict:
    """Per candidate (``groups``: name -> its runs), its per-episode success rate over its runs against the record
    and ``redraws``' rate, on the episodes every run finished (see the module docstring)."""
    from scenarios.report.clustered import sign_flip_p

    for name, members in groups.items():
        wrong = [m for m in members if m not in runs or m in redraws]
        if not members or wrong:
            raise SystemExit(f"paired_redraws: --mean-vs-mean {name} names {wrong or 'no run'}: give runs that are "
                             "not --redraws")
    common = sorted(set.intersection(*(set(r) for r in runs.values())))
    old = [[bool(record[i]) for i in common]] + [[runs[r][i] for i in common] for r in redraws]
    old_wins = [sum(column) for column in zip(*old)]
    out = {}
    for name, members in groups.items():
        wins = [sum(runs[m][i] for m in members) for i in common]
        d = [a / len(members) - b / len(old) for a, b in zip(wins, old_wins)]
        p = sign_flip_p(d)
        out[name] = {"runs": members, "episodes": len(common), "draws": len(members), "previous_draws": len(old),
                     "mean_solved": sum(wins) / len(members), "previous_mean_solved": sum(old_wins) / len(old),
                     "difference": sum(d), "episodes_better": sum(x > 1e-12 for x in d),
                     "episodes_worse": sum(x < -1e-12 for x in d), "sign_flip_p": 1.0 if p is None else p,
                     "permutation_p": permutation_p(wins, len(members), old_wins, len(old))}
    return out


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
    if result.get("mean_vs_mean"):
        lines += [""] + mean_vs_mean_table(result["mean_vs_mean"], "the record + redraws")
    return "\n".join(lines)


def mean_vs_mean_table(rows: dict[str, dict], previous: str, passes: bool = False) -> list[str]:
    """:func:`mean_vs_mean`'s rows as markdown lines, the previous draws' column headed ``previous``; with
    ``passes`` a last column from each row's ``passes``."""
    lines = ["| candidate (draws) | mean solved | " + previous + " (draws) | difference | episodes better / worse "
             "| sign-flip p | permutation p |" + (" passes |" if passes else ""),
             "|---|---|---|---|---|---|---|" + ("---|" if passes else "")]
    for name, row in rows.items():
        lines.append(f"| {name} ({row['draws']}) | {row['mean_solved']:.1f} | {row['previous_mean_solved']:.1f} "
                     f"({row['previous_draws']}) | {row['difference']:+.1f} | {row['episodes_better']} / "
                     f"{row['episodes_worse']} | {row['sign_flip_p']:.3f} | {row['permutation_p']:.3f} |"
                     + (f" {'yes' if row['passes'] else 'no'} |" if passes else ""))
    return lines


def group(item: str) -> tuple[str, list[str]]:
    """``plain=plain0,plain1`` -> ("plain", ["plain0", "plain1"]); refuses another form by name."""
    name, sep, members = item.partition("=")
    if not sep or not name or not members:
        raise SystemExit(f"paired_redraws: --mean-vs-mean {item!r} is not NAME=RUN,RUN,...")
    return name, [m for m in members.split(",") if m]


def main(argv: list[str] | None = None) -> int:
    """Print the table (``--json``: the numbers); returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--record", required=True, help="the recorded model's selection outcome file (<model>.json)")
    p.add_argument("runs", nargs="+", metavar="NAME=PATH", help="paired runs' JSON lines")
    p.add_argument("--redraws", nargs="*", default=[], help="the runs that are the recorded model redrawn")
    p.add_argument("--mean-vs-mean", action="append", default=[], metavar="NAME=RUN,RUN",
                   help="a candidate's runs (its noise seeds) against the record and --redraws, per episode")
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
    groups = dict(group(item) for item in args.mean_vs_mean)
    if groups:
        result["mean_vs_mean"] = mean_vs_mean(record, runs, args.redraws, groups)
    print(json.dumps(result, indent=1) if args.json else render(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
