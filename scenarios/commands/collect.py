"""``forceu collect``: record expert demonstrations as a LeRobotDataset (resumable, parallel).

Examples::

    forceu collect --out data/forceu-vla-data                 # the paper's 450 episodes, v3.0 layout
    forceu collect --out data/small --episodes 3 --workers 1
    forceu collect --out data/openpi --format v2.1            # the layout openpi's pinned LeRobot reads
    forceu collect --out data/survey --tasks 5 --labeller expert-survey   # task 5's surveying labeller

Run the same command again after an interruption: it finishes the missing episodes and consolidates.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from controllers.scanners.labeller import HOLD_RULES, TARGETS
from scenarios.dataset.features import FORMATS
from scenarios.dataset.sources import DEFAULT_MAX_DURATION_S, labeller_name, parse_labeller
from scenarios.protocol.collection import PAPER_REPETITIONS, parse_index_list
from twin.tasks import TASKS


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="dataset directory (created; resumed if partial)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="keep the first N plan entries (default: all, 10 x 5 x 9 = 450)")
    parser.add_argument("--subjects", default="0-9", help="subject indices, e.g. 0-9 or 0,2,5-7 (default 0-9)")
    parser.add_argument("--tasks", default="1-5", help="task ids 1-5 (default all five)")
    parser.add_argument("--repetitions", type=int, default=PAPER_REPETITIONS,
                        help=f"repetitions per subject and task (default {PAPER_REPETITIONS})")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="parallel worker processes (default: CPU count)")
    parser.add_argument("--format", dest="fmt", choices=list(FORMATS), default="v3",
                        help="v3 (LeRobot >= 0.4, default) or v2.1 (openpi's pinned LeRobot)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the episode seeds (default 0)")
    parser.add_argument("--max-attempts", type=int, default=3,
                        help="attempts per plan entry before it is reported missing (default 3)")
    parser.add_argument("--max-duration", type=float, default=DEFAULT_MAX_DURATION_S, metavar="SECONDS",
                        help=f"time limit of one attempt [s] (default {DEFAULT_MAX_DURATION_S:g}; expert successes "
                        "take 4-11 s, a failed attempt runs to the limit)")
    parser.add_argument("--keep-staging", action="store_true", help="keep the per-episode staging files")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--hold", choices=HOLD_RULES, default="view",
                        help="the labeller's hold rule: view (while the view is acceptable, the default) or breath "
                        "(on a view acceptable through the whole breath; an experiment, docs/vla.md)")
    parser.add_argument("--target", choices=TARGETS, default="standard",
                        help="where the labeller slides on the skin: standard (the subject's standard plane, the "
                        "default) or nearest (task 5: the clear window nearest the atlas; an experiment, docs/vla.md)")
    parser.add_argument("--labeller", default="expert", metavar="NAME",
                        help="who demonstrates: expert (the Markov labeller, the default) or expert-survey (task 5: "
                        "the window survey first, controllers/survey_labeller.py), with its options as a query, "
                        "e.g. 'expert-survey?task5=truth' or 'expert-survey?dwell_steps=10'")
    # Not for users: tests and writer timing swap the episode source (see scenarios.dataset.sources).
    parser.add_argument("--source", default="expert", help=argparse.SUPPRESS)


def _source(args: argparse.Namespace) -> str:
    """The episode source: the labeller with the hold rule and target asked for (``--source`` swaps it in
    tests).

    Raises:
        UsageError: an unknown labeller or option (the message lists the valid ones).
    """
    from scenarios.dataset.errors import SourceError
    from twin.errors import UsageError

    try:
        name = labeller_name(args.hold, args.target, **parse_labeller(getattr(args, "labeller", "expert")))
    except SourceError as exc:
        raise UsageError(f"--labeller {args.labeller}: {exc}") from None
    if name == "expert":
        return args.source
    if args.source != "expert":
        raise SystemExit("--hold, --target and --labeller apply to the expert demonstrations, not to --source "
                         + args.source)
    return name


def main(args: argparse.Namespace) -> int:
    from scenarios.commands.checks import check_duration, check_int, check_output_dir
    from scenarios.dataset.check import check_dataset
    from scenarios.dataset.collect import CollectConfig, collect

    # every value before the folder or its staging plan is written (a bad one would leave a plan that refuses
    # the corrected rerun)
    check_duration("--max-duration", args.max_duration)
    check_int("--max-attempts", args.max_attempts, 1, what="attempts per plan entry")
    check_int("--episodes", args.episodes, 1)
    check_int("--repetitions", args.repetitions, 1)
    check_int("--workers", args.workers, 1)
    check_int("--seed", args.seed, 0)
    source = _source(args)
    check_output_dir("--out", args.out)
    config = CollectConfig(
        out=args.out, subjects=tuple(parse_index_list(args.subjects, what="subject")),
        tasks=tuple(parse_index_list(args.tasks, tuple(TASKS), what="task")),
        repetitions=args.repetitions, episodes=args.episodes, workers=max(1, args.workers), fmt=args.fmt,
        source=source, base_seed=args.seed, max_attempts=args.max_attempts,
        max_duration_s=args.max_duration,
        keep_staging=args.keep_staging, progress=not args.no_progress and not args.json)
    summary = collect(config)
    report = check_dataset(args.out, decode="ends")
    out = {**summary.as_dict(), "check_ok": report.ok, "check_problems": report.problems}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        state = "already complete" if summary.already_complete else f"in {summary.wall_s:.1f} s"
        print(f"{summary.out}: {summary.kept}/{summary.planned} episodes kept, {summary.frames} frames "
              f"({summary.format}), {summary.discarded} unsuccessful attempts discarded, {state}, "
              f"{summary.bytes_on_disk / 2**20:.1f} MiB")
        if summary.missing:
            print(f"{len(summary.missing)} plan entries missing (no success in {args.max_attempts} attempts, or a "
                  "start no seed can fix):")
            for key in summary.missing:
                print(f"  {key}: {summary.missing_reasons.get(key, 'unsuccessful')}")
        print("check: ok" if report.ok else "check: FAILED\n  " + "\n  ".join(report.problems))
    return 0 if report.ok else 1
