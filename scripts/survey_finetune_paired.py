"""A candidate against a recorded model on chosen episodes of a selection layout, paired, resumable (issue 32).

The selection (scripts/select_checkpoint.py) runs both models on all of a layout's first N episodes. This runs one
policy on a chosen subset of them (e.g. the stratified layout's task-5 episodes) and pairs it with another model's
outcome record of the same layout (a selection's ``<model>.json``), when both ran on one commit: the code is that of
the tree that ``scenarios`` is imported from (run it with ``PYTHONPATH=<clean worktree>`` from that worktree), which
must be clean, and ``--record-code`` states the commit the record was made at; the two must agree. One JSON line per
finished episode is appended to ``--out`` (the policy, the code, the layout index, success, duration, peak force, CPU
seconds), so a killed run resumes at the episodes it had not finished; ``--table`` runs nothing and prints the
per-case table and the exact McNemar test on the episodes finished. Only validation-pool episodes can be named (the
layouts hold no other subjects).

    git worktree add /tmp/wt 33c1bb0 && cd /tmp/wt
    PYTHONPATH=/tmp/wt FORCEU_TICK=python python $MAIN/scripts/survey_finetune_paired.py \
        vla:$MAIN/runs/s32-survey-ft/checkpoints/00000800 --indices 0-87:3 --record-code 33c1bb0 \
        --record $MAIN/docs/results/recipe-selection/vla_checkpoints_forceu-vla_pool-dagger-e0fa6254.json \
        --out $MAIN/out/s32-survey-ft/paired.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

try:
    from twin.io import read_json_lines
except ImportError:  # the tree of an older record (33c1bb0, the shipped model's) has no shared reader yet
    def read_json_lines(path: Path) -> list[dict]:
        lines = Path(path).read_text().splitlines() if Path(path).is_file() else []
        out = []
        for line in lines:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a kill
                continue
        return out

FIELDS = ("duration_s", "force_peak_n", "force_in_band_frac")
# the kernel variables tests/conftest.py and select_checkpoint.py pin (AVX2_KERNELS): set them before this script
# (scripts/survey_hold.sh paired does), as the shipped record's episodes ran under them; each line records them
KERNEL_VARIABLES = ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA",
                    "DNNL_MAX_CPU_ISA")


def kernels() -> dict[str, str | None]:
    """The kernel variables as this process has them (None: unset, the libraries' own choice)."""
    return {name: os.environ.get(name) for name in KERNEL_VARIABLES}


def parse_indices(text: str) -> list[int]:
    """``0-87:3,1,2`` -> [0, 3, ..., 87, 1, 2]: ranges with an optional step, in the order given, no repeats."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        span, _, step = part.partition(":")
        lo, _, hi = span.partition("-")
        first, last = int(lo), int(hi) if hi else int(lo)
        stride = int(step) if step else 1
        if first < 0 or last < first or stride < 1:
            raise ValueError(f"bad index range {part!r}")
        out += [i for i in range(first, last + 1, stride) if i not in out]
    return out


def tree_code(tree: Path) -> str:
    """``git describe --always --dirty`` of the tree (the code the episodes run)."""
    return subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty", "--abbrev=7"],
                          capture_output=True, text=True, check=True).stdout.strip()


def read_lines(path: Path) -> list[dict]:
    """The finished episodes of ``--out`` (a line cut by a kill is skipped)."""
    return read_json_lines(path)


def pending(indices: list[int], lines: list[dict], policy: str, code: str, layout: str, n: int) -> list[int]:
    """The indices this policy has not finished at this code, layout, layout size and kernels (a line without
    ``kernels``, written before they were recorded, counts as finished)."""
    now = kernels()
    done = {r["index"] for r in lines
            if (r["policy"], r["code"], r["layout"], r["episodes"]) == (policy, code, layout, n)
            and r.get("kernels") in (None, now)}
    return [i for i in indices if i not in done]


def paired_rows(record: dict, lines: list[dict], policy: str, code: str) -> list[dict]:
    """Per finished episode of ``policy`` at ``code``: the layout's case and both models' outcomes."""
    rows = []
    for r in sorted((r for r in lines if r["policy"] == policy and r["code"] == code), key=lambda r: r["index"]):
        i = r["index"]
        rows.append({"index": i, "task": record["episode_tasks"][i], "subject": record["episode_subjects"][i],
                     "lying": record["episode_lying"][i], "body": record["episode_bodies"][i],
                     "previous": bool(record["outcomes"][i]), "previous_duration_s": record["duration_s"][i],
                     "candidate": bool(r["success"]), "candidate_duration_s": r["duration_s"],
                     "candidate_peak_n": r["force_peak_n"]})
    return rows


def summary(rows: list[dict]) -> dict[str, Any]:
    """The paired decision (exact McNemar) on all rows, on task 5 and on tasks 1-4."""
    from scenarios.dataset.selection import paired_decision

    groups = {"all": rows, "task 5": [r for r in rows if r["task"] == 5],
              "tasks 1-4": [r for r in rows if r["task"] != 5]}
    return {name: paired_decision([r["candidate"] for r in g], [r["previous"] for r in g])
            for name, g in groups.items() if g}


def context(rows: list[dict], others: dict[str, dict]) -> str:
    """Markdown: what other recorded models (same layout, same code) solved of the same episodes, per group."""
    groups = {"all": rows, "task 5": [r for r in rows if r["task"] == 5],
              "tasks 1-4": [r for r in rows if r["task"] != 5]}
    out = ["| episodes | n | " + " | ".join(others) + " |", "|---|---|" + "---|" * len(others)]
    out += [f"| {k} | {len(g)} | " + " | ".join(str(sum(bool(rec["outcomes"][r["index"]]) for r in g))
                                           for rec in others.values()) + " |" for k, g in groups.items() if g]
    return "\n".join(out)


def _p(p: float | None) -> str:
    """The exact McNemar p, or 1 where no episode is discordant (the test's None)."""
    return "1 (no discordant episode)" if p is None else f"{p:.4g}"


def table(rows: list[dict], summ: dict) -> str:
    """Markdown: the per-case table, then the totals."""
    mark = {True: "yes", False: "no"}
    out = ["| index | task | subject | lying | body | shipped | candidate | shipped [s] | candidate [s] |",
           "|---|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['index']} | {r['task']} | {r['subject']} | {r['lying']} | {r['body']} | {mark[r['previous']]} | "
            f"{mark[r['candidate']]} | {r['previous_duration_s']:.1f} | {r['candidate_duration_s']:.1f} |" for r in rows]
    out += ["", "| episodes | n | candidate | shipped | gains | losses | exact McNemar p |", "|---|---|---|---|---|---|---|"]
    out += [f"| {k} | {d['episodes']} | {d['candidate_successes']} | {d['previous_successes']} | {d['gains']} | "
            f"{d['losses']} | {_p(d['mcnemar_p'])} |" for k, d in summ.items()]
    return "\n".join(out)


def run(policy: str, indices: list[int], out: Path, code: str, layout: str, n: int) -> None:
    """Run and append the policy's pending episodes, one line each as it ends."""
    from scenarios.dataset.selection import episode_record
    from scenarios.dataset.validation import validation_episodes

    episodes = validation_episodes(n, layout)
    out.parent.mkdir(parents=True, exist_ok=True)
    for i in pending(indices, read_lines(out), policy, code, layout, n):
        t0 = time.process_time()
        record = episode_record(policy, episodes[i])
        line = {"policy": policy, "code": code, "layout": layout, "episodes": n, "index": i,
                "task": episodes[i].task, "subject": episodes[i].subject, "seed": episodes[i].seed,
                **{k: record[k] for k in ("success", "stop_reason", *FIELDS)},
                "cpu_s": round(time.process_time() - t0, 2), "kernels": kernels()}
        with out.open("a") as stream:
            stream.write(json.dumps(line) + "\n")
        print(json.dumps(line), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", help="the policy to run, e.g. vla:/abs/path/to/checkpoint")
    parser.add_argument("--indices", required=True, help="layout indices, e.g. 0-87:3 (task 5 of stratified)")
    parser.add_argument("--record", required=True, help="the other model's selection outcome file (<model>.json)")
    parser.add_argument("--record-code", required=True, help="the commit that record was made at (the tree's)")
    parser.add_argument("--out", required=True, help="JSON lines, appended (resumable)")
    parser.add_argument("--table", action="store_true", help="run nothing: the paired table on what is finished")
    parser.add_argument("--context", nargs="*", default=[], metavar="NAME=RECORD",
                        help="other models' outcome files of the same layout and code, counted on the same episodes")
    parser.add_argument("--allow-dirty", action="store_true")
    args = parser.parse_args(argv)
    import scenarios

    code = tree_code(Path(scenarios.__file__).resolve().parents[1])
    record = json.loads(Path(args.record).read_text())
    if not args.allow_dirty and (code.endswith("-dirty") or not code.startswith(args.record_code[:7])):
        print(f"survey_finetune_paired: error: the tree is at {code}, the record at {args.record_code}: "
              "run from a clean worktree of the record's commit", file=sys.stderr)
        return 2
    out, layout, n = Path(args.out), record["layout"], int(record["episodes"])
    if not args.table:
        run(args.policy, parse_indices(args.indices), out, code, layout, n)
    rows = paired_rows(record, read_lines(out), args.policy, code)
    print(table(rows, summary(rows)))
    if args.context:
        others = {name: json.loads(Path(file).read_text()) for name, _, file in (c.partition("=") for c in args.context)}
        print("\n" + context(rows, others))
    return 0


if __name__ == "__main__":
    sys.exit(main())
