"""Pair an option's task-5 episodes with the default's, per learned arm (issue 31, ``pause=best``): successes, gained,
lost, the same step, and the discordant episodes.

    python scripts/task5_hold_table.py docs/results/task5-hold/stratified40-default.jsonl logs/b31/strat40-pause.jsonl
    python scripts/task5_hold_table.py docs/results/failure-type-task5/closed-loop logs/b31/ft-pause.jsonl

Each source is either ``scripts/task5_hold_trace.py``'s JSON lines or a sweep folder (``forceu compare --out``: its
``episodes/*/*.json``). An arm is named by its policy less the option (``&pause=best``), so the default and the option
of a scanner pair; ``--option`` names another option string to strip.
"""

from __future__ import annotations

import argparse
import glob
import json
from pathlib import Path


def outcomes(source: str, option: str) -> dict[tuple[str, str], tuple[bool, int | None]]:
    """{(arm less ``option``, episode id): (success, step of success)} of a trace's lines or a sweep folder."""
    out = {}
    path = Path(source)
    if path.is_dir():
        for f in sorted(glob.glob(str(path / "episodes" / "*" / "*.json"))):
            r = json.loads(Path(f).read_text())
            out[(r["arm"].replace(option, ""), r["episode_id"])] = (bool(r["success"]), r["metrics"].get("timesteps"))
    else:
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                out[(r["arm"].replace(option, ""), r["episode"])] = (bool(r["success"]), r["steps"])
    return out


def table(default: dict, option: dict) -> str:
    """Markdown rows per arm over the episodes both sources hold."""
    rows = ["| arm | episodes | default | option | gained / lost | same step | discordant |", "|---|---|---|---|---|---|---|"]
    for arm in sorted({a for a, _ in option}):
        keys = sorted(k for k in option if k[0] == arm and k in default)
        gained = [k[1] for k in keys if option[k][0] and not default[k][0]]
        lost = [k[1] for k in keys if default[k][0] and not option[k][0]]
        same = sum(option[k] == default[k] for k in keys)
        rows.append(f"| `{arm}` | {len(keys)} | {sum(default[k][0] for k in keys)} | {sum(option[k][0] for k in keys)} "
                    f"| {len(gained)} / {len(lost)} | {same} | gained {', '.join(gained) or '-'}; "
                    f"lost {', '.join(lost) or '-'} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("default", help="the default's lines or sweep folder")
    ap.add_argument("option", nargs="+", help="the option's lines or sweep folders (pooled)")
    ap.add_argument("--option", dest="strip", default="&pause=best", help="the option string in the arm names")
    args = ap.parse_args()
    option: dict = {}
    for source in args.option:
        option.update(outcomes(source, args.strip))
    print(table(outcomes(args.default, args.strip), option))


if __name__ == "__main__":
    main()
