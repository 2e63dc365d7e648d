"""The final fits' task-5 screen against the shipped model's five draws, per seed, pooled and per stratum (issue 32;
docs/vla.md "The final fit from scratch", docs/results/final-fit/).

Reads the shipped model's selection record (noise seed 0), its redraws (``--shipped NAME=PATH``, the noise-seed
records) and each candidate's paired runs (``--candidate NAME=PATH,PATH``, one file per noise seed, lines of
scripts/survey_finetune_paired.py). Prints, on the layout indices every run finished: per run its solved count and
its gains and losses against each shipped draw (exact McNemar p); per body type and lying position each model's
mean solved over its draws; the peak force, protective stops and median time to success of the candidates' episodes;
and the declared bar's test (``scripts/paired_redraws.py``'s mean-vs-mean: the candidate's per-episode rate over its
seeds against the five draws', sign-flip and permutation p). Runs nothing (seconds of CPU).

    python scripts/final_fit_screen.py --record REC --shipped seed1=... seed2=... seed3=... seed4=... \\
        --candidate plain=out/final-fit/plain-seed0-avx2.jsonl,out/final-fit/plain-seed1-avx2.jsonl \\
        --candidate view=out/final-fit/view-seed0-avx2.jsonl --bar 45 --alpha 0.1
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [p for p in (str(ROOT), str(ROOT / "scripts")) if p not in sys.path]  # the packages, paired_redraws
import paired_redraws as redraws  # noqa: E402


def strata(record: dict, runs: dict[str, dict[int, bool]], groups: dict[str, list[str]], common: list[int]) -> list:
    """(stratum, n, {group: mean solved over its draws}) per body type and lying position of the record's layout."""
    rows = []
    for key in ("episode_bodies", "episode_lying"):
        for value in sorted({record[key][i] for i in common}):
            members = [i for i in common if record[key][i] == value]
            rows.append((value, len(members), {g: sum(runs[r][i] for r in names for i in members) / len(names)
                                               for g, names in groups.items()}))
    return rows


def screen(record: dict, shipped: dict[str, dict[int, bool]], candidates: dict[str, list[dict[int, dict]]],
           bar: float, alpha: float) -> dict:
    """The numbers of the module docstring (``candidates``: name -> one {index: line} per seed)."""
    runs = {"seed0": {i: bool(s) for i, s in enumerate(record["outcomes"])}, **shipped}
    groups = {"shipped": list(runs)}
    for name, seeds in candidates.items():
        groups[name] = []
        for k, lines in enumerate(seeds):
            runs[f"{name}{k}"] = {i: bool(line["success"]) for i, line in lines.items()}
            groups[name].append(f"{name}{k}")
    common = sorted(set.intersection(*(set(r) for r in runs.values())))
    versus = {r: {s: {"gains": sum(runs[r][i] and not runs[s][i] for i in common),
                      "losses": sum(runs[s][i] and not runs[r][i] for i in common)} for s in groups["shipped"]}
              for g in candidates for r in groups[g]}
    for row in (v for per in versus.values() for v in per.values()):
        row["mcnemar_p"] = redraws.exact_mcnemar(row["gains"], row["losses"])
    test = redraws.mean_vs_mean(record["outcomes"], {r: runs[r] for r in runs if r != "seed0"},
                                groups["shipped"][1:], {g: groups[g] for g in candidates})
    for row in test.values():
        row["passes"] = row["mean_solved"] >= bar and row["sign_flip_p"] < alpha
    safety = {}
    for name, seeds in candidates.items():
        got = [line for lines in seeds for i, line in lines.items() if i in common]
        times = [line["duration_s"] for line in got if line["success"]]
        safety[name] = {"episodes": len(got), "peak_force_n": max(line["force_peak_n"] for line in got),
                        "stops": sorted({line["stop_reason"] for line in got} - {"success", "time_limit"}),
                        "median_time_to_success_s": statistics.median(times) if times else None}
    return {"episodes": len(common), "solved": {r: sum(runs[r][i] for i in common) for r in runs},
            "versus_shipped": versus, "strata": strata(record, runs, groups, common), "bar": bar, "alpha": alpha,
            "test": test, "safety": safety}


def render(result: dict) -> str:
    """Markdown tables of the screen."""
    shipped = [r for r in result["solved"] if r.startswith("seed")]
    out = [f"{result['episodes']} episodes every run finished", "",
           "| run | solved | " + " | ".join(f"gains / losses vs shipped {s}" for s in shipped) + " |",
           "|---|---|" + "---|" * len(shipped)]
    out += [f"| shipped {s} | {result['solved'][s]} |" + " |" * len(shipped) for s in shipped]
    for run, per in result["versus_shipped"].items():
        cells = [f"{v['gains']} / {v['losses']} (p {v['mcnemar_p']:.2f})" for v in per.values()]
        out.append(f"| {run} | {result['solved'][run]} | " + " | ".join(cells) + " |")
    names = list(result["strata"][0][2]) if result["strata"] else []
    out += ["", "| stratum | n | " + " | ".join(f"{g} (mean solved)" for g in names) + " |",
            "|---|---|" + "---|" * len(names)]
    out += [f"| {value} | {n} | " + " | ".join(f"{m[g]:.1f}" for g in names) + " |" for value, n, m in result["strata"]]
    out += ["", f"the bar: mean solved >= {result['bar']} and sign-flip p < {result['alpha']}", ""]
    out += redraws.mean_vs_mean_table(result["test"], "shipped", passes=True)
    for name, s in result["safety"].items():
        median = s["median_time_to_success_s"]
        out.append(f"{name}: {s['episodes']} episodes, peak force at most {s['peak_force_n']:.1f} N, protective "
                   f"stops {s['stops'] or 'none'}, median time to success "
                   + (f"{median:.1f} s" if median is not None else "- (none solved)"))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Print the screen (``--json``: the numbers); returns 0."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--record", required=True, help="the shipped model's selection outcome file (noise seed 0)")
    p.add_argument("--shipped", nargs="+", default=[], metavar="NAME=PATH", help="its redraws' paired runs")
    p.add_argument("--candidate", action="append", required=True, metavar="NAME=PATH,PATH",
                   help="a candidate's paired runs, one per noise seed")
    p.add_argument("--bar", type=float, default=45.0, help="the declared mean solved")
    p.add_argument("--alpha", type=float, default=0.1, help="the declared sign-flip p")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    shipped = {}
    for item in args.shipped:
        name, sep, path = item.partition("=")
        if not sep or not name.startswith("seed") or name == "seed0" or not Path(path).is_file():
            raise SystemExit(f"final_fit_screen: --shipped {item!r} is not seedN=PATH (N > 0) of an existing file")
        shipped[name] = redraws.read_run(Path(path))
    candidates = {}
    for item in args.candidate:
        name, paths = redraws.group(item)
        candidates[name] = [redraws.read_lines(Path(path)) for path in paths]
    result = screen(json.loads(Path(args.record).read_text()), shipped, candidates, args.bar, args.alpha)
    print(json.dumps(result, indent=1) if args.json else render(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
