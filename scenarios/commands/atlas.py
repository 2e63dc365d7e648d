"""``forceu atlas``: the success set of many (subject, task) pairs — where the criterion accepts a view at all.

Examples::

    forceu atlas --subjects 0-199 --out docs/results/atlas --workers 2      # each subject's own body type
    forceu atlas --protocol paper --protocol population --out DIR          # a protocol's (subject, body) pairs

Resumable: run the same command again after an interruption and it computes only the missing rows
(``DIR/rows.jsonl``). See twin/success_set.py for the search, scenarios/protocol/atlas.py for the table.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from scenarios.protocol.atlas import key_of, protocol_triples, read_rows, subject_rows, write_tables
from scenarios.protocol.collection import parse_index_list
from twin.spec import BODY_TYPES


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output directory (created; resumed if partial)")
    parser.add_argument("--subjects", default=None, help="subject ids, e.g. 0-199 or 0,5,10-19 (their own body types)")
    parser.add_argument("--body-type", choices=BODY_TYPES, default=None,
                        help="give --subjects this body type instead of their own")
    parser.add_argument("--protocol", action="append", default=[], metavar="NAME",
                        help="add the (subject, body type) pairs of a protocol (built-in name or JSON file); "
                        "repeatable")
    parser.add_argument("--tasks", default="1-5", help="task ids (default 1-5)")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                        help="parallel worker processes (default 2)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _jobs(args: argparse.Namespace) -> list[tuple[int, str | None, tuple[int, ...]]]:
    """One job per (subject, body type) with its tasks, subjects first, then the protocols' pairs."""
    from scenarios.protocol import resolve_scenario
    from twin.errors import ForceuError
    from twin.tasks import TASKS

    tasks = tuple(parse_index_list(args.tasks, tuple(TASKS), "task"))
    if args.subjects is None and not args.protocol:
        raise ForceuError("give --subjects (e.g. 0-199) or --protocol NAME")
    jobs: dict[tuple[int, str | None], set[int]] = {}
    if args.subjects is not None:
        for s in parse_index_list(args.subjects, range(0, 100_000), "subject"):
            jobs.setdefault((s, args.body_type), set()).update(tasks)
    for name in args.protocol:
        for s, body, t in protocol_triples(resolve_scenario(name)):
            if t in tasks:
                jobs.setdefault((s, body), set()).add(t)
    return [(s, b, tuple(sorted(ts))) for (s, b), ts in jobs.items()]


def _missing(job, done: dict) -> tuple:
    """The job's tasks whose row is not in ``done`` (a None body type matches the subject's own)."""
    from twin.anatomy.subjects import subject_body_type

    subject_id, body, tasks = job
    body = body or subject_body_type(subject_id)
    return subject_id, body, tuple(t for t in tasks if (subject_id, body, t) not in done)


def main(args: argparse.Namespace) -> int:
    from scenarios.sweep.pool import map_jobs, progress_bar

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    log = out / "rows.jsonl"
    done = read_rows(log)
    if not done and (out / "atlas.json").exists():  # a finished table without its rows file: resume from the table
        done = {key_of(r): r for r in json.loads((out / "atlas.json").read_text())["rows"]}
    jobs = [j for j in (_missing(job, done) for job in _jobs(args)) if j[2]]
    command = "forceu atlas " + " ".join(shlex.quote(a) for a in sys.argv[2:] if a)
    bar = progress_bar(sum(len(j[2]) for j in jobs), desc="pairs", enabled=sys.stderr.isatty())
    for rows in map_jobs(subject_rows, jobs, workers=args.workers):
        with log.open("a") as f:  # one line per row, on disk before the next job's
            for row in rows:
                f.write(json.dumps(row) + "\n")
                done[key_of(row)] = row
            f.flush()
            os.fsync(f.fileno())
        if bar is not None:
            bar.update(len(rows))
    if bar is not None:
        bar.close()
    wanted = set()
    for job in _jobs(args):
        subject_id, body, tasks = _missing(job, {})
        wanted.update((subject_id, body, t) for t in tasks)
    summary = write_tables(out, [r for k, r in done.items() if k in wanted], command)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['pairs']} pairs: {len(summary['failing_standard'])} fail at the standard plane, "
              f"{len(summary['defects'])} without an acceptable pose; tables in {out}")
        for s, b, t in summary["defects"]:
            print(f"  no acceptable pose: subject {s} ({b}) task {t}")
    return 0
